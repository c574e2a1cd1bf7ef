"""Exploration on a Ray cluster (``mdl learn --cluster``): the same bytes as one process.

A real local cluster of two worker CPUs is started by ``ray start --head`` for the module,
and the command line reaches it as a user would: through ``RAY_ADDRESS`` with
``--cluster ray``, and through its client address with ``--cluster ray://HOST:PORT``.
The states live on two shards (learn/shards.py); a problem that prunes sends its batches
as tasks (learn/cluster.py's RayFarm).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mdl

ROOT = Path(__file__).resolve().parent.parent
PROGRAMS = ROOT / "programs"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _mdl(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mdl", *args], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, **(env or {})}, timeout=600)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A local Ray cluster with 2 worker CPUs: (GCS address, client address)."""
    # Without tokens, on the head and on every client (this process, which reads it when
    # it first imports ray, and the commands it starts): Ray turns them on where a token
    # file is in ~/.ray, from an earlier Ray.
    auth = pytest.MonkeyPatch()
    auth.setenv("RAY_AUTH_MODE", "disabled")
    pytest.importorskip("ray")
    ray_bin = Path(sys.executable).parent / "ray"
    if not ray_bin.exists():
        ray_bin = Path(shutil.which("ray") or "ray")
    port, client = _free_port(), _free_port()
    temp = tmp_path_factory.mktemp("ray")
    start = subprocess.run(
        [str(ray_bin), "start", "--head", "--num-cpus=2", f"--port={port}", f"--ray-client-server-port={client}",
         "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={temp}"],
        capture_output=True, text=True, timeout=300)
    assert start.returncode == 0, start.stderr
    try:
        yield f"127.0.0.1:{port}", f"ray://127.0.0.1:{client}"
    finally:
        subprocess.run([str(ray_bin), "stop", "--force", "--grace-period", "1"], capture_output=True, timeout=300)
        auth.undo()


@pytest.mark.slow
@pytest.mark.parametrize("name, N", [("planar", 6), ("unicycle", 3)])  # exact affine modes; Runge-Kutta ones
def test_the_cluster_gives_the_bytes_of_one_process(cluster, name, N):
    gcs, _ = cluster
    problem = str(PROGRAMS / f"{name}.mdl")
    for extra in (["--json"],):  # (the text of a cluster's run: in the client-address test)
        alone = _mdl("learn", problem, "-N", str(N), "--method", "dp", "-q", *extra)
        spread = _mdl("learn", problem, "-N", str(N), "--method", "dp", "-q", "--cluster", "ray", *extra,
                      env={"RAY_ADDRESS": gcs})
        assert alone.returncode == spread.returncode == 0, spread.stderr
        assert spread.stdout == alone.stdout  # program, cost, states, pairs: every byte
    record = json.loads(spread.stdout)
    assert record["optimal"] and record["states"] > 1000


@pytest.mark.slow
def test_a_cluster_named_by_its_client_address_gives_the_same_program(cluster):
    _, client = cluster
    alone = _mdl("learn", str(PROGRAMS / "planar.mdl"), "-N", "3", "-q")
    spread = _mdl("learn", str(PROGRAMS / "planar.mdl"), "-N", "3", "-q", "--cluster", client)
    assert spread.returncode == 0, spread.stderr
    assert spread.stdout == alone.stdout


@pytest.mark.slow
def test_a_graph_too_big_for_this_machine_is_solved_on_the_shards(cluster):
    # The transition table may take 20 kB here: the graph of planar N = 4 (1561 states)
    # is not gathered, and the shards' backward sweeps give the optimum and its program.
    gcs, _ = cluster
    problem = str(PROGRAMS / "planar.mdl")
    alone = json.loads(_mdl("learn", problem, "-N", "4", "--method", "dp", "--json").stdout)
    small = {"RAY_ADDRESS": gcs, "MDL_MAX_TABLE_BYTES": "20000"}
    done = _mdl("learn", problem, "-N", "4", "--method", "q", "--json", "--cluster", "ray", env=small)
    assert done.returncode == 0, done.stderr
    spread = json.loads(done.stdout)
    for key in ("program", "cost", "exact_cost", "learned_cost", "optimal", "states", "distinct_states",
                "pairs", "states_per_depth", "merges", "integrated"):
        assert spread[key] == alone[key], key
    assert spread["method"] == "dp"
    assert "does not fit this machine for Q-learning" in spread["message"]
    assert "exact DP on the cluster answered" in spread["message"]


