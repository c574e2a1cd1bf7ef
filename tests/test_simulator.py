"""Tests of mdl/sim/run_mode.py and the compiled core: one mode from a batch of states.

Accuracy is checked against truth computed independently of the simulator: closed forms
worked out by hand, ``scipy.linalg.expm``, complete elliptic integrals, ``scipy.integrate``
(``quad`` for running costs and arc lengths, ``solve_ivp`` with a terminal event at tight
tolerance for nonlinear flows).  Semantics (design §3) get one test each: no-ops at entry,
the right-limit rule on the interrupt surface, crossings inside one integrator step,
chi-infinity causes, edge semantics and discrete stepping.  Every mode runs on the compiled
core (mdl/sim/core/integrator.py, discrete ones by mdl/sim/core/discrete.py), the one
implementation of these rules; discrete modes are checked against the model's numpy closures
stepped one state at a time here.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numba
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.optimize
import scipy.special

import mdl
from mdl.model.ir import ModeModel
from mdl.sim.compile.affine_flow import AffineFlow
from mdl.sim.compile.compiled_system import CompiledSystem
from mdl.sim.core import dop853, within_step
from mdl.sim.run_mode import CAUSES, NOOP, Outcome, run_mode
from mdl.sim.run_program import simulate

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"

# The affine flow is exact to rounding, and event times are found to ``event_tol``: with
# event_tol 1e-14 the error budget of the closed-form tests is the flow's own.
EXACT = 1e-12
# Runge-Kutta at rtol 1e-10 against solve_ivp at rtol 1e-12: the measured worst error is
# about 2e-11 relative (unicycle), so 1e-8 leaves a wide margin without hiding a bug.
RK_REL = 1e-8


# ---- helpers --------------------------------------------------------------------------------
def planar_text(law: str, cond: str, extra: str = "", edge: bool = False) -> str:
    """A planar integrator x' = u with one mode (k, i): u = ``law``, interrupt ``cond``."""
    return (
        "system continuous {\n  state x = [0, 0]\n  input u[2]\n  flow x' = u\n}\n"
        f"law k: u = {law}\n"
        f"interrupt i{' edge' if edge else ''}: {cond}\n"
        "modes (k, i)\n" + extra
    )


def build(text: str | None = None, path: str | None = None, **sim):
    """A checked model with ``simulate`` settings overridden."""
    model = mdl.check(text, file="t.mdl") if path is None else mdl.check(path=PROGRAMS / path)
    settings = dataclasses.replace(model.simulate, **sim)
    return dataclasses.replace(model, simulate=settings)


def run(model, X0, key: str | None = None) -> Outcome:
    """Run the mode ``key`` (default: the model's first) from the rows of ``X0``."""
    system = CompiledSystem(model)
    mode = model.modes[0] if key is None else next(m for m in model.modes if m.key == key)
    return run_mode(system.mode(mode), np.atleast_2d(np.asarray(X0, dtype=float)), model.simulate)


def compiled_mode(model, key: str | None = None):
    system = CompiledSystem(model)
    return system.mode(model.modes[0] if key is None else next(m for m in model.modes if m.key == key))


def cause(out: Outcome, row: int = 0) -> str:
    return CAUSES[int(out.cause[row])]


def close(got, want, tol: float) -> None:
    np.testing.assert_allclose(np.asarray(got, dtype=float), np.asarray(want, dtype=float), rtol=tol, atol=tol)


# ---- accuracy: the affine closed form against analytic solutions ----------------------------
def test_affine_diagonal_flow_event_time_is_ln_ratio_over_rate():
    # x' = diag(-1, -2) x from [3, 1]: x1 = 3 e^{-t} reaches 0.5 at t = ln(3 / 0.5) = ln 6,
    # where x2 = e^{-2 ln 6} = 1/36.
    model = build(planar_text("[[-1, 0], [0, -2]] * x", "x[1] < 0.5"), event_tol=1e-14)
    assert compiled_mode(model).affine is not None  # the exact path, not Runge-Kutta
    out = run(model, [3, 1])
    assert cause(out) == "interrupt"
    close(out.tau[0], math.log(6), EXACT)
    close(out.x[0], [0.5, 1 / 36], EXACT)
    # L_f g of the margin 0.5 - x1 is -x1' = x1 = 0.5.
    close(out.rate[0], 0.5, 1e-9)


def test_affine_rotation_event_time_is_a_quarter_turn_over_omega():
    # x' = [[0, -3], [3, 0]] x from [2, 0]: x = 2 [cos 3t, sin 3t], x1 < 0 from t = pi / 6.
    model = build(planar_text("[[0, -3], [3, 0]] * x", "x[1] < 0"), event_tol=1e-14)
    assert compiled_mode(model).affine is not None
    out = run(model, [2, 0])
    assert cause(out) == "interrupt"
    close(out.tau[0], math.pi / 6, EXACT)
    close(out.x[0], [0, 2], EXACT)


