"""Learning over a set of starts (learn.starts): the product machine against exhaustive
enumeration of every mode string over the starts, K = 1 against today's single-start
answer, and the robust optimum never worse than the single-start one on the same starts.

The enumeration is independent of mdl's learning code: every string of at most N modes is
run from every start, layer by layer, by ``run_mode`` alone (a batch per mode), with the
interpreter's rules written out here (chi-infinity, the goal ends a start's program, the
weights gamma^k or gamma^t, the terminal cost where it stops).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import mdl
from mdl.model.start_set import starts_from_text
from mdl.sim.run_mode import NOOP, run_mode

PLANAR = "programs/planar.mdl"


def grid(half: float, center=(1.0, 1.0), side: int = 3) -> np.ndarray:
    """A side x side grid of starts round ``center``, of half-width ``half``."""
    axis = np.linspace(-half, half, side)
    return np.array([[center[0] + a, center[1] + b] for a in axis for b in axis])


def brute_force(problem: mdl.Problem, starts: np.ndarray, horizon: int, objective: str):
    """(best objective, every string with it, the objective of every string) over every
    string of at most ``horizon`` modes, each start run by the interpreter's rules."""
    model, system = problem.model, problem.system
    cost_model, sim = model.cost, model.simulate
    K, A = starts.shape[0], len(model.modes)
    # One row per (string, start): state, alive, finished, total so far, modes run, time.
    x = starts.copy()
    alive = np.ones(K, bool)
    done = np.zeros(K, bool)
    total = np.zeros(K)
    k_run = np.zeros(K)
    t = np.zeros(K)
    strings: list[tuple[int, ...]] = [()]
    values: dict[tuple[int, ...], float] = {}

    def stop_values(x, alive, done, total, k_run, t):
        with np.errstate(all="ignore"):
            term = np.asarray(system.terminal_cost(x), float)
            end = np.where(done, total, total + cost_model.weight(k_run, t) * term)
        end = np.where(alive & np.isfinite(end), end, np.inf).reshape(-1, K)
        return end.mean(axis=1) if objective == "mean" else end.max(axis=1)

    for depth in range(horizon + 1):
        for s, v in zip(strings, stop_values(x, alive, done, total, k_run, t)):
            values[s] = float(v)
        if depth == horizon:
            break
        parts = []
        for a in range(A):
            nx, nalive, ndone, ntotal, nk, nt = (x.copy(), alive.copy(), done.copy(), total.copy(), k_run.copy(),
                                                 t.copy())
            run = alive & ~done
            if run.any():
                o = run_mode(system.modes[a], x[run], sim)
                ok = (o.cause <= NOOP) & np.isfinite(o.cost)
                w = cost_model.weight(k_run[run], t[run])
                ntotal[run] = total[run] + w * o.cost
                nk[run] = k_run[run] + 1
                nt[run] = t[run] + o.tau
                nx[run] = o.x
                nalive[run] = ok
                if model.cost.goal is not None:
                    with np.errstate(all="ignore"):
                        hit = ok & np.asarray(system.at_goal(o.x), bool)
                        term = np.asarray(system.terminal_cost(o.x), float)
                    idx = np.flatnonzero(run)
                    ntotal[idx[hit]] += cost_model.weight(nk[idx[hit]], nt[idx[hit]]) * term[hit]
                    ndone[idx[hit]] = True
            parts.append((nx, nalive, ndone, ntotal, nk, nt))
        # Row order: by parent string, then mode (so strings stay in lexicographic order).
        S = len(strings)

        def joined(i):
            tail = parts[0][i].shape[1:]
            return np.stack([p[i].reshape(S, K, *tail) for p in parts], axis=1).reshape(S * A * K, *tail)

        x, alive, done, total, k_run, t = (joined(i) for i in range(6))
        strings = [s + (a,) for s in strings for a in range(A)]
    best = min(values.values())
    return best, [s for s, v in values.items() if v <= best + 1e-12 * (1 + abs(best))], values


def names(problem, ids) -> list[str]:
    return [problem.model.modes[a].key for a in ids]