@pytest.mark.slow
def test_a_shard_worker_lost_mid_layer_is_retried_without_losing_states(cluster, tmp_path):
    import ray

    from mdl.learn import shard_tasks
    from mdl.learn.dp import solve
    from mdl.learn.explorer import Explorer, explore
    from mdl.learn.shards import ShardedExplorer

    gcs, _ = cluster
    model = mdl.load(PROGRAMS / "planar.mdl").model
    one = Explorer(model)
    layers = explore(one, 4)
    best = solve(one, layers)
    marker = str(tmp_path / "killed")

    def merge(*args):  # the first merge anywhere kills its worker, as a lost node would
        if not os.path.exists(marker):
            open(marker, "w").close()
            os._exit(1)
        return shard_tasks.merge_task(*args)

    ray.init(address=gcs, logging_level="ERROR", log_to_driver=False)
    try:
        sx = ShardedExplorer(model, one.system, max_states=10**6, tasks={"merge": merge})
        assert sx.explore(4) is None
        found = sx.solve(exactly=False)
        ex, spread, V = sx.gather()
    finally:
        ray.shutdown()
    assert os.path.exists(marker)  # a worker did die
    assert (found.value, found.program) == (best.value, best.program)
    assert ex.size == one.size and ex.stats.integrated == one.stats.integrated
    assert np.array_equal(ex.index.xs[: one.size], one.index.xs[: one.size])
    assert np.array_equal(ex.table.next[: one.size], one.table.next[: one.size])
    every = np.arange(one.size)
    for name in ("tau", "cost", "cause", "rate"):
        assert np.array_equal(ex.table.column(name, every), one.table.column(name, every), equal_nan=name != "cause")
    assert all(np.array_equal(a, b) for a, b in zip(spread.depth, layers.depth))
    assert all(np.array_equal(a, b) for a, b in zip(V, best.V))


@pytest.mark.slow
def test_memory_exhausted_on_a_worker_keeps_the_layers_finished(cluster):
    import ray

    from mdl.learn import shard_tasks
    from mdl.learn.cluster import ClusterFault
    from mdl.learn.dp import solve
    from mdl.learn.explorer import Explorer, explore
    from mdl.learn.shards import ShardedExplorer

    gcs, _ = cluster
    model = mdl.load(PROGRAMS / "planar.mdl").model
    one = Explorer(model)
    best = solve(one, explore(one, 2))

    def settle(digest, model_and_sim, merged, gids, *earlier):  # a node out of memory at layer 3
        if len(earlier) == 3:
            raise ray.exceptions.OutOfMemoryError("Task was killed due to the node running low on memory.")
        return shard_tasks.settle_task(digest, model_and_sim, merged, gids, *earlier)

    ray.init(address=gcs, logging_level="ERROR", log_to_driver=False)
    try:
        sx = ShardedExplorer(model, one.system, max_states=10**6, tasks={"settle": settle})
        stop = sx.explore(5)
        found = sx.solve(exactly=False)
    finally:
        ray.shutdown()
    assert isinstance(stop, ClusterFault) and stop.reason == "cluster_fault"
    assert "the Ray cluster failed (OutOfMemoryError: Task was killed due to the node running low" in str(stop)
    assert sx.horizon == 2 and sx.stats.per_depth == one.stats.per_depth  # the layers before the fault, whole
    assert (found.value, found.program) == (best.value, best.program)


@pytest.mark.slow
def test_the_state_limit_on_a_cluster_keeps_the_best_program_of_the_layers_finished(cluster):
    gcs, _ = cluster
    done = _mdl("learn", str(PROGRAMS / "planar.mdl"), "-N", "6", "--method", "dp", "--json", "--max-states", "5000",
                "--cluster", "ray", env={"RAY_ADDRESS": gcs})
    record = json.loads(done.stdout)
    assert record["stopped"] == "state_limit" and record["status"] == "incomplete"
    assert len(record["states_per_depth"]) - 1 < 6 and record["program"] and np.isfinite(record["cost"])
    depth = len(record["states_per_depth"]) - 1
    alone = json.loads(_mdl("learn", str(PROGRAMS / "planar.mdl"), "-N", str(depth), "--method", "dp",
                            "--json").stdout)
    assert record["program"] == alone["program"] and record["exact_cost"] == alone["exact_cost"]


def _kill_once(marker: str):
    """A task that kills its own worker process the first time it runs anywhere."""
    from mdl.learn.cluster import expand_task

    def task(digest, model_and_sim, X):
        if not os.path.exists(marker):
            open(marker, "w").close()
            os._exit(1)  # the worker dies mid-layer, as a lost node would
        return expand_task(digest, model_and_sim, X)

    return task