def test_affine_singular_matrix_uses_the_taylor_series_exactly():
    # x' = [x2, -1] (A singular, so no eigen-decomposition): x1 = 2t - t^2/2, x2 = 2 - t
    # from [0, 2]; x1 > 1.5 first at t^2 - 4t + 3 = 0, t = 1, where x2 = 1.
    model = build(planar_text("[x[2], -1]", "x[1] > 1.5"), event_tol=1e-14)
    cm = compiled_mode(model)
    assert cm.affine is not None
    assert AffineFlow(cm.affine, model.simulate.time_limit).eigen is None
    out = run(model, [0, 2])
    close(out.tau[0], 1.0, EXACT)
    close(out.x[0], [1.5, 1.0], EXACT)


def test_planar_mode_k1_xi1_3_from_x0_matches_the_matrix_exponential():
    # programs/planar.mdl, mode (k1, xi1[3]) from [1, 1]: x2' = -x2, so x2 = e^{-t} and
    # x2^2 < 0.75^3 first at tau = 1.5 ln(4/3); x1(tau) from expm of the closed loop.
    model = build(path="planar.mdl", event_tol=1e-14)
    out = run(model, [1, 1], "(k1, xi1[3])")
    tau = 1.5 * math.log(4 / 3)
    A = np.array([[1.0, 0.1], [0.0, -1.0]])
    assert cause(out) == "interrupt"
    close(out.tau[0], tau, EXACT)
    close(out.x[0], scipy.linalg.expm(A * tau) @ [1.0, 1.0], EXACT)
    close(out.x[0, 1], 0.75**1.5, EXACT)
    # The margin is 0.75^3 - x2^2: its rate is -2 x2 x2' = 2 x2^2 = 2 * 0.75^3.
    close(out.rate[0], 2 * 0.75**3, 1e-9)
    assert out.cost[0] == 0.0  # planar has only a terminal cost


def test_planar_defaults_find_the_event_to_event_tol():
    # With the shipped settings (event_tol 1e-12) the event is within event_tol (1 + tau).
    model = build(path="planar.mdl")
    out = run(model, [1, 1], "(k1, xi1[3])")
    tau = 1.5 * math.log(4 / 3)
    assert abs(out.tau[0] - tau) <= model.simulate.event_tol * (1 + tau)


# ---- accuracy: the Runge-Kutta path ---------------------------------------------------------
GOAL = np.array([4.0, 3.0])


def unicycle_rhs(t, y):
    """programs/unicycle.mdl under law ``go``, written out by hand; y = [p1, p2, th, cost]."""
    p1, p2, th = y[0], y[1], y[2]
    d1, d2 = GOAL[0] - p1, GOAL[1] - p2
    w = 2.0 * math.atan2(math.cos(th) * d2 - math.sin(th) * d1, math.cos(th) * d1 + math.sin(th) * d2)
    return [math.cos(th), math.sin(th), w, 0.1]


@pytest.mark.parametrize("j", [1, 2, 3])
def test_runge_kutta_unicycle_matches_solve_ivp_with_a_terminal_event(j):
    model = build(path="unicycle.mdl", rtol=1e-10)
    assert compiled_mode(model, f"(go, near[{j}])").affine is None  # the nonlinear path
    rng = np.random.default_rng(j)
    X0 = np.column_stack([rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6), rng.uniform(-3, 3, 6)])
    out = run(model, X0, f"(go, near[{j}])")

    def reached(t, y):
        return math.hypot(y[0] - GOAL[0], y[1] - GOAL[1]) - 0.25 * j

    reached.terminal, reached.direction = True, -1
    for row, x0 in enumerate(X0):
        ref = scipy.integrate.solve_ivp(unicycle_rhs, (0, 100), [*x0, 0.0], method="DOP853",
                                        rtol=1e-12, atol=1e-14, events=reached)
        t_ref, y_ref = ref.t_events[0][0], ref.y_events[0][0]
        assert cause(out, row) == "interrupt"
        assert abs(out.tau[row] - t_ref) <= RK_REL * t_ref
        assert np.max(np.abs(out.x[row] - y_ref[:3])) <= RK_REL * np.max(np.abs(y_ref[:3]))
        assert abs(out.cost[row] - y_ref[3]) <= RK_REL * y_ref[3]  # running: 0.1 per unit time


