"""Exploration and DP on a local Ray cluster of 1 and 2 workers against one process, and a
written projection for longer horizons on many nodes, from the measured costs.

    python bench/bench_cluster.py              # planar, N = 7, 3 rounds
    python bench/bench_cluster.py -N 8 --rounds 1 --cores-per-node 32

Each round explores the same problem and solves it by exact DP: in this process
(``Explorer``, ``dp.solve``), with the states on W shards (``shards.ShardedExplorer``, what
``--cluster`` runs), and with the frontiers' batches as tasks and the graph in this process
(``cluster.RayFarm``, what ``--cluster`` runs for a problem that prunes), on a local cluster
of W worker CPUs (``ray.init(num_cpus=W)``, started before timing; the workers' first load of
the core is paid in a warm-up run). The graphs and the optimum must be equal. The projection
extrapolates the states per layer by the growth of the last two measured layers and prices
each layer with:

- expansion: pairs x the measured seconds per pair of one core (spread over the cluster);
- merge: new end states x the measured seconds per state, in one process (``RayFarm``) or
  over the owners' shards;
- shuffle: each end state sent to its owner (n floats, its n-integer cell and an 8-byte key);
- the driver: 8 bytes per new state (its key, for its id), sorted;
- memory: the measured bytes per state (transition table, states, cells).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

import mdl
from mdl.learn.dp import solve
from mdl.learn.explorer import Explorer, TransitionTable, explore

ROOT = Path(__file__).resolve().parent.parent


def timed_explore(model, N: int, farm=None) -> tuple[float, Explorer]:
    ex = Explorer(model, farm=farm)
    t0 = time.perf_counter()
    explore(ex, N)
    return time.perf_counter() - t0, ex


def timed_shards(model, system, N: int) -> tuple[float, Explorer, float]:
    from mdl.learn.shards import ShardedExplorer

    t0 = time.perf_counter()
    sx = ShardedExplorer(model, system, max_states=10**9)
    sx.explore(N)
    value = sx.solve(exactly=False).value
    seconds = time.perf_counter() - t0
    ex, _, _ = sx.gather()
    return seconds, ex, value


def solved(model, N: int, farm=None) -> tuple[float, Explorer, float]:
    t0 = time.perf_counter()
    ex = Explorer(model, farm=farm)
    value = solve(ex, explore(ex, N)).value
    return time.perf_counter() - t0, ex, value


def same(a: Explorer, b: Explorer) -> bool:
    S = a.size
    return S == b.size and np.array_equal(a.table.next[:S], b.table.next[:S]) and \
        np.array_equal(a.index.xs[:S], b.index.xs[:S])


def project(ex: Explorer, seconds: float, N: int, targets: list[int], nodes: list[int], cores: int) -> list[str]:
    st = ex.stats
    per_pair = (seconds - st.seconds.get("merge", 0.0)) / st.integrated  # one process: its threads
    per_state = st.seconds.get("merge", 0.0) / max(1, st.integrated)  # each end state is merged
    A, n = ex.A, ex.model.system.n
    bytes_state = A * TransitionTable.STATE_BYTES + 8 * n + 8 * n + 8  # a shard's row, x, cell, slot
    layers = st.per_depth
    growth = layers[-1] / max(1, layers[-2])
    out = [f"measured at N = {N}: {st.integrated:,} pairs, {per_pair * 1e6:.2f} us per pair (this process), "
           f"{per_state * 1e9:.0f} ns per merged end state, {bytes_state} B per state; layers grow "
           f"{growth:.2f}x per depth", "",
           "| N | states | pairs (last layer) | shuffle (last layer) | keys to the driver (last layer) | memory | "
           "nodes | expansion | merge in one process | merge on the shards |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for target in targets:
        sizes = list(layers) + [layers[-1] * growth ** k for k in range(1, target - N + 1)]
        states = sum(sizes)
        pairs = sizes[-2] * A  # the last expanded layer
        total_pairs = sum(sizes[:-1]) * A
        shuffle = pairs * (16 * n + 8)
        driver = sizes[-1] * 8
        for k in nodes:
            expand = total_pairs * per_pair * 2 / (k * cores)  # per_pair was on this machine's 2 cores
            here = total_pairs * per_state
            sharded = here / k
            out.append(f"| {target} | {states:,.0f} | {pairs:,.0f} | {shuffle / 2**30:.1f} GiB | "
                       f"{driver / 2**30:.1f} GiB | {states * bytes_state / 2**30:,.0f} GiB | {k} x {cores} cores | "
                       f"{expand:,.0f} s | "
                       f"{here:,.0f} s | {sharded:,.0f} s |")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problem", nargs="?", default="programs/planar.mdl")
    ap.add_argument("-N", type=int, default=7)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--cores-per-node", type=int, default=16)
    args = ap.parse_args()
    import ray

    from mdl.learn.cluster import RayFarm

    problem = mdl.load(ROOT / args.problem)
    model, system = problem.model, problem.system
    timed_explore(model, 3)  # the core loaded here before timing
    alone = [solved(model, args.N) for _ in range(args.rounds)]
    t_alone = statistics.median(t for t, _, _ in alone)
    print(f"{Path(args.problem).name}, N = {args.N}, explore + exact DP, medians of {args.rounds}; machine: 2 cores")
    print(f"one process: {t_alone:.2f} s")
    for workers in (1, 2):
        ray.init(num_cpus=workers, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
        try:
            farm = RayFarm(model, model.simulate)
            for way, run in (("states on shards", lambda: timed_shards(model, system, args.N)),
                             ("batches as tasks", lambda: solved(model, args.N, farm))):
                run()  # the workers' first load of the core, not timed
                runs = [run() for _ in range(args.rounds)]
                t = statistics.median(s for s, _, _ in runs)
                print(f"Ray, {workers} worker{'s' * (workers > 1)}, {way}: {t:.2f} s ({t_alone / t:.2f}x one process); "
                      f"same graph and optimum: {all(same(alone[0][1], ex) and v == alone[0][2] for _, ex, v in runs)}")
        finally:
            ray.shutdown()
    print()
    t_explore = statistics.median(ex.stats.seconds["explore"] for _, ex, _ in alone)
    print("\n".join(project(alone[0][1], t_explore, args.N, [11, 12], [8, 32], args.cores_per_node)))


if __name__ == "__main__":
    main()
