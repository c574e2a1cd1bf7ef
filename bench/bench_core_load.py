"""What numba's compiled code costs a command: the first compile, and the load of the cached code.

    python bench/bench_core_load.py                     # this checkout
    python bench/bench_core_load.py --against ../old    # and another checkout, interleaved

For ``mdl learn programs/planar.mdl -N 1 -q`` (the whole command, a new process each):

* first compile: an empty cache folder (``NUMBA_CACHE_DIR``), as after an installation,
  ``--fresh`` runs (median; wall-clock and CPU seconds: the machine may be shared, and the
  compile runs on one core, so its CPU time is the steadier figure);
* warm: the same command with that cache filled, ``--warm`` runs (median), and inside it
  the time of the first call of each compiled function (numba types the arguments, finds
  the cached overload, loads its machine code; the first one also sets up numba's target
  registries), the number of overloads loaded, and the time of mdl's check of the cache
  (``repair_all``, which reads every entry before the first call).

Checkouts are run with ``PYTHONPATH`` pointing at them, by the same interpreter, their
runs interleaved so that the machine's drift falls on both alike.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COMMAND = ["learn", "programs/planar.mdl", "-N", "1", "-q"]

# Run inside the measured process: times numba's first calls (the cached loads) and
# mdl's cache check, then runs the command as ``python -m mdl`` would.
_PROBE = r"""
import json, runpy, sys, time
from numba.core import dispatcher
loads = []
_first = dispatcher.Dispatcher._compile_for_args
def _timed(self, *args, **kws):
    t0 = time.perf_counter()
    try:
        return _first(self, *args, **kws)
    finally:
        loads.append((self.py_func.__qualname__, time.perf_counter() - t0))
dispatcher.Dispatcher._compile_for_args = _timed
import mdl.base.compiled as compiled
_repair = compiled.repair_all
repair = []
def _repair_timed():
    t0 = time.perf_counter()
    try:
        return _repair()
    finally:
        repair.append(time.perf_counter() - t0)
compiled.repair_all = _repair_timed  # before the modules that import it by name
sys.argv = ["mdl"] + sys.argv[1:]
try:
    runpy.run_module("mdl", run_name="__main__")
except SystemExit:
    pass
print("\nPROBE " + json.dumps({"loads": loads, "repair": sum(repair)}), file=sys.stderr)
"""


def _env(checkout: Path, cache: Path) -> dict:
    return dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(checkout))


def _command(checkout: Path, cache: Path, probe: bool = False) -> tuple[float, float, dict]:
    """(wall s, CPU s of the child, what the probe saw) of one whole command."""
    args = [sys.executable, "-c", _PROBE] if probe else [sys.executable, "-m", "mdl"]
    before = os.times()
    t0 = time.perf_counter()
    p = subprocess.run(args + COMMAND, env=_env(checkout, cache), cwd=checkout, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = os.times()
    if p.returncode not in (0, 3):
        raise SystemExit(f"{checkout}: mdl {' '.join(COMMAND)} failed ({p.returncode}):\n{p.stderr}")
    cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    seen = {}
    for line in p.stderr.splitlines():
        if line.startswith("PROBE "):
            seen = json.loads(line[6:])
    return wall, cpu, seen


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", type=Path, help="another mdl checkout, timed in the same run")
    ap.add_argument("--fresh", type=int, default=3, help="first-compile runs per checkout (median)")
    ap.add_argument("--warm", type=int, default=5, help="warm runs per checkout (median)")
    args = ap.parse_args()
    checkouts = [ROOT] + ([args.against.resolve()] if args.against else [])
    fresh: dict[Path, list] = {c: [] for c in checkouts}
    warm: dict[Path, list] = {c: [] for c in checkouts}
    with tempfile.TemporaryDirectory(prefix="bench-core-load-") as tmp:
        caches = {}
        for i in range(args.fresh):
            for c in checkouts:
                caches[c] = Path(tmp) / f"{c.name}-{i}"
                wall, cpu, _ = _command(c, caches[c])
                fresh[c].append((wall, cpu))
                print(f"  {c.name}: first compile {wall:.1f} s (CPU {cpu:.1f} s)", file=sys.stderr)
        for _ in range(args.warm):
            for c in checkouts:
                wall, cpu, seen = _command(c, caches[c], probe=True)
                loads = seen.get("loads", [])
                warm[c].append((wall, sum(t for _, t in loads), len(loads), seen.get("repair", 0.0), loads))
    print(f"mdl {' '.join(COMMAND)}")
    print(f"{'checkout':16} {'first compile':>10} {'[range]':>11} {'(CPU)':>7} {'warm':>7} {'loads':>7} {'n':>3} "
          f"{'repair':>7}  slowest loads")
    for c in checkouts:
        fw = statistics.median(w for w, _ in fresh[c])
        fc = statistics.median(u for _, u in fresh[c])
        ww = statistics.median(r[0] for r in warm[c])
        lt = statistics.median(r[1] for r in warm[c])
        n = warm[c][-1][2]
        rp = statistics.median(r[3] for r in warm[c])
        last = sorted(warm[c][-1][4], key=lambda kv: -kv[1])[:4]
        ranges = f"[{min(w for w, _ in fresh[c]):.1f}-{max(w for w, _ in fresh[c]):.1f}]"
        print(f"{c.name[:16]:16} {fw:11.1f} s {ranges:>11} {fc:5.1f} s {ww:5.2f} s {lt:5.2f} s {n:3d} "
              f"{rp * 1000:5.0f} ms  " + ", ".join(f"{name} {t * 1000:.0f} ms" for name, t in last))


if __name__ == "__main__":
    main()