@pytest.mark.parametrize("theta0", [0.5, 2.0, 3.0])
def test_runge_kutta_pendulum_quarter_period_is_the_elliptic_integral(theta0):
    # x1'' = -sin x1 from rest at theta0 reaches x1 = 0 after a quarter period
    # K(m), m = sin^2(theta0 / 2), with x2 = -2 sin(theta0 / 2) (energy conservation).
    text = ("system continuous {\n  state x = [0, 0]\n  input u\n  flow x' = [x[2], u]\n}\n"
            "law swing: u = -sin(x[1])\ninterrupt down: x[1] < 0\nmodes (swing, down)\n"
            "simulate { rtol: 1e-10 }\n")
    model = build(text)
    assert compiled_mode(model).affine is None
    out = run(model, [theta0, 0])
    k = math.sin(theta0 / 2)
    assert cause(out) == "interrupt"
    close(out.tau[0], scipy.special.ellipk(k * k), RK_REL * 10)
    assert abs(out.x[0, 0]) <= 1e-10
    close(out.x[0, 1], -2 * k, RK_REL)


@numba.njit
def _step_and_dense(md, y0, h, K, w, y1, tmp, Fd, S, out):
    # The core's functions are called from compiled code only (they have no Python wrapper).
    dop853.rk_stages(md, y0, h, K, w, y1, tmp, False)
    dop853.dense_build(md, y0, y1, h, K, w, Fd, tmp)
    for r in range(S.size):
        within_step.dense_eval(y0, S[r], h, Fd, w, 2, out[r])


@pytest.mark.slow
def test_dense_output_is_scipys_dop853_interpolant():
    # One step of the driver's DOP853 and one of scipy's from the same state with the same
    # h: the step ends and the 7th-order dense output inside agree to rounding.
    text = ("system continuous {\n  state x = [0, 0]\n  input u\n  flow x' = [x[2], u]\n}\n"
            "law swing: u = -sin(x[1])\ninterrupt never: x[1] > 100\nmodes (swing, never)\n")
    cm = compiled_mode(build(text))
    md, w = cm.native, cm.layout.width
    y0, h = np.array([2.0, 0.3, 0.0]), 0.4
    K, Fd = np.zeros((dop853.RK_STAGES_EXT, w)), np.zeros((dop853.RK_DENSE, w))
    y1, tmp = np.zeros(w), np.zeros(w)
    S = np.linspace(0.0, h, 9)
    out = np.zeros((S.size, w))
    _step_and_dense(md, y0, h, K, w, y1, tmp, Fd, S, out)
    ref = scipy.integrate.DOP853(lambda t, y: [y[1], -math.sin(y[0]), 1.0], 0.0, y0, 10.0, rtol=1e-3, atol=1e-3,
                                 first_step=h)
    ref.step()
    assert ref.t == h
    close(y1, ref.y, 1e-15)
    dense = ref.dense_output()
    for s, at in zip(S, out):
        close(at, dense(s), 1e-14)


@pytest.mark.parametrize("level", [1.0, -0.3, -1.2])
def test_pendulum_crossings_inside_steps_match_solve_ivp(level):
    # x1 < level is reached inside an integrator step: the crossing is located on the
    # dense output and polished by fresh steps; against solve_ivp at rtol 1e-13 the error
    # is the integration's own, about rtol (1e-10).
    text = ("system continuous {\n  state x = [0, 0]\n  input u\n  flow x' = [x[2], u]\n}\n"
            f"law swing: u = -sin(x[1])\ninterrupt down: x[1] < {level}\nmodes (swing, down)\n"
            "simulate { rtol: 1e-10 }\n")
    model = build(text)
    X0 = np.column_stack([np.linspace(1.3, 3.0, 12), np.zeros(12)])
    out = run(model, X0)

    def down(t, y):
        return y[0] - level

    down.terminal, down.direction = True, -1
    for row, x0 in enumerate(X0):
        ref = scipy.integrate.solve_ivp(lambda t, y: [y[1], -math.sin(y[0])], (0, 50), x0, method="DOP853",
                                        rtol=1e-13, atol=1e-15, events=down)
        t_ref, y_ref = ref.t_events[0][0], ref.y_events[0][0]
        assert cause(out, row) == "interrupt"
        assert abs(out.tau[row] - t_ref) <= 1e-9 * t_ref
        assert np.max(np.abs(out.x[row] - y_ref)) <= 1e-9 * np.max(np.abs(y_ref))


def test_running_cost_norm_u_is_the_integral_of_the_speed():
    # planar_travel, (k1, xi1[3]) from [1, 1]: running cost norm(u) = |A x(t)| with
    # x(t) = expm(A t) x0, integrated over [0, 1.5 ln(4/3)] by quad.
    model = build(path="planar_travel.mdl")
    out = run(model, [1, 1], "(k1, xi1[3])")
    A = np.array([[1.0, 0.1], [0.0, -1.0]])
    tau = 1.5 * math.log(4 / 3)
    want, _ = scipy.integrate.quad(lambda t: np.linalg.norm(A @ scipy.linalg.expm(A * t) @ [1, 1]), 0, tau,
                                   epsabs=1e-14, epsrel=1e-13)
    close(out.tau[0], tau, 1e-10)
    close(out.cost[0], want, 1e-9)


