"""Exploration at growing horizons: time end to end, where it goes, memory per node.

    python bench/bench_explore.py                        # planar, N = 5..8, --method dp
    python bench/bench_explore.py -N 9 -N 10 --rounds 1  # the long horizons (N = 10: minutes)
    python bench/bench_explore.py --baseline /tmp/old    # against another checkout, as ratios

Each measurement is a fresh process (``python -c``), as a user's ``mdl learn`` is: its wall
time includes the start-up (imports, loading the compiled core, parsing). The process
reports its phases (start-up, load, the compiled core's first load from its object files,
exploration with its merge part, DP, verification) and the exploration's transitions/s, and
the parent reads its peak resident memory
(``wait4``); bytes per (state, depth) node = peak memory / nodes. With ``--baseline`` the
same child runs on that checkout's code in interleaved rounds (the machine is noisy) and
the medians are compared as ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import mdl
from mdl.sim.core import batches
t1 = time.perf_counter()
problem = mdl.load(sys.argv[1])
problem.system
t2 = time.perf_counter()
# The compiled core's first call loads it from its object files (once per process): timed
# apart, one mode from x0 (a pure function: the learning after it is the same).
from mdl.sim.run_mode import run_mode
run_mode(problem.system.modes[0], problem.model.system.x0[None, :], problem.model.simulate)
t2b = time.perf_counter()
r = problem.learn(horizon=int(sys.argv[2]), method=sys.argv[3], max_states=int(sys.argv[4]))
t3 = time.perf_counter()
s = r.stats.seconds
print(json.dumps({"import": t1 - t0, "load": t2 - t1, "core": t2b - t2, "learn": t3 - t2b, "phases": s,
                  "nodes": r.states, "distinct": r.distinct, "integrated": r.stats.integrated, "cost": r.cost,
                  "program": [m.key for m in r.program], "status": r.status}))
"""


def measure(code: Path, problem: str, N: int, method: str, max_states: int) -> dict:
    """One fresh process on the checkout ``code``: its report, wall time and peak memory."""
    env = dict(os.environ, PYTHONPATH=str(code))
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-c", CHILD, problem, str(N), method, str(max_states)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=code)
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    out, err = p.stdout.read(), p.stderr.read()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"N = {N} on {code} failed:\n{err.decode()}")
    rec = json.loads(out)
    rec.update(wall=wall, peak_bytes=usage.ru_maxrss * 1024)  # Linux: kilobytes
    return rec


def summary(runs: list[dict]) -> dict:
    med = lambda f: statistics.median(f(r) for r in runs)
    first = runs[0]
    return {
        "wall": med(lambda r: r["wall"]), "import": med(lambda r: r["import"]), "load": med(lambda r: r["load"]),
        "core": med(lambda r: r.get("core", 0.0)),
        "explore": med(lambda r: r["phases"].get("explore", 0.0)),
        "merge": med(lambda r: r["phases"].get("merge", 0.0)),
        "dp": med(lambda r: r["phases"].get("dp", 0.0) + r["phases"].get("learn", 0.0)),
        "peak": med(lambda r: r["peak_bytes"]), "nodes": first["nodes"], "distinct": first["distinct"],
        "integrated": first["integrated"], "cost": first["cost"], "program": first["program"],
    }


def line(N: int, s: dict) -> str:
    rate = s["integrated"] / s["explore"] if s["explore"] else float("nan")
    return (f"N={N:2d}  {s['wall']:7.2f} s  (start {s['import'] + s['load']:.2f}, core load {s['core']:.2f}, "
            f"explore {s['explore']:.2f} of which "
            f"merge {s['merge']:.2f}, learn+dp {s['dp']:.2f})  {rate / 1e3:6.0f}k transitions/s  "
            f"{s['nodes']:>9,} nodes {s['distinct']:>9,} distinct  {s['peak'] / 2**20:7.0f} MiB  "
            f"{s['peak'] / s['nodes']:6.0f} B/node")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problem", nargs="?", default="programs/planar.mdl")
    ap.add_argument("-N", dest="horizons", type=int, action="append", help="Horizons (default 5 6 7 8).")
    ap.add_argument("--method", default="dp", choices=["q", "dp"])
    ap.add_argument("--rounds", type=int, default=3, help="Runs per horizon (medians).")
    ap.add_argument("--max-states", type=int, default=40_000_000)
    ap.add_argument("--baseline", type=Path, help="Another checkout to compare with, in interleaved rounds.")
    args = ap.parse_args()
    horizons = args.horizons or [5, 6, 7, 8]
    codes = [("this", ROOT)] + ([("baseline", args.baseline.resolve())] if args.baseline else [])
    problem = str((ROOT / args.problem).resolve()) if not Path(args.problem).is_absolute() else args.problem
    for code in codes:  # warm: the compiled core loaded once from disk before timing
        measure(code[1], problem, 2, args.method, args.max_states)
    print(f"{Path(problem).name}, --method {args.method}, {args.rounds} rounds, medians; machine: "
          f"{os.cpu_count()} cores")
    for N in horizons:
        runs = {name: [] for name, _ in codes}
        for _ in range(args.rounds):
            for name, code in codes:
                runs[name].append(measure(code, problem, N, args.method, args.max_states))
        sums = {name: summary(rs) for name, rs in runs.items()}
        for name, s in sums.items():
            print(f"{name:9s}", line(N, s))
        if args.baseline:
            a, b = sums["this"], sums["baseline"]
            same = (a["program"], a["nodes"], a["distinct"]) == (b["program"], b["nodes"], b["distinct"]) \
                and a["cost"] == b["cost"]
            print(f"{'':9s} ratio baseline/this: wall {b['wall'] / a['wall']:.2f}x, explore "
                  f"{b['explore'] / a['explore']:.2f}x, merge {b['merge'] / max(a['merge'], 1e-9):.2f}x, memory "
                  f"{b['peak'] / a['peak']:.2f}x; same program, cost and states: {same}")


if __name__ == "__main__":
    main()