@pytest.mark.slow
def test_a_worker_lost_mid_layer_is_retried_without_losing_states(cluster, tmp_path):
    import ray

    from mdl.learn.cluster import RayFarm
    from mdl.learn.dp import solve
    from mdl.learn.explorer import Explorer, explore

    gcs, _ = cluster
    model = mdl.load(PROGRAMS / "planar.mdl").model
    one = Explorer(model)
    best = solve(one, explore(one, 4))
    ray.init(address=gcs, logging_level="ERROR", log_to_driver=False)
    try:
        farm = RayFarm(model, model.simulate, task=_kill_once(str(tmp_path / "killed")))
        spread = Explorer(model, farm=farm)
        again = solve(spread, explore(spread, 4))
    finally:
        ray.shutdown()
    assert (tmp_path / "killed").exists()  # a worker did die
    assert spread.size == one.size and spread.stats.integrated == one.stats.integrated
    assert np.array_equal(spread.index.xs[: one.size], one.index.xs[: one.size])
    assert np.array_equal(spread.table.next[: one.size], one.table.next[: one.size])
    assert again.value == best.value


@pytest.mark.slow
def test_a_cluster_that_cannot_be_reached_is_one_line_and_no_file(tmp_path):
    out = tmp_path / "best.mdl"
    for args, env in ((["--cluster", f"ray://127.0.0.1:{_free_port()}"], {}),
                      (["--cluster", "ray"], {"RAY_ADDRESS": f"127.0.0.1:{_free_port()}"})):
        done = _mdl("learn", str(PROGRAMS / "planar.mdl"), "-N", "3", "-o", str(out), *args, env=env)
        assert done.returncode == 3, done.stderr
        assert done.stderr.strip().count("\n") == 0 and "cannot reach the Ray cluster at" in done.stderr
        assert not out.exists()


@pytest.mark.slow
def test_a_cluster_that_is_not_one_is_a_usage_error():
    done = _mdl("learn", str(PROGRAMS / "planar.mdl"), "-N", "2", "--cluster", "spark://x:1")
    assert done.returncode == 2 and "'spark://x:1' is not a cluster" in done.stderr


def test_without_the_ray_extra_the_cluster_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails, as without the extra
    with pytest.raises(mdl.MdlRuntimeError, match=r"needs the ray extra: pip install 'mdl\[ray\]'"):
        mdl.load(PROGRAMS / "planar.mdl").learn(horizon=2, cluster="ray")


@pytest.mark.slow
def test_a_client_connection_the_head_fails_to_start_is_tried_once_more():
    # A busy head's client server can miss the start-up of a client's process once
    # ("Initialization failure from server"); a second failure is the user's error to see.
    from mdl.learn.cluster import init_ray

    class Flaky:
        def __init__(self, failures):
            self.failures, self.calls = failures, []

        def init(self, **options):
            self.calls.append("init")
            if self.calls.count("init") <= self.failures:
                raise ConnectionAbortedError("Initialization failure from server:\n")

        def shutdown(self):
            self.calls.append("shutdown")

    once = Flaky(1)
    init_ray(once, "ray://127.0.0.1:10001")
    assert once.calls == ["init", "shutdown", "init"]
    twice = Flaky(2)
    with pytest.raises(ConnectionAbortedError):
        init_ray(twice, "ray://127.0.0.1:10001")
    local = Flaky(1)  # a GCS address or a local cluster: Ray's own retries, none of ours
    with pytest.raises(ConnectionAbortedError):
        init_ray(local, None)


@pytest.mark.slow
@pytest.mark.parametrize("objective, prune", [("mean", "none"), ("max", "none"), ("mean", "bound")])
def test_a_start_set_on_the_cluster_gives_the_bytes_of_one_process(cluster, tmp_path, objective, prune):
    """The product machine of a start set (learn/product.py) on the shards, and as tasks
    where the problem prunes: every byte of ``mdl learn --json`` as one process."""
    gcs, _ = cluster
    text = (PROGRAMS / "planar.mdl").read_text().replace("learn {", f"learn {{ prune: {prune} ", 1)
    problem = tmp_path / "planar.mdl"
    problem.write_text(text)
    args = ("learn", str(problem), "-N", "4", "--method", "dp", "-q", "--json", "--objective", objective,
            "--starts", "box([0.997, 0.997], [1.003, 1.003], 6)")
    alone = _mdl(*args)
    spread = _mdl(*args, "--cluster", "ray", env={"RAY_ADDRESS": gcs})
    assert alone.returncode == spread.returncode == 0, spread.stderr
    assert spread.stdout == alone.stdout
    record = json.loads(spread.stdout)
    assert record["starts"] == 6 and record["objective"] == objective and record["nominal"]["cost"] >= record["cost"]