def test_running_cost_of_a_decay_is_the_closed_form():
    # x' = -x from [3, 4] for t in [0, 0.7]: |u| = 5 e^{-t}, integral 5 (1 - e^{-0.7}).
    # The running cost makes the flow non-affine, so this is the Runge-Kutta path: the
    # event inside a long step is found on the dense output (6e-11 off in x there), the
    # state at it by a fresh step (1e-13).
    model = build(planar_text("-x", "t >= 0.7", "cost { running: norm(u) }"))
    out = run(model, [3, 4])
    close(out.tau[0], 0.7, 1e-11)
    close(out.x[0], np.array([3, 4]) * math.exp(-0.7), 1e-11)
    close(out.cost[0], 5 * (1 - math.exp(-0.7)), 1e-10)


def test_distance_clock_of_a_decay_is_the_analytic_arc_length():
    # x' = -x from [3, 4]: arc length 5 (1 - e^{-t}) reaches 2 at t = ln(5/3), x = 0.6 x0.
    model = build(planar_text("-x", "dist >= 2"))
    out = run(model, [3, 4])
    close(out.tau[0], math.log(5 / 3), 1e-10)
    close(out.x[0], [1.8, 2.4], 1e-10)


def test_distance_clock_on_a_circle_is_speed_times_time():
    # x' = [[0, -1], [1, 0]] x from [2, 0]: speed 2, so dist >= 3 at t = 1.5.
    model = build(planar_text("[[0, -1], [1, 0]] * x", "dist >= 3"))
    out = run(model, [2, 0])
    close(out.tau[0], 1.5, 1e-9)
    close(out.x[0], [2 * math.cos(1.5), 2 * math.sin(1.5)], 1e-9)


def test_distance_clock_of_chosen_coordinates_ignores_the_heading():
    # unicycle (left, ran[2]): v = 1, w = 1 from [0, 0, 0], odo = distance(p) only, so the
    # mode ends at t = 2 on the unit circle p = [sin t, 1 - cos t], th = t.
    model = build(path="unicycle.mdl")
    out = run(model, [0, 0, 0], "(left, ran[2])")
    close(out.tau[0], 2.0, 1e-9)
    close(out.x[0], [math.sin(2), 1 - math.cos(2), 2.0], 1e-9)
    close(out.cost[0], 0.2, 1e-9)


def test_distance_clock_of_the_k1_flow_against_quad():
    # planar k1 with dist >= 1: the time where the quad-integrated arc length reaches 1.
    A = np.array([[1.0, 0.1], [0.0, -1.0]])
    model = build(planar_text("[[1, 0.1], [0, -1]] * x", "dist >= 1"))
    out = run(model, [1, 1])

    def arc(t):
        return scipy.integrate.quad(lambda s: np.linalg.norm(A @ scipy.linalg.expm(A * s) @ [1, 1]), 0, t,
                                    epsabs=1e-14, epsrel=1e-13)[0]

    tau = scipy.optimize.brentq(lambda t: arc(t) - 1.0, 0.1, 2.0, xtol=1e-15)
    close(out.tau[0], tau, 1e-9)
    close(out.x[0], scipy.linalg.expm(A * tau) @ [1, 1], 1e-9)


# ---- semantics: entry ------------------------------------------------------------------------
def test_interrupt_true_at_entry_is_a_noop():
    model = build(planar_text("[1, 0]", "x[1] < 5", "cost { running: 1 }"))
    out = run(model, [0.25, -3])
    assert cause(out) == "noop" and out.cause[0] == NOOP
    assert out.tau[0] == 0.0
    np.testing.assert_array_equal(out.x[0], [0.25, -3])
    assert out.cost[0] == 0.0
    assert out.finite[0]


def test_on_the_surface_with_the_flow_into_the_set_is_a_noop():
    # x1 = 0 lies on the surface of x1 < 0; x1' = -1 enters the set at once (t -> 0+).
    model = build(planar_text("[-1, 0]", "x[1] < 0 or x[1] > 2"))
    out = run(model, [0, 0])
    assert cause(out) == "noop"
    assert out.tau[0] == 0.0


def test_on_the_surface_with_the_flow_out_of_the_set_runs_to_the_next_crossing():
    # The same state with x1' = +1 leaves x1 < 0: strict '<' stays meaningful, and the mode
    # runs until the second surface x1 = 2.
    model = build(planar_text("[1, 0]", "x[1] < 0 or x[1] > 2"))
    out = run(model, [0, 0])
    assert cause(out) == "interrupt"
    close(out.tau[0], 2.0, 1e-11)
    close(out.x[0], [2, 0], 1e-11)


