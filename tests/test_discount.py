"""A discount per time is a discount over time (issue 29, item 3): the running cost is
integrated as the integral of gamma^t l(x) dt inside every mode, a per-mode cost is paid at
gamma^t of the time its mode ends and the terminal cost at gamma^T of the program's end, so
one path costs the same however it is cut into modes. Checked against closed forms, against
solve_ivp of the discounted integrand, and in discrete time."""

from __future__ import annotations

import math

import pytest
from scipy.integrate import solve_ivp

import mdl

EAST = """
system continuous {{ state p = [0, 0]  input u[2]  flow p' = u }}
law east: u = {law}
interrupt leg[j in 1..6]: t >= j
modes (east, leg[1..6])
cost {{ {cost}  discount: 0.9 per time }}
"""
CONSTANT = "[1, 0]"  # a straight mode: its cost in closed form (sim/run_straight.py)
CURVED = "[1 + 0.1 * sin(p[2]), 0]"  # the same motion (p[2] stays 0), on the compiled core
SIX = (1 - 0.9 ** 6) / math.log(1 / 0.9)  # the integral of 0.9^t from 0 to 6: 4.44719729278579


@pytest.mark.parametrize("law", [CONSTANT, CURVED])
@pytest.mark.parametrize("string", ["(east, leg[6])", "(east, leg[3]) (east, leg[3])",
                                    "(east, leg[1]) (east, leg[2]) (east, leg[3])", " ".join(["(east, leg[1])"] * 6)])
def test_a_path_costs_the_same_however_it_is_cut(law, string):
    p = mdl.load(EAST.format(law=law, cost="running: 1"))
    trace = p.run(string)
    assert trace.status == "ok" and trace.final_state[0] == pytest.approx(6.0, abs=1e-9)
    assert trace.cost == pytest.approx(SIX, rel=1e-9)
    assert SIX == pytest.approx(4.44719729278579, rel=1e-13)


@pytest.mark.parametrize("law", [CONSTANT, CURVED])
def test_a_per_mode_cost_and_the_terminal_cost_are_paid_when_they_are_paid(law):
    p = mdl.load(EAST.format(law=law, cost="mode: 1  terminal: 10"))
    trace = p.run("(east, leg[2]) (east, leg[1])")
    assert trace.cost == pytest.approx(0.9 ** 2 + 0.9 ** 3 + 10 * 0.9 ** 3, rel=1e-12)


def test_a_nonlinear_running_cost_is_the_discounted_integral():
    """x' = -x from 1 until t >= 2, running cost x^2, 0.8 per time: the integral of
    0.8^t e^(-2t) from 0 to 2, against solve_ivp at tight tolerance."""
    p = mdl.load("""
system continuous { state x = 1  input u  flow x' = u }
law decay: u = -x
interrupt two: t >= 2
modes (decay, two)
cost { running: x^2  discount: 0.8 per time }
""")
    trace = p.run("(decay, two)")
    ref = solve_ivp(lambda t, y: [-y[0], 0.8 ** t * y[0] ** 2], (0, 2), [1.0, 0.0], rtol=1e-12, atol=1e-14).y[1, -1]
    closed = (math.exp((math.log(0.8) - 2) * 2) - 1) / (math.log(0.8) - 2)
    assert ref == pytest.approx(closed, rel=1e-10)
    assert trace.cost == pytest.approx(closed, rel=1e-9)


def test_in_discrete_time_each_step_is_paid_at_its_end():
    """Three steps of running cost 1 at 0.5 per time: 0.5 + 0.25 + 0.125, however cut."""
    p = mdl.load("""
system discrete { state s = 0  input u  next s = s + u }
law up: u = 1
interrupt n[j in 1..3]: steps >= j
modes (up, n[1..3])
cost { running: 1  discount: 0.5 per time }
""")
    for string in ("(up, n[3])", "(up, n[1]) (up, n[2])", "(up, n[1]) (up, n[1]) (up, n[1])"):
        assert p.run(string).cost == pytest.approx(0.875, rel=1e-12), string


def test_learning_no_longer_splits_a_leg_to_save_cost():
    """Under the old weighting (a mode's whole cost at gamma^(its start)) splitting a leg
    was cheaper and the learner did it; now every cut of the 6-unit leg costs the same, and
    the fewest modes reach it."""
    p = mdl.load(EAST.format(law=CONSTANT, cost="running: 1  terminal: 100 * abs(p[1] - 6)  goal: p[1] >= 6"))
    r = p.learn(method="dp", horizon=6)
    assert [m.key for m in r.program] == ["(east, leg[6])"]
    assert r.cost == pytest.approx(SIX, rel=1e-9) and r.optimal


PLANAR_TIMED = """
problem planar_timed
system continuous { state x = [1, 1]  input u[2]  flow x' = u }
law k1: u = [[1, 0.1], [0, -1]] * x
law k2: u = [[-1, 0], [-0.2, 2]] * x
interrupt xi1[j in 1..5]: x[2]^2 < 0.75^j
interrupt xi2[j in 1..5]: x[1]^2 < 0.75^j
modes (k1, xi1[1..5]), (k2, xi2[1..5])
cost { running: 0.3 * (x[1]^2 + x[2]^2)  mode: 0.05  terminal: norm(x)  discount: 0.8 per time }
learn { horizon: 4  prune: %s }
"""


def test_bound_pruning_applies_per_time_and_keeps_the_optimum():
    """Under a discount per time a merged state has no one cost so far; the pruner bounds
    it from below (gamma^(the longest time to it)) and bounds the optimum by a real path:
    the same optimum as no pruning, with fewer states expanded."""
    full = mdl.load(PLANAR_TIMED % "none").learn(method="dp")
    pruned = mdl.load(PLANAR_TIMED % "bound").learn(method="dp")
    assert pruned.optimal and full.optimal
    assert [m.key for m in pruned.program] == [m.key for m in full.program]
    assert pruned.cost == pytest.approx(full.cost, rel=1e-12)
    assert pruned.states < full.states
    # and the optimum is the interpreter's cost of the string
    assert mdl.load(PLANAR_TIMED % "none").run(" ".join(m.key for m in full.program)).cost == pytest.approx(
        full.cost, rel=1e-12)


def test_q_learning_agrees_with_dp_per_time():
    p = mdl.load(PLANAR_TIMED % "none")
    dp, q = p.learn(method="dp"), p.learn(method="q", seed=1)
    assert q.cost == pytest.approx(dp.cost, rel=1e-9)
