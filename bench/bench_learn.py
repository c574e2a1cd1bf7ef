"""``mdl learn`` on the §3.1 planar problem against a straightforward implementation of the
paper's loop, for N = 5, 6, 7 (and 8 with --n8), in one run.

The straightforward implementation (``paper_loop`` below) is the §3 algorithm written
plainly: a dict Q-table, a random known state and a random mode per iteration, and one
``solve_ivp`` call (RK45, rtol 1e-9, terminal event) per iteration, since it keeps no
cache of transitions.  It takes hours at N = 5, so it is timed on a sample of its loop
(``--paper-iterations``, default 300) and extrapolated to the number of updates mdl's
learner needed to converge at the same N: time per iteration x updates.  That is a lower
bound of its real time, because a plain loop needs at least as many updates.

mdl's time is reported by phase (exploration, of which merging, learning, DP verification)
with the peak memory of the process.

    python bench/bench_learn.py
    python bench/bench_learn.py --n8
"""

from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path

import numpy as np
import scipy.integrate as si

import mdl
from mdl.learn.learner import learn

ROOT = Path(__file__).resolve().parent.parent
A = {1: np.array([[1.0, 0.1], [0.0, -1.0]]), 2: np.array([[-1.0, 0.0], [-0.2, 2.0]])}
MODES = [(i, j) for i in (1, 2) for j in range(1, 6)]


def transition(x, mode):
    """One mode of §3.1 by solve_ivp: law k_i until x_{3-i}^2 < M delta^j."""
    i, j = mode
    idx = 1 if i == 1 else 0
    level = 0.75**j

    def event(t, y):
        return level - y[idx] ** 2

    event.terminal, event.direction = True, 1
    if event(0.0, x) > 0:
        return x
    sol = si.solve_ivp(lambda t, y: A[i] @ y, (0.0, 100.0), x, method="RK45", rtol=1e-9, atol=1e-12, events=event)
    return sol.y_events[0][0] if sol.t_events[0].size else None


def paper_loop(N: int, iterations: int, rng) -> float:
    """The paper's loop, plainly; returns seconds per iteration."""
    key = lambda x: tuple(np.round(x, 6))
    x0 = np.array([1.0, 1.0])
    states = {key(x0): (x0, 0)}
    Q: dict = {}
    t0 = time.perf_counter()
    for _ in range(iterations):
        known = [v for v in states.values() if v[1] < N]
        x, k = known[rng.integers(len(known))]
        m = MODES[rng.integers(len(MODES))]
        nxt = transition(x, m)
        if nxt is None:
            Q[(key(x), k, m)] = np.inf
            continue
        kk = key(nxt)
        if kk not in states:
            states[kk] = (nxt, k + 1)
        best = min([Q.get((kk, k + 1, b), 1e300) for b in MODES] + [float(np.hypot(*nxt))])
        Q[(key(x), k, m)] = best  # alpha = 1, gamma = 1, zero running cost
    return (time.perf_counter() - t0) / iterations


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paper-iterations", type=int, default=300)
    ap.add_argument("--n8", action="store_true", help="Also run N = 8 (minutes, about 2 GB).")
    ap.add_argument("--method", default="q", choices=["q", "dp"])
    args = ap.parse_args()
    model = mdl.check(path=ROOT / "programs" / "planar.mdl")
    rng = np.random.default_rng(0)
    horizons = [5, 6, 7] + ([8] if args.n8 else [])
    learn(model, horizon=3, method=args.method)  # one-time loading (the compiled core, from its object files)
    print(f"{'N':>2} {'total s':>8} {'explore':>8} {'(merge)':>8} {'learn':>7} {'dp':>6} {'states':>8} {'distinct':>9} "
          f"{'updates':>10} {'optimal':>7} {'peak MB':>8} {'paper loop (est.) s':>20} {'ratio':>8}")
    for N in horizons:
        t0 = time.perf_counter()
        r = learn(model, horizon=N, method=args.method, seed=0)
        total = time.perf_counter() - t0
        per = paper_loop(N, args.paper_iterations, rng) if N <= 7 else float("nan")
        est = per * max(r.updates, r.pairs)
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        sec = r.stats.seconds
        print(f"{N:2d} {total:8.2f} {sec.get('explore', 0):8.2f} {sec.get('merge', 0):8.2f} {sec.get('learn', 0):7.2f} "
              f"{sec.get('dp', 0):6.2f} "
              f"{r.states:8d} {r.distinct:9d} {r.updates:10d} {r.optimal!s:>7} {peak:8.0f} {est:20.0f} "
              f"{est / total:7.0f}x")
    print(f"(paper loop: {args.paper_iterations} iterations timed per N, extrapolated to mdl's update count)")


if __name__ == "__main__":
    main()