def test_a_mode_that_ended_on_its_guard_is_a_noop_when_run_again():
    # planar (k1, xi1[3]) ends on x2^2 = 0.75^3 (within event_tol); the flow still moves
    # into the set there, so running it again changes nothing.
    model = build(path="planar.mdl")
    first = run(model, [1, 1], "(k1, xi1[3])")
    again = run(model, first.x, "(k1, xi1[3])")
    assert cause(again) == "noop"
    np.testing.assert_array_equal(again.x, first.x)


# ---- semantics: crossings inside one integrator step ----------------------------------------
def step_ends(cm, model, x0, steps: int) -> np.ndarray:
    """The states at the ends of the affine flow's first ``steps`` fixed steps from x0."""
    flow = AffineFlow(cm.affine, model.simulate.time_limit)
    Z = np.zeros(cm.layout.width + 1)
    Z[: x0.size], Z[-1] = x0, 1.0
    ends = []
    for _ in range(steps):
        Z = flow.E @ Z  # one full step of the driver: [Y; 1] <- e^{Mh} [Y; 1]
        ends.append(Z[:-1].copy())
    return flow.h, np.array(ends)


def test_a_narrow_band_crossed_within_one_step_is_caught():
    # x1' = 100 from 0.2 crosses the band 0.999 < x1 < 1.001 in 2e-5 time units.  The fixed
    # step of the flow is 0.5 / ||M|| ~ 5e-3, 250 times longer, and no step end lies in the
    # band: an event finder that only compares the ends of steps misses it.  (Its margin
    # min(x1 - 0.999, 1.001 - x1) has a kink no cubic fits: the Hermite peak alone missed it.)
    model = build(planar_text("[100, 0]", "x[1] > 0.999 and x[1] < 1.001"))
    cm = compiled_mode(model)
    h, ends = step_ends(cm, model, np.array([0.2, 0.0]), 4)
    assert h > 100 * (0.002 / 100)
    assert not cm.holds(ends).any()
    assert ends[0, 0] < 0.999 and ends[-1, 0] > 1.001
    out = run(model, [0.2, 0])
    assert cause(out) == "interrupt"
    close(out.tau[0], (0.999 - 0.2) / 100, 1e-12)
    close(out.x[0], [0.999, 0], 1e-10)


def test_a_thin_quadratic_guard_passed_within_one_step_is_caught():
    # x' = [1, 100] from [0, -1.2345]: x2^2 < 1e-6 holds only while |x2| < 1e-3, 2e-5 time
    # units, inside one step of ~5e-3.  The margin 1e-6 - x2^2 is quadratic in time, which
    # the Hermite cubic fits exactly, but its leading coefficient comes out ~1e-17, not 0, and
    # the textbook root formula then put the peak anywhere: this crossing used to be missed.
    model = build(planar_text("[1, 100]", "x[2]^2 < 1e-6"))
    cm = compiled_mode(model)
    h, ends = step_ends(cm, model, np.array([0.0, -1.2345]), 4)
    assert h > 100 * 2e-5
    assert not cm.holds(ends).any()
    out = run(model, [0, -1.2345])
    assert cause(out) == "interrupt"
    tau = (1.2345 - 1e-3) / 100
    close(out.tau[0], tau, 1e-12)
    close(out.x[0], [tau, -1e-3], 1e-10)


def test_a_band_missed_by_the_flow_is_not_invented():
    # The same flow along x2 = 0.5 never enters the band of x2: no interior peak may fire.
    model = build(planar_text("[100, 0]", "x[2] > 0.999 and x[2] < 1.001", "simulate { time_limit: 1 }"))
    out = run(model, [0.2, 0.5])
    assert cause(out) == "time_limit"


# ---- semantics: chi-infinity -----------------------------------------------------------------
@pytest.mark.parametrize("law", ["[1, 0]", "[1, x[2]^2]"], ids=["affine", "runge-kutta"])
def test_an_interrupt_that_never_fires_ends_in_time_limit(law):
    model = build(planar_text(law, "x[1] < -1", "simulate { time_limit: 5 }"))
    assert (compiled_mode(model).affine is not None) == (law == "[1, 0]")
    out = run(model, [0, 0])
    assert cause(out) == "time_limit"
    close(out.tau[0], 5.0, 1e-12)
    close(out.x[0], [5, 0], 1e-9)
    assert out.cost[0] == math.inf
    assert not out.finite[0]


def test_leaving_the_divergence_bound_ends_in_diverged():
    # x' = x from [1, 1] passes 1e6 at t = ln 1e6; the mode ends within the step after.
    model = build(planar_text("x", "x[1] < -1", "simulate { divergence: 1e6 }"))
    cm = compiled_mode(model)
    out = run(model, [1, 1])
    assert cause(out) == "diverged"
    h = AffineFlow(cm.affine, model.simulate.time_limit).h
    assert math.log(1e6) <= out.tau[0] <= math.log(1e6) + h
    assert np.max(np.abs(out.x[0])) > 1e6
    close(out.x[0], np.exp(out.tau[0]) * np.ones(2), 1e-12)
    assert out.cost[0] == math.inf


