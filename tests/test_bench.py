"""The speed bench still runs, and what it reports about accuracy holds on a small batch.

bench/bench_run.py is not part of the package, so nothing else would notice when it
breaks.  Here it runs on a small batch (pairs from an N = 3 exploration, a handful of
baseline samples, two rounds); only the accuracy is asserted, never a timing.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench_run():
    spec = importlib.util.spec_from_file_location("bench_run", REPO / "bench" / "bench_run.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(("file", "baseline", "extra"), [("planar.mdl", "planar_baseline", 0),
                                                        ("unicycle.mdl", "unicycle_baseline", 1)])
@pytest.mark.slow
def test_bench_run_small_batch(bench_run, file, baseline, extra):
    rng = np.random.default_rng(0)
    r = bench_run.bench(file, file, getattr(bench_run, baseline), extra, pairs=2000, samples=24, depth=3, rng=rng,
                        rounds=2, ref_samples=12)
    assert len(r["rounds"]) == 2 and r["samples"] == 24
    assert r["per_ours"] > 0 and r["per_base"] > 0 and np.isfinite(r["ratio"])
    err_t, err_x, missed = r["err_ours"]
    assert missed == 0  # mdl steps over no crossing the reference finds
    assert err_t < 1e-7 and err_x < 1e-6  # at rtol 1e-9, against DOP853 at rtol 1e-13
    assert np.isfinite(r["err_base"][0])


def test_bench_run_discrete_case_agrees_with_numpy_stepping(bench_run):
    r = bench_run.bench_discrete("inventory.mdl", 400, 60, 2, np.random.default_rng(0), 2, time_limit=100)
    assert r["agree"] and len(r["rounds"]) == 2
    assert r["steps_ours"] > 0 and r["steps_base"] > 0


@pytest.mark.slow
def test_bench_startup_times_commands_and_baselines_in_one_table():
    spec = importlib.util.spec_from_file_location("bench_startup", REPO / "bench" / "bench_startup.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    names = ["help", "check", "lsp"]
    times = module.measure([REPO], names, runs=1, warm=False)
    assert all(len(v) == 1 and v[0] > 0 for v in times.values())
    lines = module.table(times, [REPO], names).splitlines()
    assert len(lines) == 1 + len(module.BASELINES) + len(names)
    assert lines[1 + len(module.BASELINES)].startswith("mdl --help") and lines[-1].startswith("mdl lsp")
    assert lines[-1].split()[-2].endswith("*")  # the language server is held to lark + numpy (x lark)
    assert "floor_numba_call.py" in lines[3]  # the third floor: one cached numba call
