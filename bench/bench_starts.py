"""Learning over a start set: what it costs, and what it buys.

    python bench/bench_starts.py              # both parts
    python bench/bench_starts.py --table      # only what it buys (the table of docs/tutorial.md, section 6)
    python bench/bench_starts.py --rounds 5   # only what it costs, 5 interleaved rounds

**What it costs.** Whole ``mdl learn programs/planar.mdl -q`` commands (N = 5, a new
process each: imports, checking, exploring, Q-learning, the check runs) from x0 alone
(K = 1) and with ``--starts box([0.997, 0.997], [1.003, 1.003], K)`` for K = 16, 64, 256,
timed in interleaved rounds (the machine is noisy: both codes see the same stretch), the
median of the rounds and its ratio to K = 1 printed. With a start set the command also
learns the single-start optimum again (to say what robustness bought) and runs every
start of both programs by the interpreter.

**What it buys.** For 3 x 3 grids of starts round (1, 1) of growing half-width, the mean
and the worst cost over the 9 starts of the single-start optimum and of the programs
learned over the grid (``objective: mean`` and ``objective: max``), by exact DP.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
PLANAR = ROOT / "programs" / "planar.mdl"
SIZES = (1, 16, 64, 256)
HALVES = (1e-4, 1e-3, 3e-3, 1e-2)


def _command(k: int) -> list[str]:
    extra = [] if k == 1 else ["--starts", f"box([0.997, 0.997], [1.003, 1.003], {k})"]
    return [sys.executable, "-m", "mdl", "learn", str(PLANAR), "-q", *extra]


def cost_of(rounds: int) -> None:
    times: dict[int, list[float]] = {k: [] for k in SIZES}
    subprocess.run(_command(1), capture_output=True, check=True)  # the core's object files kept
    for r in range(rounds):
        for k in SIZES:
            t0 = time.perf_counter()
            subprocess.run(_command(k), capture_output=True, check=True)
            times[k].append(time.perf_counter() - t0)
        print(f"round {r + 1}: " + ", ".join(f"K = {k} {times[k][-1]:.2f} s" for k in SIZES), file=sys.stderr)
    base = statistics.median(times[1])
    print("| planar N = 5, whole `mdl learn` | median of %d | x K = 1 |" % rounds)
    print("|---|---|---|")
    for k in SIZES:
        m = statistics.median(times[k])
        print(f"| K = {k} | {m:.2f} s ({min(times[k]):.2f}-{max(times[k]):.2f}) | {m / base:.2f}x |")


def grid(half: float) -> np.ndarray:
    axis = np.linspace(-half, half, 3)
    return np.array([[1 + a, 1 + b] for a in axis for b in axis])


def buys() -> None:
    import mdl

    p = mdl.load(PLANAR)
    print("| half-width of the grid | single-start optimum: mean, max | learned for the mean: mean, max "
          "| learned for the max: mean, max |")
    print("|---|---|---|---|")
    for half in HALVES:
        starts = grid(half)
        cells = []
        for objective in ("mean", "max"):
            r = p.learn(method="dp", starts=starts, objective=objective)
            s = r.over.summary()
            cells.append(f"{s['mean']:.4g}, {s['max']:.4g}")
            nominal = r.nominal.over.summary()
        row = [f"{half:g}", f"{nominal['mean']:.4g}, {nominal['max']:.4g}", *cells]
        print("| " + " | ".join(row) + " |")
    print(f"(staying put costs {np.sqrt(2):.4g} from (1, 1))")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--table", action="store_true", help="only what it buys")
    ap.add_argument("--time", action="store_true", help="only what it costs")
    a = ap.parse_args()
    if not a.time:
        buys()
    if not a.table:
        cost_of(a.rounds)


if __name__ == "__main__":
    main()