@pytest.mark.parametrize("fn", ["sqrt", "log"])
def test_a_domain_error_in_the_law_ends_in_nan(fn):
    # x1 = 1 - t crosses 0 at t = 1, where sqrt or log of x1 becomes NaN.
    model = build(planar_text(f"[-1, {fn}(x[1])]", "x[2] > 100"))
    out = run(model, [1, 0])
    assert cause(out) == "nan"
    assert 0.9 < out.tau[0] <= 1.0 + 1e-9
    assert np.all(np.isfinite(out.x[0]))  # the last finite state
    assert out.cost[0] == math.inf


def test_a_nan_start_state_ends_in_nan_at_once():
    model = build(planar_text("[1, 0]", "x[1] > 2"))
    out = run(model, [[math.nan, 0], [0, 0]])
    assert [cause(out, 0), cause(out, 1)] == ["nan", "interrupt"]
    assert out.tau[0] == 0.0


# ---- semantics: edge -------------------------------------------------------------------------
def test_edge_interrupt_true_at_entry_waits_for_false_then_true():
    # x1 = t from 0: 'x1 < 1 or x1 > 3' holds at entry, fails at x1 = 1, holds again past 3.
    cond = "x[1] < 1 or x[1] > 3"
    edge = run(build(planar_text("[1, 0]", cond, edge=True)), [0, 0])
    assert cause(edge) == "interrupt"
    close(edge.tau[0], 3.0, 1e-11)
    level = run(build(planar_text("[1, 0]", cond)), [0, 0])
    assert cause(level) == "noop"


def test_edge_semantics_setting_applies_to_every_interrupt():
    model = build(planar_text("[1, 0]", "x[1] < 1 or x[1] > 3", "simulate { semantics: edge }"))
    out = run(model, [[0, 0], [1.5, 0]])
    close(out.tau, [3.0, 1.5], 1e-11)  # false at entry: the first crossing, as level semantics


# ---- discrete systems ------------------------------------------------------------------------
def discrete_text(law: str, cond: str, extra: str = "", edge: bool = False) -> str:
    return (
        "system discrete {\n  state p = [0, 0]\n  input u[2]\n  next p = p + u\n}\n"
        f"law k: u = {law}\n"
        f"interrupt i{' edge' if edge else ''}: {cond}\n"
        "modes (k, i)\n" + extra
    )


@pytest.mark.parametrize("m", [1, 3, 9])
def test_discrete_steps_clock_counts_exact_steps(m):
    # maze45 (north, go[m]) from the start: column x1 = 0 is free, so m steps north cost
    # nothing but the mode's 1.
    model = build(path="maze45.mdl")
    out = run(model, [0, 0], f"(north, go[{m}])")
    assert cause(out) == "interrupt"
    assert out.tau[0] == m
    np.testing.assert_array_equal(out.x[0], [0, m])
    assert out.cost[0] == 1.0


def test_discrete_running_cost_is_summed_at_the_cells_stepped_onto():
    # (east, go[3]) from [0, 0] lands on [1, 0] '.', [2, 0] '#', [3, 0] '.': 100 for the
    # wall, plus 1 for the mode; the start cell is never charged.
    model = build(path="maze45.mdl")
    out = run(model, [[0, 0], [1, 0]], "(east, go[3])")
    np.testing.assert_array_equal(out.x, [[3, 0], [4, 0]])
    np.testing.assert_array_equal(out.cost, [101.0, 101.0])
    # Staying on the wall cell is charged at every step.
    stay = run(model, [2, 0], "(still, go[4])")
    assert stay.cost[0] == 4 * 100 + 1


def test_discrete_clamp_keeps_the_agent_on_the_board():
    model = build(path="maze45.mdl")
    out = run(model, [0, 0], "(west, go[2])")
    np.testing.assert_array_equal(out.x[0], [0, 0])
    assert out.tau[0] == 2


def test_discrete_program_on_the_maze_accounts_every_step_and_the_terminal():
    # maze.mdl, E N N from the start: [1, 0] '.', [1, 1] '.', [1, 2] '#' cost 1 + 1 + 100,
    # and the terminal cost away from the goal is 1000.
    model = build(path="maze.mdl")
    trace = simulate(model, tuple(model.named_modes[k] for k in ("E", "N", "N")))
    assert trace.status == "ok"
    assert [s.cost for s in trace.segments] == [1.0, 1.0, 100.0]
    assert [s.state for s in trace.segments] == [(1.0, 0.0), (1.0, 1.0), (1.0, 2.0)]
    assert trace.final_state == (1.0, 2.0)
    assert trace.cost == 1102.0


