"""What numba's compiled code costs a command: the first compile, and the load of the cached code.

    python bench/bench_core_load.py                     # this checkout
    python bench/bench_core_load.py --against ../old    # and another checkout, interleaved

For ``mdl learn programs/planar.mdl -N 1 -q`` (the whole command, a new process each):

* first compile: an empty cache folder (``NUMBA_CACHE_DIR``), as after an installation,
  ``--fresh`` runs (median; wall-clock and CPU seconds: the machine may be shared, and the
  compile runs on one core, so its CPU time is the steadier figure);
* warm: the same command with that cache filled, ``--warm`` runs (median), and inside it
  the time of the first load of each compiled function (an object file read, its symbols
  checked and linked into llvmlite's engine; the first one also loads numba's C helpers),
  the number loaded, and the time of mdl's check of the cache (each group's digest of its
  sources).  A checkout from before the object files (no mdl/sim/core/objects.py) is timed
  at numba's first call of each function instead (the cached overload found and loaded; the
  first also sets up numba's target registries) and its check, ``repair_all``.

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

# Run inside the measured process: times the first load of each compiled function and the
# check of its cache, then runs the command as ``python -m mdl`` would.  A checkout whose
# compiled code is kept as object files (mdl/sim/core/objects.py) is timed at objects.load
# (the check: each group's digest of its sources) and never imports numba here; an older one
# at numba's first call of each function (the check: repair_all).
_PROBE = r"""
import json, runpy, sys, time
loads, repair = [], []
def _timing(fn, into, label=None):
    def timed(*args, **kws):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kws)
        finally:
            into.append((label(*args) if label else None, time.perf_counter() - t0))
    return timed
try:
    from mdl.sim.core import objects
except ImportError:
    objects = None
if objects is not None:
    objects.load = _timing(objects.load, loads, lambda name, group: name)
    objects.digest = _timing(objects.digest, repair)
else:
    from numba.core import dispatcher
    dispatcher.Dispatcher._compile_for_args = _timing(dispatcher.Dispatcher._compile_for_args, loads,
                                                      lambda self, *a: self.py_func.__qualname__)
    import mdl.base.compiled as compiled
    compiled.repair_all = _timing(compiled.repair_all, repair)  # before the modules that import it by name
sys.argv = ["mdl"] + sys.argv[1:]
try:
    runpy.run_module("mdl", run_name="__main__")
except SystemExit:
    pass
print("\nPROBE " + json.dumps({"loads": loads, "repair": sum(t for _, t in repair)}), file=sys.stderr)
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
