"""Transitions per second of mdl's batched simulator against one solve_ivp call per transition.

For the §3.1 planar system (linear modes: mdl's exact affine flow) and the unicycle
(nonlinear: DOP853 in mdl's compiled core), draw a batch of (state, mode)
pairs from the states an N = 5 exploration reaches (``--depth``), then time:

* mdl: ``run_mode`` over the whole batch, grouped by mode (as the explorer calls it);
* baseline: ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-9, atol 1e-12, a terminal event
  on the interrupt's level function) once per transition, with the dynamics written by
  hand in plain numpy, timed on a random sample of the pairs and reported per transition.

And a discrete case, bench/inventory.mdl (a stock with weekly demand; a third of its modes
run to the limit of 10^4 steps): steps per second of the compiled core on one thread, against
the model's numpy closures stepped a batch at a time, as mdl ran discrete modes before
issue 25 (``numpy_batch``), on a sample of the pairs; the results must agree.

Both are checked against a reference (solve_ivp DOP853, rtol 1e-13) on part of the sample,
and the ratio of transitions per second is printed, all in one run:

    python bench/bench_run.py                 # 10^5 pairs, 2000 baseline samples, 5 rounds
    python bench/bench_run.py --pairs 20000 --samples 200 --rounds 2

Two things make a single measurement of the ratio unreliable here, and the bench is built
against both.  The cost of one transition is heavy-tailed (a crossing after a few steps, a
run to the time limit), so a few hundred baseline samples give its mean to only ±25%: the
default is 2000.  And the speed of this (virtual) machine drifts by ±25% over minutes, so
the two sides are timed in interleaved rounds (the whole mdl batch, then a slice of the
baseline sample, and again), and each round's ratio is printed beside the overall one.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import scipy.integrate as si

import mdl
from mdl.base import numba_env
from mdl.learn.explorer import Explorer, explore
from mdl.sim.compile.compiled_system import CompiledSystem
from mdl.sim.core import threads
from mdl.sim.run_mode import run_mode

ROOT = Path(__file__).resolve().parent.parent
RTOL = 1e-9  # set by --rtol


def pairs_from_exploration(model, depth: int, count: int, rng):
    """(states, mode indices) drawn from the states an exploration of ``depth`` reaches."""
    ex = Explorer(model)
    explore(ex, depth)
    xs = ex.index.xs[: ex.size]
    rows = rng.integers(0, xs.shape[0], count)
    modes = rng.integers(0, len(model.modes), count)
    return xs[rows].copy(), modes


# ---- hand-written baselines: what a straightforward implementation would write ---------
def planar_baseline(model):
    A = {"k1": np.array([[1.0, 0.1], [0.0, -1.0]]), "k2": np.array([[-1.0, 0.0], [-0.2, 2.0]])}
    delta, M = 0.75, 1.0

    def problem(mode):
        law = mode.law.key
        name, j = mode.interrupt.key.rstrip("]").split("[")
        idx = 1 if name == "xi1" else 0
        level = M * delta ** int(j)
        f = lambda t, x, a=A[law]: a @ x

        def event(t, x):
            return level - x[idx] ** 2

        event.terminal, event.direction = True, 1
        return f, event

    return problem


def unicycle_baseline(model):
    goal = np.array([4.0, 3.0])

    def law(name, x):
        th = x[2]
        if name == "go":
            d = goal - x[:2]
            h = np.array([np.cos(th), np.sin(th)])
            return 1.0, 2.0 * np.arctan2(h[0] * d[1] - h[1] * d[0], h @ d)
        return {"left": (1.0, 1.0), "right": (1.0, -1.0), "away": (0.25, -2.0)}[name]

    def problem(mode):
        name = mode.law.key
        key = mode.interrupt.key

        def f(t, y):
            v, w = law(name, y)
            return np.array([v * np.cos(y[2]), v * np.sin(y[2]), w, abs(v)])

        if key.startswith("near"):
            r = 0.25 * int(key[5:-1])
            event = lambda t, y: r - np.hypot(*(y[:2] - goal))
        elif key.startswith("ran"):
            j = int(key[4:-1])
            event = lambda t, y: y[3] - j
        else:
            def event(t, y):
                d = goal - y[:2]
                return np.cos(y[2]) * d[0] + np.sin(y[2]) * d[1] - 0.999 * np.hypot(*d)
        event.terminal, event.direction = True, 1
        return f, event

    return problem


def baseline_run(problem, mode, x, method="RK45", rtol=1e-9, atol=1e-12, extra=0, T=100.0, max_step=np.inf):
    f, event = problem(mode)
    y0 = np.concatenate([x, np.zeros(extra)])
    if event(0.0, y0) > 0:  # already true at entry: a no-op, as mdl defines it
        return 0.0, x
    sol = si.solve_ivp(f, (0.0, T), y0, method=method, rtol=rtol, atol=atol, events=event, max_step=max_step)
    if sol.t_events[0].size:
        return float(sol.t_events[0][0]), sol.y_events[0][0][: x.size]
    return np.inf, sol.y[: x.size, -1]


def bench(name: str, file: str, baseline, extra: int, pairs: int, samples: int, depth: int, rng, rounds: int = 5,
          ref_samples: int = 200) -> dict:
    model = mdl.check(path=ROOT / "programs" / file)
    system = CompiledSystem(model)
    X, modes = pairs_from_exploration(model, depth, pairs, rng)
    # The same tolerance as the baseline's solve_ivp (rtol 1e-9), so that the ratio
    # compares equal accuracy targets; the measured errors of both are printed.
    sim = dataclasses.replace(model.simulate, rtol=RTOL)
    # Warm up: the model's machine code (milliseconds) and, once per installation, the core.
    t0 = time.perf_counter()
    system.compile_native()
    for a in range(len(model.modes)):
        run_mode(system.modes[a], X[:5000], sim)
    warm = time.perf_counter() - t0
    problem = baseline(model)
    pick = rng.choice(pairs, size=min(samples, pairs), replace=False)
    ours_t, base_t, base = [], [], []
    for part in np.array_split(pick, rounds):
        t0 = time.perf_counter()
        tau = np.empty(pairs)
        xe = np.empty_like(X)
        for a in range(len(model.modes)):
            sel = modes == a
            if sel.any():
                out = run_mode(system.modes[a], X[sel], sim)
                tau[sel], xe[sel] = out.tau, out.x
        ours_t.append((time.perf_counter() - t0) / pairs)
        t0 = time.perf_counter()
        base += [baseline_run(problem, model.modes[modes[i]], X[i], extra=extra) for i in part]
        base_t.append((time.perf_counter() - t0) / len(part))
    per, base_time = float(np.mean(ours_t)), float(np.mean(base_t))
    check = pick[:ref_samples]
    # The reference takes short steps (max_step 0.01) so that it cannot step over a
    # crossing that enters and leaves the interrupt set within one step.
    ref = [baseline_run(problem, model.modes[modes[i]], X[i], "DOP853", 1e-13, 1e-15, extra, max_step=0.01)
           for i in check]
    # Pairs whose start lies on the interrupt surface (it ended the previous mode) are
    # left out of the comparison: the reference calls the interrupt true there (g >= 0),
    # mdl applies the design's right-limit rule (true only if the flow enters the set).
    finite = [j for j, (t, _) in enumerate(ref) if np.isfinite(t) and t > 0]

    def err(est):
        """Max relative errors of event time and state, and how many events were missed."""
        missed = [j for j in finite if abs(est[j][0] - ref[j][0]) > 1e-4 * (1 + ref[j][0])]
        ok = [j for j in finite if j not in missed] or [0]
        dt = max(abs(est[j][0] - ref[j][0]) / (1 + ref[j][0]) for j in ok)
        dx = max(np.max(np.abs(est[j][1] - ref[j][1]) / (1 + np.abs(ref[j][1]))) for j in ok)
        return dt, dx, len(missed)

    ours_est = [(tau[i], xe[i]) for i in check]  # mdl's results are the same in every round
    return {
        "name": name, "pairs": pairs, "samples": len(pick), "per_ours": per, "per_base": base_time,
        "ratio": base_time / per, "rounds": [b / o for b, o in zip(base_t, ours_t)], "warm": warm,
        "err_ours": err(ours_est), "err_base": err(base[: len(check)]),
    }


def numpy_batch(cm, X0: np.ndarray, sim) -> tuple[np.ndarray, np.ndarray]:
    """(steps, end states) of a discrete mode from the rows of X0 by the model's numpy
    closures, a batch at a time: mdl's discrete stepping before issue 25 (level semantics;
    a row ends by its interrupt, NaN, divergence or the limit)."""
    sysc, clocks = cm.system, cm.system.model.system.clocks
    B = X0.shape[0]
    steps, xe = np.zeros(B), X0.copy()
    C = np.zeros((B, len(clocks)))
    rows = np.flatnonzero(~np.asarray(cm.guard(X0, cm.law(X0) if cm.uses_input else None, C), dtype=bool))
    X, C = X0[rows], C[rows]
    for _ in range(min(int(sim.time_limit), 200_000)):
        if rows.size == 0:
            break
        U = cm.law(X)
        Xn = np.asarray(sysc.flow(X, U, None), dtype=float)
        if sysc.running is not None:
            sysc.running(Xn, U, None)  # the cost of the step, as the stepping summed it
        C = C.copy()
        for k, clock in enumerate(clocks):
            if clock.kind == "steps":
                C[:, k] += 1
            else:
                d = Xn[:, list(clock.coords)] - X[:, list(clock.coords)]
                C[:, k] += np.sqrt(np.sum(d * d, axis=1))
        finite = np.all(np.isfinite(Xn), axis=1)
        end = ~finite | (np.asarray(cm.guard(Xn, cm.law(Xn) if cm.uses_input else None, C), dtype=bool) & finite)
        end |= finite & (np.max(np.abs(Xn), axis=1) > sim.divergence)
        steps[rows[end]], xe[rows[end]] = C[end, 0], Xn[end]
        rows, X, C = rows[~end], Xn[~end], C[~end]
    steps[rows], xe[rows] = C[:, 0], X
    return steps, xe


def bench_discrete(file: str, pairs: int, samples: int, depth: int, rng, rounds: int, time_limit=None) -> dict:
    """Steps per second of the core on one thread, and of numpy_batch, on pairs drawn from
    an exploration of ``depth``; interleaved rounds, as for the continuous cases.
    ``time_limit``: steps per mode, instead of the file's."""
    model = mdl.check(path=ROOT / "bench" / file)
    system = CompiledSystem(model)
    X, modes = pairs_from_exploration(model, depth, pairs, rng)
    sim = model.simulate if time_limit is None else dataclasses.replace(model.simulate, time_limit=float(time_limit))
    threads.set_threads(1)
    for a in range(len(model.modes)):
        run_mode(system.modes[a], X[:100], sim)  # warm up
    pick = rng.choice(pairs, size=min(samples, pairs), replace=False)
    ours, base, agree = [], [], True  # (steps, seconds) per round
    # Each round the baseline steps the sampled pairs of some of the modes, one batch a mode
    # (as the explorer gave a chunk's states to a mode).
    for group in np.array_split(rng.permutation(len(model.modes)), rounds):
        part = pick[np.isin(modes[pick], group)]
        t0 = time.perf_counter()
        tau = np.empty(pairs)
        for a in range(len(model.modes)):
            sel = modes == a
            tau[sel] = run_mode(system.modes[a], X[sel], sim).tau
        ours.append((tau.sum(), time.perf_counter() - t0))
        t0, count = time.perf_counter(), 0.0
        for a in np.unique(modes[part]):
            rows = part[modes[part] == a]
            steps, _ = numpy_batch(system.modes[a], X[rows], sim)
            count += steps.sum()
            agree &= bool(np.array_equal(steps, tau[rows]))
        base.append((count, time.perf_counter() - t0))
    threads.set_threads(numba_env.num_threads())
    rate = lambda runs: sum(n for n, _ in runs) / sum(t for _, t in runs)
    return {"name": file, "pairs": pairs, "samples": len(pick), "steps_ours": rate(ours), "steps_base": rate(base),
            "transitions": pairs * rounds / sum(t for _, t in ours), "ratio": rate(ours) / rate(base), "agree": agree,
            "rounds": [(n / t) / (m / u) for (n, t), (m, u) in zip(ours, base)]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=100_000)
    ap.add_argument("--samples", type=int, default=2000,
                    help="Baseline transitions timed (a random sample of the pairs).")
    ap.add_argument("--rounds", type=int, default=5, help="Interleaved rounds of mdl and baseline timing.")
    ap.add_argument("--ref-samples", type=int, default=200, help="Sample pairs checked against the reference.")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--depth", type=int, default=5,
                    help="Draw the pairs from the states an exploration to this N reaches.")
    ap.add_argument("--rtol", type=float, default=1e-9, help="mdl's Runge-Kutta rtol (default: the baseline's).")
    args = ap.parse_args()
    global RTOL
    RTOL = args.rtol
    rng = np.random.default_rng(args.seed)
    rows = [
        bench("planar (linear, exact flow)", "planar.mdl", planar_baseline, 0, args.pairs, args.samples, args.depth,
              rng, args.rounds, args.ref_samples),
        bench("unicycle (nonlinear, DOP853)", "unicycle.mdl", unicycle_baseline, 1, args.pairs, args.samples,
              args.depth, rng, args.rounds, args.ref_samples),
    ]
    print(f"{'system':30} {'pairs':>7} {'mdl/s':>10} {'solve_ivp/s':>11} {'ratio':>7}  "
          f"{'mdl: err t, x, missed':>24}  {'solve_ivp: err t, x, missed':>28}")
    for r in rows:
        eo, eb = r["err_ours"], r["err_base"]
        print(f"{r['name']:30} {r['pairs']:7d} {1 / r['per_ours']:10.0f} {1 / r['per_base']:11.1f} "
              f"{r['ratio']:6.0f}x  {eo[0]:8.1e} {eo[1]:8.1e} {eo[2]:4d}    {eb[0]:8.1e} {eb[1]:8.1e} {eb[2]:4d}")
    for r in rows:
        print(f"{r['name']}: ratio per round " + ", ".join(f"{q:.0f}x" for q in r["rounds"])
              + f" (baseline: {r['samples']} samples over {len(r['rounds'])} rounds)")
    print("(err: max relative error of event time and end state on the checked samples, against solve_ivp DOP853 "
          "rtol 1e-13 with max_step 0.01; missed: events found more than 1e-4 away, i.e. a crossing "
          "stepped over; warm-up incl. compile: " + ", ".join(f"{r['warm']:.1f} s" for r in rows) + ")")
    d = bench_discrete("inventory.mdl", args.pairs, args.samples, min(args.depth, 4), rng, args.rounds)
    print(f"\n{'discrete system':30} {'pairs':>7} {'steps/s, 1 thread':>18} {'transitions/s':>14} "
          f"{'numpy steps/s':>14} {'ratio':>7}  agree")
    print(f"{d['name']:30} {d['pairs']:7d} {d['steps_ours']:18.3g} {d['transitions']:14.0f} {d['steps_base']:14.3g} "
          f"{d['ratio']:6.0f}x  {d['agree']}")
    print(f"{d['name']}: ratio per round " + ", ".join(f"{q:.0f}x" for q in d["rounds"])
          + f" (numpy: the model's closures stepped a batch at a time, as mdl did before issue 25, on {d['samples']} "
          "of the pairs; agree: the same number of steps for every sampled pair)")


if __name__ == "__main__":
    main()