def test_discrete_step_onto_the_goal_is_free_and_ends_the_program():
    model = build(path="maze.mdl")
    trace = simulate(model, tuple(model.named_modes[k] for k in ("E", "S", "S")), x0=np.array([8.0, 9.0]))
    assert trace.status == "goal"
    assert len(trace.segments) == 1
    assert trace.final_state == (9.0, 9.0)
    assert trace.cost == 0.0


def test_discrete_interrupt_true_at_entry_is_a_noop():
    out = run(build(discrete_text("[1, 0]", "p[1] >= 3")), [5, 0])
    assert cause(out) == "noop" and out.tau[0] == 0
    np.testing.assert_array_equal(out.x[0], [5, 0])


def test_discrete_distance_clock_sums_the_step_lengths():
    # Diagonal steps of length sqrt 2: dist >= 2 after 2 steps (2.83), not 1 (1.41).
    out = run(build(discrete_text("[1, 1]", "dist >= 2")), [0, 0])
    assert out.tau[0] == 2
    np.testing.assert_array_equal(out.x[0], [2, 2])


def test_discrete_time_limit_counts_steps():
    out = run(build(discrete_text("[1, 0]", "p[1] < 0", "simulate { time_limit: 5 }")), [0, 0])
    assert cause(out) == "time_limit"
    assert out.tau[0] == 5
    np.testing.assert_array_equal(out.x[0], [5, 0])


def test_discrete_edge_waits_for_false_then_true():
    out = run(build(discrete_text("[1, 0]", "p[1] < 2 or p[1] > 4", edge=True)), [0, 0])
    assert cause(out) == "interrupt"
    assert out.tau[0] == 5
    np.testing.assert_array_equal(out.x[0], [5, 0])


def test_discrete_divergence_and_nan():
    grow = run(build(discrete_text("p", "p[1] < 0", "simulate { divergence: 1000 }")), [1, 1])
    assert cause(grow) == "diverged"
    np.testing.assert_array_equal(grow.x[0], [1024, 1024])  # p doubles: 2^10 > 1000
    assert grow.tau[0] == 10
    nan = run(build(discrete_text("[-1, sqrt(p[1])]", "p[2] > 100")), [2, 0])
    assert cause(nan) == "nan"


def numpy_steps(cm, x, sim):
    """A discrete mode from one state by the model's numpy closures, written out plainly
    (the rules of the README's Semantics): (end state, steps, running cost, cause)."""
    sysc, clocks = cm.system, cm.system.model.system.clocks
    x, c, total = np.asarray(x, dtype=float)[None, :], np.zeros((1, len(clocks))), 0.0

    def holds(x, c):
        return bool(np.asarray(cm.guard(x, cm.law(x) if cm.uses_input else None, c))[0])

    armed = not holds(x, c)
    if not armed and not cm.edge:
        return x[0], 0, 0.0, "noop"
    limit = int(min(sim.time_limit, 2.0**62))
    for step in range(min(limit, 200_000)):
        u = cm.law(x)
        nx = np.asarray(sysc.flow(x, u, None), dtype=float)
        total = total + (0.0 if sysc.running is None else float(np.asarray(sysc.running(nx, u, None))[0]))
        c = c.copy()
        for k, clock in enumerate(clocks):
            if clock.kind == "steps":
                c[:, k] += 1
            else:
                d = nx[:, list(clock.coords)] - x[:, list(clock.coords)]
                c[:, k] += np.sqrt(np.sum(d * d, axis=1))
        if not np.all(np.isfinite(nx)):
            return x[0], step + 1, np.inf, "nan"
        hold = holds(nx, c)
        if hold and (armed or not cm.edge):
            return nx[0], step + 1, total, "interrupt"
        if np.max(np.abs(nx)) > sim.divergence:
            return nx[0], step + 1, np.inf, "diverged"
        armed = armed or not hold
        x = nx
    return x[0], step + 1, np.inf, "time_limit" if limit <= 200_000 else "step_limit"


WALLS = ('grid g = ["..#G", "#...", "..#.", "S..."]\n'
         'obstacle walls = rect([0, 0], [1, 1]), polygon([2, 0], [3, 0.5], [3, 2])\n')


