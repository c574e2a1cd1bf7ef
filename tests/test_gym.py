"""mdl as a Gymnasium environment (mdl/gym.py).

The environment is checked by gymnasium's own ``check_env``; a step must be the run of one
mode exactly as ``mdl run`` runs it (rewards, durations, no-ops, goal, chi-infinity, the
terminal cost at the horizon); and a tabular Q-learner written against the Gymnasium API
alone finds the optimum ``mdl learn`` finds on maze45.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import math
import subprocess
import sys
import warnings
from collections import defaultdict
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mdl
from mdl.gym import ENV_ID, ModeEnv

ROOT = Path(__file__).resolve().parent.parent
PLANAR = str(ROOT / "programs" / "planar.mdl")
MAZE45 = str(ROOT / "programs" / "maze45.mdl")
DRIFT = (ROOT / "tests" / "cases" / "drift.mdl").read_text()  # a mode that never fires


@pytest.fixture(scope="module")
def maze45():
    return mdl.load(MAZE45)


def play(env, actions, **reset):
    """Reset, then step the actions: (total reward, weighted total, observations, infos, last flags)."""
    obs, info = env.reset(**reset)
    total, weighted, seen, infos, flags = 0.0, 0.0, [obs], [info], None
    for a in actions:
        obs, r, terminated, truncated, info = env.step(a)
        total += r
        weighted += info["weight"] * r
        seen.append(obs)
        infos.append(info)
        flags = (terminated, truncated)
        if terminated or truncated:
            break
    return total, weighted, seen, infos, flags


# -- the Gymnasium API --------------------------------------------------------------------


@pytest.mark.parametrize("file", [PLANAR, MAZE45])
def test_check_env_passes_without_a_warning(file):
    env = gymnasium.make(ENV_ID, problem=file)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium's checker warns through warnings.warn
        check_env(env.unwrapped)


def test_check_env_with_a_loaded_problem_and_the_options(planar):
    # A Problem holds machine code and cannot be deep-copied: the spec records its path.
    env = gymnasium.make(ENV_ID, problem=planar, start_box=([0.5, 0.5], [1.5, 1.5]), stop_action=True,
                         chi_penalty=1e6, render_mode="ansi")
    assert env.spec.kwargs["problem"] == PLANAR
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.reset(seed=1)
    assert env.render().startswith("modes 0/5, t = 0, x = [")


def test_the_entry_point_is_declared_and_registers():
    (ep,) = [e for e in importlib.metadata.entry_points(group="gymnasium.envs") if e.value.startswith("mdl.")]
    assert ep.value == "mdl.gym:register_envs"
    gymnasium.registry.pop(ENV_ID, None)
    ep.load()()
    assert gymnasium.spec(ENV_ID).entry_point == "mdl.gym:ModeEnv"


@pytest.mark.slow
def test_import_mdl_does_not_import_gymnasium_and_make_imports_mdl_gym():
    code = ("import sys, mdl, mdl.learn.graph\n"
            "assert 'gymnasium' not in sys.modules and 'networkx' not in sys.modules\n"
            "import gymnasium\n"
            f"env = gymnasium.make('mdl.gym:{ENV_ID}', problem={PLANAR!r})\n"
            "print(env.unwrapped.mode_names[0], env.action_space.n)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[0] == "(k1, xi1[1]) 10"


def test_spaces_and_the_order_of_the_modes(planar, maze45):
    env = gymnasium.make(ENV_ID, problem=PLANAR)
    u = env.unwrapped
    assert u.mode_names == tuple(m.key for m in planar.model.modes)
    assert u.mode_names[:2] == ("(k1, xi1[1])", "(k1, xi1[2])") and u.mode_names[5] == "(k2, xi2[1])"
    assert env.action_space == gymnasium.spaces.Discrete(10)
    space = env.observation_space
    assert space.dtype == np.float64 and space.shape == (2,)
    assert np.all(space.high == planar.model.simulate.divergence) and np.all(space.low == -space.high)
    maze = ModeEnv(maze45)
    assert maze.mode_names[:10] == ("(north, go[1])",) + tuple(f"(north, go[{m}])" for m in range(2, 10)) + (
        "(south, go[1])",)
    assert maze.action_space.n == 45


# -- a step is a mode as mdl run runs it --------------------------------------------------


def test_the_learned_program_earns_minus_its_cost(planar):
    result = planar.learn()
    acts = [planar.model.modes.index(m) for m in result.program]
    env = gymnasium.make(ENV_ID, problem=PLANAR)
    total, weighted, seen, infos, flags = play(env, acts)
    assert abs(total + result.cost) < 1e-9 and abs(weighted + result.cost) < 1e-9
    assert flags == (False, True)  # truncated at N = 5, where the terminal cost is paid
    assert infos[-1]["terminal_cost"] == pytest.approx(result.trace.terminal_cost, abs=1e-12)
    for seg, obs, info in zip(result.trace.segments, seen[1:], infos[1:]):
        assert tuple(obs) == seg.state and info["duration"] == seg.duration and info["mode"] == seg.mode
        assert info["cause"] == seg.cause and info["rate"] == abs(seg.rate)
    with pytest.raises(mdl.UsageError, match="reset"):
        env.unwrapped.step(0)


@pytest.mark.parametrize("discount", ["0.9 per mode", "0.8 per time"])
def test_weights_follow_the_one_discount_rule(discount):
    # A running cost (time) and a discount: sum_k weight_k * reward_k = -(the run's cost).
    text = Path(PLANAR).read_text().replace("terminal: norm(x)",
                                            f"terminal: norm(x)\n  running: 1\n  discount: {discount}")
    problem = mdl.load(text)
    env = ModeEnv(problem)
    rng = np.random.default_rng(3)
    for _ in range(10):
        acts = [int(a) for a in rng.integers(0, 10, size=5)]
        trace = problem.run([problem.model.modes[a] for a in acts])
        _total, weighted, _seen, infos, flags = play(env, acts)
        assert flags == (False, True) and trace.status == "ok"
        assert abs(weighted + trace.cost) < 1e-9 * (1 + trace.cost)
        assert all(i["discount"] < 1 or i["duration"] == 0 for i in infos[1:])


def test_an_episode_ends_where_and_as_mdl_run_ends_the_program():
    # One stepper of programs (sim/run_program.ProgramRun) for both: zeno (two no-ops in a
    # row here), chi-infinity and the horizon end an episode at the mode and with the cause
    # and the cost of mdl run.
    text = Path(PLANAR).read_text() + "\nsimulate {\n  max_zero_length: 1\n}\n"
    problem = mdl.load(text.replace("terminal: norm(x)", "terminal: norm(x)\n  running: 1\n  discount: 0.8 per time"))
    env = ModeEnv(problem, action_mask=False)
    rng = np.random.default_rng(11)
    causes = set()
    for _ in range(40):
        acts = [int(a) for a in rng.integers(0, 10, size=5)]
        trace = problem.run([problem.model.modes[a] for a in acts])
        _total, weighted, _seen, infos, flags = play(env, acts)
        assert len(infos) - 1 == len(trace.segments)
        assert [i["duration"] for i in infos[1:]] == [seg.duration for seg in trace.segments]
        if trace.status == "incomplete":
            assert flags == (True, False) and infos[-1]["cause"] == trace.cause and weighted == -math.inf
        else:
            assert flags == (False, True) and trace.cause == "end"
            assert abs(weighted + trace.cost) < 1e-12 * (1 + trace.cost)
        causes.add(trace.cause)
    assert {"zeno", "end"} <= causes


def test_the_action_mask_marks_the_noops_mdl_run_finds(planar, maze45):
    for problem, env in ((planar, ModeEnv(planar)), (maze45, ModeEnv(maze45))):
        rng = np.random.default_rng(0)
        checked = 0
        for _ in range(6):
            obs, info = env.reset()
            for _k in range(4):
                runs = [problem.run([m], x0=obs).segments[0].cause for m in problem.model.modes]
                assert info["action_mask"].tolist() == [int(c != "noop") for c in runs]
                checked += sum(c == "noop" for c in runs)
                obs, _r, term, trunc, info = env.step(int(rng.integers(env.action_space.n)))
                if term or trunc:
                    break
        assert checked > 0 or problem is maze45  # planar has no-ops, maze45's go[m] never holds at entry


def test_the_goal_terminates_at_mdls_optimum(maze45):
    result = maze45.learn(method="dp")
    acts = [maze45.model.modes.index(m) for m in result.program]
    env = gymnasium.make(ENV_ID, problem=MAZE45)
    total, _w, seen, infos, flags = play(env, acts)
    assert flags == (True, False) and infos[-1]["goal"] and total == -result.cost == -6.0
    assert tuple(seen[-1]) == (9.0, 9.0)


def test_chi_infinity_terminates():
    env = ModeEnv(DRIFT)
    assert env.mode_names[2] == "(down, never)"
    obs, _ = env.reset()
    obs, r, terminated, truncated, info = env.step(2)
    assert (r, terminated, truncated, info["cause"]) == (-math.inf, True, False, "time_limit")
    assert obs in env.observation_space and info["action_mask"].tolist() == [0, 0, 0]
    penalised = ModeEnv(DRIFT, chi_penalty=1000.0)
    penalised.reset()
    assert penalised.step(2)[1] == -1000.0


def test_reset_seeds_a_random_start_from_a_box(planar):
    env = ModeEnv(planar, start_box=([0.0, -1.0], [2.0, 1.0]))
    a = env.reset(seed=7)[0]
    assert np.array_equal(a, env.reset(seed=7)[0]) and not np.array_equal(a, env.reset(seed=8)[0])
    starts = np.array([env.reset()[0] for _ in range(50)])
    assert np.all(starts >= [0.0, -1.0]) and np.all(starts <= [2.0, 1.0])
    assert np.array_equal(env.reset(options={"x0": [0.3, 0.4]})[0], [0.3, 0.4])
    other = ModeEnv(planar).reset(seed=7, options={"start_box": ([5, 5], [6, 6])})[0]
    assert np.all((other >= 5) & (other <= 6))
    with pytest.raises(mdl.UsageError, match="low"):
        ModeEnv(planar, start_box=([1, 1], [0, 0]))
    with pytest.raises(mdl.UsageError, match="components"):
        env.reset(options={"x0": [1, 2, 3]})


def test_the_stop_action_and_the_horizon(planar):
    env = ModeEnv(planar, horizon=2, stop_action=True)
    assert env.action_space.n == 11 and env.action_names[-1] == "stop"
    _obs, info = env.reset()
    assert info["action_mask"][-1] == 1
    _obs, r, terminated, truncated, info = env.step(10)
    assert (terminated, truncated) == (True, False) and r == -math.sqrt(2)  # the empty program
    env.reset()
    env.step(0)
    _obs, r, terminated, truncated, info = env.step(5)
    assert (terminated, truncated) == (False, True) and r == -info["terminal_cost"]
    exact = Path(PLANAR).read_text().replace("horizon: 5", "horizon: 5\n  exactly: true")
    with pytest.raises(mdl.UsageError, match="exactly"):
        ModeEnv(exact, stop_action=True)
    with pytest.raises(mdl.MdlError, match="horizon"):
        ModeEnv(planar, horizon=0)
    with pytest.raises(mdl.UsageError, match="action"):
        env.reset()
        env.step(11)


def test_the_cache_changes_nothing(planar):
    rng = np.random.default_rng(5)
    plans = [[int(a) for a in rng.integers(0, 10, size=5)] for _ in range(20)]
    cached, fresh = ModeEnv(planar), ModeEnv(planar, cache=0, action_mask=False)
    for acts in plans * 2:
        a, b = play(cached, acts), play(fresh, acts)
        assert a[0] == b[0] and all(np.array_equal(x, y) for x, y in zip(a[2], b[2]))
        assert [i.get("duration") for i in a[3]] == [i.get("duration") for i in b[3]]
    assert fresh._transitions == {} and fresh.reset()[1]["action_mask"] is None


# -- a learner that knows only Gymnasium --------------------------------------------------


@pytest.mark.slow
def test_a_tabular_q_learner_finds_mdls_optimum_on_maze45(maze45):
    """Plain Q-learning over (observation, step) with optimistic values (every cost is >= 0,
    so Q = 0 is above every return), greedy with random ties: it stops when the greedy
    episode earns what its Q-value promised, which optimism makes the optimum."""
    env = gymnasium.make(ENV_ID, problem=MAZE45)
    rng = np.random.default_rng(0)
    nA = env.action_space.n
    Q = defaultdict(lambda: np.zeros(nA))

    def greedy(q):
        best = np.flatnonzero(q == q.max())
        return int(best[rng.integers(best.size)])

    def episode(learn: bool) -> float:
        obs, _info = env.reset(seed=0)
        k, total = 0, 0.0
        while True:
            q = Q[(tuple(obs), k)]
            a = greedy(q)
            obs, r, terminated, truncated, _info = env.step(a)
            total += r
            k += 1
            ended = terminated or truncated  # the terminal cost is in r: no bootstrap past it
            if learn:
                q[a] = r if ended else r + Q[(tuple(obs), k)].max()  # deterministic: alpha = 1
            if ended:
                return total

    for n in range(1, 50_001):
        episode(True)
        if n % 200 == 0:
            promised = Q[(tuple(env.reset(seed=0)[0]), 0)].max()
            if episode(False) == promised:
                break
    result = maze45.learn()
    assert -promised == result.cost == 6.0


@pytest.mark.slow
def test_the_bench_runs():
    spec = importlib.util.spec_from_file_location("bench_gym", ROOT / "bench" / "bench_gym.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    rows = bench.bench(PLANAR, programs=4, rounds=2, seed=0)
    assert {r["what"] for r in rows} >= {"env", "run"} and all(r["modes_per_s"] > 0 for r in rows)
