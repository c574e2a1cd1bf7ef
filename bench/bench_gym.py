"""The Gymnasium environment (mdl/gym.py) against ``mdl run`` (``Problem.run``) of the same
mode strings, in one run: modes per second, median over interleaved rounds.

Random mode strings of N modes (the file's horizon) are run

* through ``ModeEnv`` with no cache and no action mask (each step runs its mode: the
  simulator's cost plus the environment's), then with the action mask (one probe per mode
  at each new state), then with its cache warm (a second pass over the same strings: what a
  learner that revisits states pays), and through ``gymnasium.make`` (its checker and
  order wrappers);
* through ``Problem.run`` given the modes (simulation only) and given the mode string as
  text (checked against the file first, as ``mdl run --modes`` does).

The rounds are interleaved, because this machine's speed drifts over minutes.

    python bench/bench_gym.py
    python bench/bench_gym.py programs/maze45.mdl --programs 100
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import gymnasium
import numpy as np

import mdl
from mdl.gym import ENV_ID, ModeEnv

ROOT = Path(__file__).resolve().parent.parent


def _env_pass(env, plans) -> int:
    modes = 0
    for acts in plans:
        env.reset()
        for a in acts:
            _obs, _r, terminated, truncated, _info = env.step(a)
            modes += 1
            if terminated or truncated:
                break
    return modes


def _run_pass(problem, plans, as_text: bool) -> int:
    modes = 0
    for acts in plans:
        chosen = [problem.model.modes[a] for a in acts]
        trace = problem.run(" ".join(m.key for m in chosen) if as_text else chosen)
        modes += len(trace.segments)
    return modes


def bench(file: str, programs: int = 200, rounds: int = 5, seed: int = 0) -> list[dict]:
    """Rows of {what, variant, modes_per_s (median), rounds (per round)} for one problem."""
    problem = mdl.load(file)
    N, A = problem.model.learn.horizon, len(problem.model.modes)
    rng = np.random.default_rng(seed)
    plans = [[int(a) for a in rng.integers(0, A, size=N)] for _ in range(programs)]
    warm = ModeEnv(problem)
    _env_pass(warm, plans)  # fill its cache
    variants = {
        ("env", "no cache, no mask"): lambda: _env_pass(ModeEnv(problem, cache=0, action_mask=False), plans),
        ("env", "no cache, with mask"): lambda: _env_pass(ModeEnv(problem, cache=0), plans),
        ("env", "cache warm, with mask"): lambda: _env_pass(warm, plans),
        ("env", "gymnasium.make, no cache, no mask"): lambda: _env_pass(
            gymnasium.make(ENV_ID, problem=problem, cache=0, action_mask=False), plans),
        ("run", "Problem.run(modes)"): lambda: _run_pass(problem, plans, False),
        ("run", "Problem.run(mode string)"): lambda: _run_pass(problem, plans, True),
    }
    rates: dict[tuple[str, str], list[float]] = {k: [] for k in variants}
    for _ in range(rounds):
        for key, fn in variants.items():
            t0 = time.perf_counter()
            modes = fn()
            rates[key].append(modes / (time.perf_counter() - t0))
    return [{"what": what, "variant": variant, "modes_per_s": statistics.median(r), "rounds": r}
            for (what, variant), r in rates.items()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="*", default=[str(ROOT / "programs" / f) for f in ("planar.mdl", "maze45.mdl")])
    ap.add_argument("--programs", type=int, default=200, help="random mode strings of N modes per problem")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for f in args.files:
        rows = bench(f, args.programs, args.rounds, args.seed)
        base = next(r["modes_per_s"] for r in rows if r["variant"] == "Problem.run(modes)")
        print(f"\n{Path(f).name}: {args.programs} random strings of N modes, median of {args.rounds} rounds")
        print(f"{'':38s} {'modes/s':>10s}  {'vs Problem.run(modes)':>22s}  per round")
        for r in rows:
            spread = ", ".join(f"{v:.0f}" for v in r["rounds"])
            print(f"{r['variant']:38s} {r['modes_per_s']:10.0f}  {r['modes_per_s'] / base:21.2f}x  {spread}")


if __name__ == "__main__":
    main()