@pytest.mark.parametrize("law, cond, extra", [
    ("[1, 0.5]", "dist >= 2.5", "cost { running: norm(p) + 0.5 * u[1] }"),
    ("[0.3, -0.7]", "odo > 1.7 or p[2] < -3", "cost { running: if g[p] then 100 else 1 }"),
    ("[sin(p[2]), 0.25]", "steps >= 4 and not g[p]", "cost { running: clearance(p, walls) }"),
    ("[0.5, 0.25]", "inside(p, walls)", "cost { running: if inside(p, walls) then 10 else p[1] / p[2] }"),
    ("[1, 0]", "u[1] * p[1] > 3", "cost { running: exp(0.1 * p[1]) + atan2(p[2], p[1]) }"),
    ("[-1, sqrt(p[1] + 1)]", "p[2] > 100", "simulate { divergence: 1e3 time_limit: 60 }"),
    ("p", "p[1] < -1e9", "simulate { divergence: 1e30 time_limit: 7 }"),
])
@pytest.mark.parametrize("edge", [False, True])
def test_discrete_modes_on_the_core_agree_with_the_numpy_closures_to_the_bit(law, cond, extra, edge):
    text = WALLS + discrete_text(law, cond, extra, edge).replace("next p = p + u\n",
                                                                 "next p = p + u\n  clock odo = distance(p[1])\n")
    model = build(text) if "simulate" in extra else build(text, time_limit=60.0)
    cm = compiled_mode(model)
    X = np.random.default_rng(3).uniform(-2, 5, size=(25, 2))
    out = run_mode(cm, X, model.simulate)
    for i, x in enumerate(X):
        with np.errstate(all="ignore"):
            want = numpy_steps(cm, x, model.simulate)
        got = (out.x[i], out.tau[i], out.cost[i] - (cm.system.mode_cost(out.x[i:i + 1])[0] if out.finite[i] else 0),
               cause(out, i))
        assert got[3] == want[3] and got[1] == want[1], (i, got, want)
        assert got[0].tobytes() == want[0].tobytes() and np.float64(got[2]).tobytes() == np.float64(want[2]).tobytes()


def test_a_discrete_mode_is_recorded_at_every_step_for_plots():
    from mdl.sim.run_mode import sample_segment

    model = build(path="maze45.mdl")
    cm = compiled_mode(model, "(east, go[3])")
    pts = sample_segment(cm, np.array([0.0, 0.0]), 3.0, model.simulate, times=True)
    np.testing.assert_array_equal(pts, [[0, 0, 0], [1, 1, 0], [2, 2, 0], [3, 3, 0]])


def test_a_discrete_mode_stops_when_the_budget_runs_out():
    from mdl.base.stopping import Budget

    model = build(discrete_text("[0, 0]", "p[1] > 1", "simulate { time_limit: 1e300 }"))
    budget = Budget(60)
    budget.interrupted = True  # Ctrl-C before the mode: it stops at its first look
    out = run_mode(compiled_mode(model), np.zeros((100, 2)), model.simulate, budget)
    assert {cause(out, i) for i in range(100)} == {"deadline"} and np.all(out.tau == 0)


# ---- the interpreter around run_mode ---------------------------------------------------------
def test_program_with_a_noop_warns_and_keeps_the_state():
    model = build(path="planar.mdl")
    mode = next(m for m in model.modes if m.key == "(k1, xi1[3])")
    trace = simulate(model, (mode, mode))
    assert [s.cause for s in trace.segments] == ["interrupt", "noop"]
    assert trace.segments[1].duration == 0.0
    assert trace.segments[1].state == trace.segments[0].state
    assert any("no-op" in w for w in trace.warnings)
    assert trace.status == "ok"
    close(trace.cost, np.linalg.norm(trace.final_state), 1e-15)


def test_program_ending_in_chi_infinity_is_incomplete_with_its_cause():
    model = build(path="planar.mdl")
    mode = ModeModel(model.laws["k1"], model.interrupts["xi2[5]"])  # ad hoc; x1 grows: never fires
    trace = simulate(model, (mode,))
    assert trace.status == "incomplete"
    assert trace.cause == "diverged"
    assert trace.cost == math.inf
    assert "chi-infinity" in trace.message and "divergence" in trace.message
    assert trace.segments[0].cause == "diverged"
    assert trace.terminal_cost == math.inf


def test_a_running_cost_with_seventy_conditions_is_integrated_exactly():
    # 70 if-then-else terms, each 1 once x1 passes k/10, along x1 = t for 8 time units:
    # cost = sum_k (8 - k/10) = 311.5.  Each condition is locked to its branch in its own
    # lock column (an integer of bits held 63 of them and aliased the rest).
    terms = " + ".join(f"(if x[1] > {k / 10} then 1 else 0)" for k in range(1, 71))
    text = planar_text("[1, 0]", "t >= 8", f"cost {{ running: {terms} }}\n")
    model = build(text)
    cm = compiled_mode(model)
    assert len(cm.layout.lock_cols) == 70
    out = run(model, [0, 0])
    assert cause(out) == "interrupt"
    close(out.tau[0], 8.0, 1e-12)
    assert abs(out.cost[0] - 311.5) < 70 * 1e-8