@pytest.mark.slow
@pytest.mark.parametrize("half", [1e-3, 3e-3])
@pytest.mark.parametrize("objective", ["mean", "max"])
def test_planar_grid_is_the_exhaustive_optimum(planar, half, objective):
    """N = 5 over a 3 x 3 grid: 111,111 strings from 9 starts, both methods."""
    starts = grid(half)
    best, argmins, values = brute_force(planar, starts, 5, objective)
    for method in ("dp", "q"):
        r = planar.learn(method=method, starts=starts, objective=objective)
        ids = tuple(planar.model.modes.index(m) for m in r.program)
        assert r.optimal and r.status == "ok", r.message
        assert r.cost == pytest.approx(best, rel=1e-12, abs=1e-12)
        assert values[ids] == pytest.approx(r.cost, rel=1e-12)  # the enumeration's own cost of it
        assert ids in argmins, (names(planar, ids), [names(planar, s) for s in argmins])
        assert r.exact_cost == pytest.approx(best, rel=1e-9)
        # The single-start optimum, on the same starts, is never better.
        nominal = tuple(planar.model.modes.index(m) for m in r.nominal.program)
        assert r.nominal.over.value == pytest.approx(values[nominal], rel=1e-12)
        assert r.cost <= r.nominal.over.value


def test_small_grid_against_enumeration_quick(planar):
    """The quick suite's version: N = 3 from 4 starts (1,111 strings), both objectives."""
    starts = grid(3e-3, side=2)
    for objective in ("mean", "max"):
        best, argmins, _ = brute_force(planar, starts, 3, objective)
        r = planar.learn(horizon=3, method="dp", starts=starts, objective=objective)
        assert r.cost == pytest.approx(best, rel=1e-12, abs=1e-12)
        assert tuple(planar.model.modes.index(m) for m in r.program) in argmins


def test_one_start_is_todays_answer(planar):
    """K = 1 at x0: the same program, the same cost to the last bit, the same machine."""
    for method in ("dp", "q"):
        plain = planar.learn(method=method)
        one = planar.learn(method=method, starts="[[1, 1]]")
        assert one.program == plain.program
        assert repr(one.cost) == repr(plain.cost) and repr(one.exact_cost) == repr(plain.exact_cost)
        assert (one.states, one.distinct, one.pairs, one.updates) == (plain.states, plain.distinct, plain.pairs,
                                                                       plain.updates)
        assert one.over.size == 1 and one.over.costs[0] == plain.cost
        text = one.program_text(PLANAR)
        assert "program best = " + " ".join(m.key for m in plain.program) in text


def test_one_start_elsewhere_is_the_optimum_from_there(planar):
    """K = 1 away from x0 is the single-start problem from that start."""
    point = [1.002, 0.999]
    r = planar.learn(method="dp", starts=[point])
    moved = mdl.load(open(PLANAR).read().replace("state x = [1, 1]", f"state x = [{point[0]}, {point[1]}]"),
                     file=PLANAR).learn(method="dp")
    assert names(planar, [planar.model.modes.index(m) for m in r.program]) == [m.key for m in moved.program]
    assert r.cost == moved.cost


def test_robust_is_never_worse_than_nominal(planar):
    for seed in (0, 1, 2):
        r = planar.learn(method="dp", starts="box([0.997, 0.997], [1.003, 1.003], 16)", seed=seed)
        assert r.cost <= r.nominal.over.value * (1 + 1e-12)
        assert len(r.over.costs) == 16


def test_box_points_are_reproducible_and_seeded(planar):
    s = planar.start_set("box([0.9, 0.9], [1.1, 1.1], 64)")
    a, b, c = s.resolve(0), s.resolve(0), s.resolve(1)
    assert a.shape == (64, 2) and np.array_equal(a, b) and not np.array_equal(a, c)
    assert ((a >= 0.9) & (a <= 1.1)).all()
    assert np.array_equal(a, np.random.default_rng(0).uniform([0.9, 0.9], [1.1, 1.1], size=(64, 2)))


# ---- costs that are not decomposable: carried in the node ----------------------------------

YARD = """
problem yard
system continuous { state p = [0, 0]  input u[2]  flow p' = u }
law east: u = [1, 0]
law north: u = [0, 1]
interrupt go[j in 1..3]: t >= 0.5 * j
modes {east, north} * {go[1..3]}
cost {
  running: 0.2 + 0.1 * p[1]
  mode: 0.05
  terminal: 5 * norm(p - [1.5, 1.5])
  goal: norm(p - [1.5, 1.5]) < 0.3
  %s
}
learn { horizon: 4 }
"""


