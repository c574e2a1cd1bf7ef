"""What compiling costs a user: `mdl learn` after an edit, on a new model, on a fresh install.

    python bench/bench_compile.py                       # this checkout, 3 runs per figure
    python bench/bench_compile.py --against ../old      # and another checkout, in the same run

For programs/planar.mdl and programs/unicycle.mdl, times whole ``mdl learn FILE -q``
commands (a new process each: imports, checking, compiling, exploring, learning, printing):

* fresh: nothing cached, as after an installation (an empty cache folder);
* warm: the same file again, everything cached;
* edit: one number changed (``const`` values: a new number each run, so that no cache can
  hold it), the user's edit-and-learn-again loop;
* new: a law whose structure no run has seen before (terms that add zero, a new count each
  run: the same work to learn, new code to compile).

The cache folder (``NUMBA_CACHE_DIR`` and ``MDL_CACHE_DIR``) is a new empty one per
checkout and problem, so cold and warm are told apart by folder, never by luck.  Each figure is the
median of ``--runs`` runs (the machine is noisy), and the ratios to the warm time are
printed beside it.  Another checkout is run with ``PYTHONPATH`` pointing at it, so both are
timed by the same interpreter in one run.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = {
    # file: (the line of a number to edit, the same line with another value {v},
    #        a law, and that law with new terms {more} that add zero)
    "planar.mdl": ("const M = 1\n", "const M = {v}\n",
                   "law k1: u = [[1, 0.1], [0, -1]] * x\n", "law k1: u = [[1, 0.1], [0, -1]] * x{more}\n"),
    "unicycle.mdl": ("const gain = 2\n", "const gain = {v}\n",
                     "law left: v = speed, w = 1\n", "law left: v = speed, w = 1{more}\n"),
}


def _learn(checkout: Path, file: Path, cache: Path) -> float:
    # Both variables: NUMBA_CACHE_DIR, under which mdl keeps its object files and exponentials,
    # MDL_CACHE_DIR for what older checkouts kept there (their per-model kernels).
    env = dict(os.environ, MDL_CACHE_DIR=str(cache), NUMBA_CACHE_DIR=str(cache / "numba"), PYTHONPATH=str(checkout))
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "mdl", "learn", str(file), "-q"], env=env, capture_output=True,
                       text=True, cwd=file.parent)
    took = time.perf_counter() - t0
    if p.returncode not in (0, 3):
        raise SystemExit(f"mdl learn {file} failed ({p.returncode}):\n{p.stderr}")
    return took


def _variant(src: str, name: str, kind: str, i: int) -> str:
    line, edited, law, grown = PROBLEMS[name]
    if kind == "edit":
        value = {"planar.mdl": 1 + 0.01 * (i + 1), "unicycle.mdl": 2 + 0.01 * (i + 1)}[name]
        return src.replace(line, edited.format(v=repr(value)))
    # A structure no run has seen: a law gains i + 1 terms that add zero (the same
    # affine or nonlinear mode, the same work to learn, only new code).
    term = " + [0, 0] * x[1]" if name == "planar.mdl" else " + 0 * th"
    assert law in src
    return src.replace(law, grown.format(more=term * (i + 1)))


def measure(checkout: Path, runs: int, work: Path) -> dict:
    rows = {}
    for name in PROBLEMS:
        src = (ROOT / "programs" / name).read_text()
        cache = Path(tempfile.mkdtemp(prefix="cache-", dir=work))
        base = work / name
        base.write_text(src)
        fresh = _learn(checkout, base, cache)
        warm = statistics.median(_learn(checkout, base, cache) for _ in range(runs))
        figures = {"fresh": fresh, "warm": warm}
        for kind in ("edit", "new"):
            times = []
            for i in range(runs):
                f = work / f"{kind}{i}_{name}"
                f.write_text(_variant(src, name, kind, i))
                times.append(_learn(checkout, f, cache))
            figures[kind] = statistics.median(times)
        rows[name] = figures
        print(f"  {checkout.name}/{name}: " + ", ".join(f"{k} {v:.1f} s" for k, v in figures.items()), file=sys.stderr)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--against", type=Path, help="another mdl checkout, timed in the same run")
    args = ap.parse_args()
    checkouts = [ROOT] + ([args.against.resolve()] if args.against else [])
    results = {}
    with tempfile.TemporaryDirectory(prefix="bench-compile-") as tmp:
        for c in checkouts:
            work = Path(tmp) / c.name
            work.mkdir()
            results[c] = measure(c, args.runs, work)
    print(f"{'checkout':12} {'problem':14} {'fresh':>8} {'warm':>8} {'edit':>8} {'x warm':>7} {'new':>8} {'- warm':>7}")
    for c, rows in results.items():
        for name, f in rows.items():
            print(f"{c.name[:12]:12} {name:14} {f['fresh']:7.1f}s {f['warm']:7.1f}s {f['edit']:7.1f}s "
                  f"{f['edit'] / f['warm']:6.2f}x {f['new']:7.1f}s {f['new'] - f['warm']:+6.1f}s")


if __name__ == "__main__":
    main()
