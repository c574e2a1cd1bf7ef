"""Determinism: the same seed gives byte-identical output in fresh processes; other seeds
give the same optimum.

Fresh processes, each with its own PYTHONHASHSEED, so that nothing can depend on the
order of a set or dict of strings, on addresses, or on state left by an earlier run in
the same interpreter.  (tests/test_learn_cli.py checks the same in one process.)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import mdl
from mdl.learn.learner import learn

pytestmark = pytest.mark.slow  # fresh processes and several seeds per problem

REPO = Path(__file__).resolve().parents[1]
PROGRAMS = REPO / "programs"


def mdl_process(args: list[str], cwd: Path, hashseed: int) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONHASHSEED": str(hashseed)}
    return subprocess.run([sys.executable, "-m", "mdl", *args], cwd=cwd, env=env, capture_output=True,
                          timeout=600, check=False)


@pytest.mark.parametrize("name", ["planar", "maze45"])
def test_same_seed_same_bytes_across_processes(tmp_path, name):
    problem = str(PROGRAMS / f"{name}.mdl")
    runs = []
    for hashseed in (1, 2):
        out = tmp_path / f"run{hashseed}"
        out.mkdir()
        p = mdl_process(["learn", problem, "--seed", "11", "-q", "-o", "best.mdl", "--json"], out, hashseed)
        assert p.returncode == 0, p.stderr.decode()
        runs.append(((out / "best.mdl").read_bytes(), p.stdout))
    (file_a, json_a), (file_b, json_b) = runs
    assert file_a == file_b
    assert json_a == json_b
    # And the file runs as it is, the same program.
    r = mdl_process(["run", "best.mdl", "-q", "--json"], tmp_path / "run1", 3)
    assert r.returncode == 0 and json.loads(r.stdout)["program"] == json.loads(json_a)["program"]


@pytest.mark.parametrize("name", ["planar", "planar_travel", "maze", "maze45", "unicycle"])
def test_different_seeds_give_the_same_optimum(name):
    model = mdl.check(path=str(PROGRAMS / f"{name}.mdl"))
    results = [learn(model, method="q", seed=seed) for seed in (0, 1, 2)]
    exact = {round(r.exact_cost, 12) for r in results}
    assert len(exact) == 1  # the graph does not depend on the seed
    for r in results:
        assert r.optimal, (name, r.seed, r.message)
        assert r.cost == pytest.approx(results[0].cost, rel=1e-12, abs=1e-12)