@pytest.mark.parametrize("discount", ["", "discount: 0.9 per mode", "discount: 0.8 per time"])
@pytest.mark.parametrize("objective", ["mean", "max"])
def test_running_costs_goal_and_discounts_against_enumeration(discount, objective):
    """Running, per-mode and terminal costs, a goal that ends a start's program (starts
    reach it after different numbers of modes) and both discounts: the product (carried
    where the objective is not a sum) against every string of at most 4 modes."""
    problem = mdl.load(YARD % discount)
    starts = np.array([[0.0, 0.0], [0.4, -0.1], [-0.2, 0.5], [0.5, 0.5]])
    best, argmins, values = brute_force(problem, starts, 4, objective)
    assert np.isfinite(best)
    for method in ("dp", "q"):
        r = problem.learn(method=method, starts=starts, objective=objective)
        ids = tuple(problem.model.modes.index(m) for m in r.program)
        assert r.optimal, r.message
        assert r.cost == pytest.approx(best, rel=1e-9)
        assert values[ids] == pytest.approx(r.cost, rel=1e-12)
        assert r.exact_cost == pytest.approx(best, rel=1e-9)
        assert r.learned_cost == pytest.approx(best, rel=1e-9)


def test_a_start_in_chi_infinity_makes_the_pair_chi_infinity():
    """A mode that diverges from one start only is never chosen, for either objective,
    though it is the best from every other start."""
    text = """
system continuous { state x = 1  input u  flow x' = u }
law up: u = x
law down: u = -1
interrupt high: x > 2
interrupt low: x < 0.5
modes (up, high), (down, low)
cost { terminal: (x - 2.5)^2 }
simulate { time_limit: 5 }
learn { horizon: 1 }
"""
    problem = mdl.load(text)
    # From x = -0.5, 'up' runs away from 2 (x' = x < 0) and ends by the time limit.
    starts = np.array([[1.0], [1.2], [-0.5]])
    for objective in ("mean", "max"):
        r = problem.learn(method="dp", starts=starts, objective=objective)
        assert [m.key for m in r.program] != ["(up, high)"]
        assert np.isfinite(r.cost)
    alone = problem.learn(method="dp", starts=starts[:2])
    assert [m.key for m in alone.program] == ["(up, high)"]


def test_starts_in_the_file_and_on_the_command_line_agree(tmp_path):
    text = open(PLANAR).read().replace("learn {", "learn {\n  starts: box([0.998, 0.998], [1.002, 1.002], 8)\n"
                                       "  objective: max\n", 1)
    assert "starts:" in text
    path = tmp_path / "robust.mdl"
    path.write_text(text)
    from_file = mdl.load(path).learn(method="dp")
    given = mdl.load(PLANAR).learn(method="dp", starts="box([0.998, 0.998], [1.002, 1.002], 8)", objective="max")
    assert [m.key for m in from_file.program] == [m.key for m in given.program]
    assert from_file.cost == given.cost
    assert from_file.over.objective == "max"


@pytest.mark.parametrize("value, message", [
    ("[[1, 1], [1, 2, 3]]", "start 2 must be a state of 2 components, got 3 components"),
    ("box([1, 1], [0.5, 2], 4)", "the box is empty"),
    ("box([1, 1], [2, 2], 0)", "the box's count is a whole number of at least 1"),
    ("box([1, 1], [2, 2], 20000)", "past the limit"),
    ("[]", "needs at least one point"),
    ("7", "a list of points or a box"),
    ('"points.csv"', "a list of points or a box"),
    ("[[1, 1], [1, 1 / 0]]", "no finite value"),
])
def test_bad_start_sets_are_positioned_errors(value, message):
    text = open(PLANAR).read().replace("learn {", f"learn {{ starts: {value} ", 1)
    d = mdl.diagnose(text, file="bad.mdl")
    assert d.errors, value
    err = d.errors[0]
    assert message in err.message
    assert err.span.line == text[: text.index("starts:")].count("\n") + 1
    with pytest.raises(mdl.UsageError) as info:
        starts_from_text(value, 2)
    assert message in info.value.message


