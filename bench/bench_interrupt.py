"""How fast Ctrl-C stops ``mdl learn``: SIGINT at several moments, the time to exit measured.

    python bench/bench_interrupt.py                    # planar N = 8 and unicycle N = 5
    python bench/bench_interrupt.py --delays 3 6 9

For each problem and delay, ``mdl learn`` is started in a fresh process, sent SIGINT after
the delay, and timed until it exits; the exit code (130), whether a program was printed,
and whether an ``-o`` file was left behind are reported with the latency.  The target is
under one second (issue: "stops within a second").  Not a test: timings vary by machine.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def one(problem: str, horizon: int, delay: float) -> tuple[float, int, bool, bool]:
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "best.mdl"
        p = subprocess.Popen([sys.executable, "-m", "mdl", "learn", problem, "-N", str(horizon), "-o", str(out)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=d)
        time.sleep(delay)
        if p.poll() is not None:
            return float("nan"), p.returncode, False, out.exists()
        t0 = time.perf_counter()
        os.kill(p.pid, signal.SIGINT)
        stdout, _ = p.communicate(timeout=120)
        latency = time.perf_counter() - t0
        return latency, p.returncode, b"program best =" in stdout, out.exists() or any(Path(d).iterdir())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delays", type=float, nargs="+", default=[4.0, 7.0, 10.0])
    a = ap.parse_args()
    runs = [(str(REPO / "programs" / "planar.mdl"), 8), (str(REPO / "programs" / "unicycle.mdl"), 5)]
    print(f"{'problem':<14} {'N':>2} {'delay':>6} {'latency':>8} {'exit':>5} {'printed':>8} {'files left':>10}")
    worst = 0.0
    for problem, N in runs:
        for delay in a.delays:
            latency, code, printed, left = one(problem, N, delay)
            worst = worst if math.isnan(latency) else max(worst, latency)
            shown = "done" if math.isnan(latency) else f"{latency:.3f}s"
            print(f"{Path(problem).stem:<14} {N:>2} {delay:>5.1f}s {shown:>8} {code:>5} {printed!s:>8} {left!s:>10}")
    print(f"worst latency {worst:.3f} s (target < 1 s)")


if __name__ == "__main__":
    main()