def test_objective_needs_starts():
    text = open(PLANAR).read().replace("learn {", "learn { objective: max ", 1)
    with pytest.raises(mdl.CheckError, match="give 'starts' too"):
        mdl.load(text)
    with pytest.raises(mdl.UsageError, match="give the starts too"):
        mdl.load(PLANAR).learn(objective="max")


def test_command_line_text_cannot_add_statements():
    for text in ['1] } include "x.mdl" learn { starts: [1', "[[1, 1]] } simulate { time_limit: 1e-9"]:
        with pytest.raises(mdl.UsageError) as info:
            starts_from_text(text, 2)
        assert info.value.exit_code == 2
        assert "--starts:1:" in info.value.render()


def test_every_string_is_enumerated():
    """The enumeration itself: 1 + 10 + 100 strings at N = 2 from two starts, and the empty
    program's objective is the starts' terminal costs."""
    p = mdl.load(PLANAR)
    starts = np.array([[1.0, 1.0], [0.5, 0.2]])
    _, _, values = brute_force(p, starts, 2, "mean")
    assert len(values) == 111
    assert values[()] == pytest.approx((np.sqrt(2) + np.hypot(0.5, 0.2)) / 2)
    for s in itertools.islice(values, 20):
        run = [p.run(tuple(p.model.modes[a] for a in s), x0=x).cost for x in starts]
        assert values[s] == pytest.approx(np.mean(run), rel=1e-12)


def test_a_box_past_the_float_range_is_a_positioned_error():
    with pytest.raises(mdl.UsageError, match="too wide to draw from"):
        starts_from_text("box([-1e308, -1e308], [1e308, 1e308], 3)", 2)


def test_a_program_that_brings_some_starts_home_is_ok():
    """With a goal, the verdict asks whether a program ends on it from any start: one that
    brings two of three starts to the goal is the exact optimum, status ok."""
    p = mdl.load(YARD % "")
    r = p.learn(method="dp", horizon=3, starts=np.array([[0.0, 0.0], [0.4, -0.1], [-0.2, 0.5]]))
    assert r.status == "ok" and r.optimal, r.message
    assert "goal" in r.over.ends and "end" in r.over.ends


def test_a_per_time_discount_past_the_float_range_is_said_not_read_as_chi_infinity():
    text = """
system continuous { state x = 0  input u  flow x' = u }
law go: u = 1
law back: u = -1
interrupt long: t >= 1100
interrupt short: t >= 1
modes (go, long), (back, short)
cost { running: 1  terminal: if x < 1000 then 1e6 else 0  discount: 0.5 per time }
simulate { time_limit: 2000 }
learn { horizon: 2 }
"""
    p = mdl.load(text)
    with pytest.raises(mdl.MdlRuntimeError, match="pass the float range after about 1023 time units"):
        p.learn(method="dp", starts=[[0.0], [0.5]])
    assert p.learn(method="dp", starts=[[0.0]]).optimal  # one start: no carried costs


def test_a_start_set_with_a_goal_needs_a_merge_tolerance_that_tells_finished_from_not():
    p = mdl.load((YARD % "").replace("learn { horizon: 4 }", "learn { horizon: 2  merge_tol: 0.5 }"))
    with pytest.raises(mdl.UsageError, match="merge_tol at most 0.1"):
        p.learn(method="dp", starts=[[0.0, 0.0], [0.4, -0.1]])


def test_a_start_set_made_in_code_is_checked_as_the_file_s():
    from mdl.model.ir import StartSet

    p = mdl.load(PLANAR)
    for bad, message in ((np.zeros((20001, 2)), "past the limit"), (np.zeros((3, 3)), "points of 2 components"),
                         (StartSet(points=np.array([[1.0, np.nan]])), "finite"),
                         (StartSet(low=np.array([1.0, 1.0]), high=np.array([0.0, 2.0]), count=4), "empty")):
        with pytest.raises(mdl.UsageError, match=message):
            p.learn(method="dp", horizon=1, starts=bad)
    with pytest.raises(TypeError, match="starts"):
        p.learn(starts=object())
