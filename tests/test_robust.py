"""Tests of mdl/analysis/ (sensitivity, perturb, optimality, robust): the robustness analysis of Appendix A.

The sensitivity is checked against central finite differences of the simulated final
state and, on the paper's planar system, against the paper's formula written out with
matrix exponentials; the Monte-Carlo spread against the linear model it predicts; grazing
and degenerate inputs against what they must report.

Finite differences of an event-driven run carry the event-location error: a switch found
to within event_tol in time moves the final state by about event_tol |f|, which a step h
turns into an error of event_tol |f| / h in the derivative.  The inline models therefore
tighten ``event_tol`` (and the integrator tolerances where the flow is nonlinear) so the
comparison at h = 1e-6 measures the analysis, not the simulator.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

import mdl
from mdl.analysis.robust import (
    Optimality,
    RobustReport,
    analyse,
    check_optimality,
    differentiate,
    perturb,
)
from mdl.base.errors import MdlRuntimeError
from mdl.learn.learner import learn
from mdl.plot import plot_robust
from mdl.sim.compile.compiled_system import CompiledSystem
from mdl.sim.run_program import simulate
from mdl.ui.report import robust_text

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"
FIXED = "(k2, xi2[3]) (k1, xi1[3]) (k2, xi2[1])"

# A 2-D linear system: an unstable spiral and an affine shear; guards over the state, over
# the state and the time in mode together (dtau gets the dg/dt term), over time alone.
LINEAR = """
problem lin
system continuous {
  state x = [1, 0]
  input u[2]
  flow x' = u
}
law spiral: u = [[0.1, -1], [1, 0.1]] * x
law shear: u = [[-0.5, 2], [0, -0.3]] * x + [0.2, 0.1]
interrupt up: x[2] > 0.8
interrupt mix: x[1] + 0.5 * t > 1.2
interrupt later: t >= 0.4
interrupt ring: x[1]^2 + x[2]^2 > 4
program p = (spiral, up) (shear, mix) (spiral, later) (shear, ring)
simulate {
  event_tol: 1e-14
}
"""

# Nonlinear laws (a damped pendulum, a quadratic drift) and a guard over the distance
# travelled in the mode; the last mode is a no-op (its interrupt already holds).
NONLINEAR = """
problem nl
system continuous {
  state x = [1, 0.5]
  input u[2]
  flow x' = u
}
law a: u = [x[2], -sin(x[1]) - 0.1 * x[2]]
law b: u = [-x[1] + x[2]^2, 0.5 * x[2]]
interrupt g1: x[1] < 0
interrupt g2: t >= 0.7
interrupt g3: dist >= 1.5
interrupt g4: x[1]^2 + x[2]^2 > 2
program p = (a, g1) (b, g2) (a, g3) (b, g4)
simulate {
  rtol: 1e-13
  atol: 1e-15
  event_tol: 1e-14
}
"""

# Straight-line flows for grazing and for guards without a derivative.  Along x' = [1, 0]
# from [0, c] the cubic surface x2 = (x1 - 1)^3 is met at x1 = 1 + c^(1/3) where
# L_f g = 3 c^(2/3): with c = 1e-12 the switch grazes (L_f g = 3e-8), and a perturbation
# dx2 moves the switch by (c + dx2)^(1/3), not linearly.  The slanted line is transversal.
LINES = """
problem lines
grid cells = [
  "....",
  "..#.",
  "....",
]
obstacle box = rect([1, 1], [2, 2])
system continuous {
  state x = [0, 1e-12]
  input u[2]
  flow x' = u
}
law right: u = [1, 0]
law up: u = [0, 1]
law diag: u = [1, 1]
law lean: u = [1, 0.1]
law spin: u = [-x[2], x[1]]
interrupt cubic: x[2] <= (x[1] - 1)^3
interrupt slant: x[2] <= x[1] - 1
interrupt never: x[2] > 1
interrupt kink: abs(x[1]) + x[2] >= 1
interrupt stepped: floor(x[2]) >= 1
interrupt wall: cells[x]
interrupt hit: inside(x, box)
interrupt top: x[2] > 1 - 1e-3
simulate {
  time_limit: 10
}
"""


# ---- helpers --------------------------------------------------------------------------------
def with_program(text_or_path, program: str, name: str = "q"):
    extra = (f"program {name} = {program}\n", "extra")
    if isinstance(text_or_path, Path):
        model = mdl.check(path=text_or_path, extra=extra)
    else:
        model = mdl.check(text_or_path, file="t.mdl", extra=extra)
    return model, model.programs[name]


def final_state(model, program, x0) -> np.ndarray:
    trace = simulate(model, program, np.asarray(x0, dtype=float), system=_systems(model))
    assert trace.status != "incomplete", trace.message
    return np.array(trace.final_state)


_compiled: dict[int, CompiledSystem] = {}


def _systems(model) -> CompiledSystem:
    """One compiled system per model across the reruns of a finite-difference stencil."""
    if id(model) not in _compiled:
        _compiled[id(model)] = CompiledSystem(model)
    return _compiled[id(model)]


def central_differences(model, program, x0, h: float = 1e-6) -> np.ndarray:
    n = len(x0)
    cols = [(final_state(model, program, x0 + h * e) - final_state(model, program, x0 - h * e)) / (2 * h)
            for e in np.eye(n)]
    return np.column_stack(cols)


def rel(a, b) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.fixture(scope="module")
def planar():
    return with_program(PROGRAMS / "planar.mdl", FIXED)


@pytest.fixture(scope="module")
def planar_best():
    """The planar problem and its exactly optimal program (N = 5)."""
    model = mdl.check(path=PROGRAMS / "planar.mdl")
    result = learn(model, method="dp")
    assert result.optimal and len(result.program) == 5
    return model, result.program


def line_program(text: str, x0: str | None = None):
    """LINES with the program ``text``, started at ``x0`` (MDL text) instead of [0, 1e-12]."""
    return with_program(LINES if x0 is None else LINES.replace("[0, 1e-12]", x0), text)


# ---- (a) sensitivity against finite differences ---------------------------------------------
def test_planar_fixed_string_matches_finite_differences(planar):
    model, program = planar
    sens = differentiate(model, program)
    assert sens.status == "ok" and len(sens.switches) == 3
    fd = central_differences(model, program, sens.x0)
    assert rel(sens.matrix, fd) < 1e-6


def test_planar_matches_the_papers_formula(planar):
    """Phi_i = expm(K_i tau_i), S_i = I - f grad g^T / L_f g, written out by hand."""
    model, program = planar
    sens = differentiate(model, program)
    K = {"k1": np.array([[1, 0.1], [0, -1]]), "k2": np.array([[-1, 0], [-0.2, 2]])}
    S = np.eye(2)
    for mode, seg in zip(sens.trace.modes, sens.trace.segments):
        A = K[mode.law.key]
        x = np.array(seg.state)
        f = A @ x
        # xi1[j]: x2^2 < c, g = c - x2^2;  xi2[j]: x1^2 < c, g = c - x1^2
        grad = np.array([0.0, -2 * x[1]]) if mode.interrupt.key.startswith("xi1") else np.array([-2 * x[0], 0.0])
        P = np.eye(2) - np.outer(f, grad) / (grad @ f)
        S = P @ scipy.linalg.expm(A * seg.duration) @ S
    assert rel(sens.matrix, S) < 1e-9
    for sw in sens.switches:  # the per-switch record is the paper's saltation for a state-only guard
        grad = sw.grad[:2]
        assert np.allclose(sw.saltation, np.eye(2) - np.outer(sw.field, grad) / (grad @ sw.field), atol=1e-9)


def test_general_saltation_form_needs_the_final_projection(planar):
    """S_gen = I + (f_{i+1} - f_i) grad g^T / (grad g . f_i) per switch reproduces the
    per-mode form only with f_{N+1} = 0 (the state stops where the program ends); with no
    switch at the end it gives the sensitivity at the nominal final time, which the finite
    differences of the final state reject."""
    model, program = planar
    system = CompiledSystem(model)
    sens = differentiate(model, program, system=system)
    modes = sens.trace.modes
    fd = central_differences(model, program, sens.x0)

    def chain(close: bool) -> np.ndarray:
        S = np.eye(2)
        for k, sw in enumerate(sens.switches):
            if k + 1 < len(modes):
                f_next = system.mode(modes[k + 1]).closed_loop(sw.state[None, :])[0]
            else:
                f_next = np.zeros(2) if close else sw.field
            g = sw.grad[:2]
            S = (np.eye(2) + np.outer(f_next - sw.field, g) / (g @ sw.field)) @ sw.phi @ S
        return S

    assert rel(chain(close=True), sens.matrix) < 1e-9
    assert rel(chain(close=False), fd) > 1e-2


def test_linear_system_with_time_guards_matches_finite_differences():
    model = mdl.check(LINEAR, file="lin.mdl")
    program = model.programs["p"]
    sens = differentiate(model, program)
    assert [s.cause for s in sens.switches] == ["interrupt"] * 4
    assert rel(sens.matrix, central_differences(model, program, sens.x0)) < 1e-6
    # t >= 0.4 does not depend on x0: the switch time does not move, the saltation is I.
    later = sens.switches[2]
    assert np.all(later.dtau == 0) and np.allclose(later.saltation, np.eye(2))
    # x1 + 0.5 t > 1.2: dtau = -grad_x g . Phi / (f_1 + 0.5), the dg/dt term in L_f g.
    mix = sens.switches[1]
    assert mix.rate == pytest.approx(mix.field[0] + 0.5, rel=1e-12)
    assert np.allclose(mix.dtau, -mix.phi[0] / mix.rate, rtol=1e-12, atol=1e-15)


def test_variational_equation_agrees_with_the_matrix_exponential():
    """A running cost takes the modes off the exact affine path onto the variational ODE."""
    affine = mdl.check(LINEAR, file="lin.mdl")
    ode = mdl.check(LINEAR + "cost {\n  running: 1\n}\n", file="lin.mdl")
    sysa, syso = CompiledSystem(affine), CompiledSystem(ode)
    assert all(sysa.mode(m).affine is not None for m in affine.programs["p"].flat())
    assert all(syso.mode(m).affine is None for m in ode.programs["p"].flat())
    a = differentiate(affine, affine.programs["p"], system=sysa)
    b = differentiate(ode, ode.programs["p"], system=syso)
    assert rel(b.matrix, a.matrix) < 1e-8


def test_nonlinear_system_with_distance_clock_matches_finite_differences():
    model = mdl.check(NONLINEAR, file="nl.mdl")
    program = model.programs["p"]
    sens = differentiate(model, program)
    assert [s.cause for s in sens.switches] == ["interrupt"] * 3 + ["noop"]
    assert np.array_equal(sens.switches[3].jacobian, np.eye(2))  # a no-op is the identity
    assert rel(sens.matrix, central_differences(model, program, sens.x0)) < 1e-6
    assert sens.switches[2].dtau.any()  # dist depends on x0 through |f|


@pytest.mark.slow
def test_unicycle_matches_finite_differences():
    """A nonlinear 3-D closed loop with an odometry clock and a heading guard."""
    tight = "simulate {\n  event_tol: 1e-14\n}\n"
    model = mdl.check(path=PROGRAMS / "unicycle.mdl",
                      extra=(tight + "program q = (go, ran[1]) (left, aimed)\n", "extra"))
    program = model.programs["q"]
    sens = differentiate(model, program)
    assert sens.status == "ok" and sens.matrix.shape == (3, 3)
    assert rel(sens.matrix, central_differences(model, program, sens.x0)) < 1e-6


def test_inside_guard_is_differentiable_across_an_edge():
    """An obstacle's margin is a signed distance: smooth across an edge, kinked at corners."""
    model, program = line_program("(lean, hit)", "[0, 1.5]")
    sens = differentiate(model, program)
    assert sens.margins[0] == pytest.approx(1 / np.hypot(1, 0.1), rel=1e-9)
    assert rel(sens.matrix, central_differences(model, program, sens.x0)) < 1e-6


# ---- (b) grazing ----------------------------------------------------------------------------
def test_grazing_switch_is_flagged_and_the_linear_model_fails_there():
    graze_model, graze = line_program("(right, cubic)")
    sens = differentiate(graze_model, graze)
    assert sens.status == "grazing"
    assert sens.margins[0] < graze_model.simulate.graze_tol
    assert any(w.startswith("grazing switch 1") for w in sens.warnings)
    rng = np.random.default_rng(3)
    mc = perturb(graze_model, graze, 1e-3, 100, rng, sens=sens)
    assert mc.chi == 0
    assert mc.relative_error > 10  # prediction error far above the spread itself

    slant_model, slant = line_program("(right, slant)")
    ok = differentiate(slant_model, slant)
    assert ok.status == "ok" and not ok.warnings and ok.margins[0] == pytest.approx(1 / np.sqrt(2))
    mc_ok = perturb(slant_model, slant, 1e-3, 100, np.random.default_rng(3), sens=ok)
    assert mc_ok.relative_error < 1e-6


def test_near_miss_grazing_counts_chi_infinity_runs():
    """A rotation that barely enters x2 > 1 - 1e-3: perturbed circles of smaller radius
    never enter, and end in chi-infinity (time limit); they are counted, not averaged."""
    model, program = line_program("(spin, top)", "[1, 0]")
    sens = differentiate(model, program, graze_tol=0.1)
    assert sens.status == "grazing" and 0.04 < sens.margins[0] < 0.05  # sqrt(2e-3) = 0.0447
    mc = perturb(model, program, 1e-2, 60, np.random.default_rng(0), sens=sens)
    assert 0 < mc.chi < mc.samples and mc.finite + mc.chi == mc.samples
    assert dict(mc.chi_causes) == {"time_limit": mc.chi}
    assert np.isnan(mc.final_states[np.array(mc.causes) != "end"]).all()
    assert mc.relative_error > 0.1


# ---- (c) the spread shrinks linearly with the radius ----------------------------------------
def test_spread_is_linear_in_the_radius_for_the_optimal_program(planar_best):
    model, program = planar_best
    system = CompiledSystem(model)
    sens = differentiate(model, program, system=system)
    assert sens.status == "ok"
    runs = {r: perturb(model, program, r, 200, np.random.default_rng(7), system=system, sens=sens)
            for r in (1e-4, 1e-3, 1e-2)}
    ratios = [mc.spread_max / r for r, mc in runs.items()]
    assert max(ratios) / min(ratios) < 1.5
    means = [mc.spread_mean / r for r, mc in runs.items()]
    assert max(means) / min(means) < 1.5
    for mc in runs.values():
        assert mc.chi == 0 and mc.changed == 0
        assert mc.spread_max <= 1.5 * mc.linear_max
    # The linear model's error is second order: its relative error grows like the radius.
    e = [runs[r].relative_error for r in (1e-4, 1e-3, 1e-2)]
    assert e[0] < 1e-3
    assert 5 < e[1] / e[0] < 20 and 5 < e[2] / e[1] < 20


def test_monte_carlo_is_reproducible_and_batched(planar):
    model, program = planar
    a = perturb(model, program, 1e-3, 50, np.random.default_rng(11))
    b = perturb(model, program, 1e-3, 50, np.random.default_rng(11))
    assert np.array_equal(a.final_states, b.final_states) and a.spread_mean == b.spread_mean
    assert a.deltas.shape == (50, 2) and np.all(np.linalg.norm(a.deltas, axis=1) <= 1e-3)
    # The nominal row of the batch is the interpreter's run.
    assert np.allclose(a.nominal, simulate(model, program).final_state, rtol=1e-9, atol=1e-12)
    n = perturb(model, program, 1e-3, 50, np.random.default_rng(11), distribution="normal")
    assert n.distribution == "normal" and n.finite == 50


def test_flip_radius_predicts_a_change_of_switching_structure():
    """The nominal no-op of NONLINEAR's last mode holds with a small margin: perturbations
    beyond its flip radius make the mode run, which no linear model follows."""
    model = mdl.check(NONLINEAR, file="nl.mdl")
    program = model.programs["p"]
    sens = differentiate(model, program)
    flip = sens.switches[3].flip_radius
    assert 0.01 < flip < 0.05 and sens.flip_radius == flip
    small = analyse(model, program, 0.2 * flip, 100, np.random.default_rng(0))
    assert small.monte_carlo.changed == 0 and small.monte_carlo.relative_error < 0.05
    large = analyse(model, program, 2 * flip, 100, np.random.default_rng(0))
    assert large.monte_carlo.changed > 0
    assert any("flips whether its interrupt holds" in w for w in large.warnings)


# ---- optimality -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def planar_optimality(planar_best):
    model, program = planar_best
    system = CompiledSystem(model)
    tiny = check_optimality(model, program, 1e-6, 1, np.random.default_rng(0), directions=1, steps=2, system=system)
    wide = check_optimality(model, program, 1e-2, 1, np.random.default_rng(0), directions=1, steps=2, system=system)
    return tiny, wide


def test_optimal_program_stays_optimal_for_tiny_perturbations(planar_optimality):
    tiny, _ = planar_optimality
    assert tiny.status == "ok" and tiny.fraction == 1.0 and tiny.censored
    assert tiny.radius_estimate == 1e-6 and tiny.direction_radii == (1e-6,)
    assert tiny.nominal_cost == pytest.approx(tiny.nominal_best, abs=1e-12)
    assert tiny.solves == 1 + 1 + 1  # x0, one sample, one direction at the full radius


def test_optimality_radius_is_estimated_where_it_is_lost(planar_optimality):
    _, wide = planar_optimality
    # sigma_max(S) ~ 8e2 for this program: at 1e-2 the final state moves by ~8, so another
    # string wins; the bisection finds where.
    assert wide.status == "ok" and not wide.censored
    assert wide.fraction < 1.0
    assert 0 < wide.radius_estimate < 1e-2
    assert all(g >= 0 for g in wide.gaps)


def test_optimality_reports_a_string_that_is_not_optimal_at_x0(planar):
    model, program = planar
    opt = check_optimality(model, program, 1e-3, 1, np.random.default_rng(0), directions=0)
    assert opt.status == "not_optimal" and opt.radius_estimate == 0.0
    assert opt.nominal_cost > opt.nominal_best


# ---- (d) degenerate inputs ------------------------------------------------------------------
@pytest.mark.parametrize("radius", [0.0, -1e-3, float("nan"), float("inf")])
def test_bad_radius(planar, radius):
    model, program = planar
    with pytest.raises(mdl.UsageError, match="the perturbation radius must be a positive number"):
        perturb(model, program, radius, 10, np.random.default_rng(0))
    with pytest.raises(mdl.UsageError, match="the perturbation radius must be a positive number"):
        check_optimality(model, program, radius, 1, np.random.default_rng(0))


def test_bad_sample_count(planar):
    model, program = planar
    with pytest.raises(mdl.UsageError, match="number of samples must be a whole number of at least 1"):
        perturb(model, program, 1e-3, 0, np.random.default_rng(0))


@pytest.mark.parametrize("program, x0, message", [
    ("(right, never)", None, r"the program does not complete, so its final state has no sensitivity: "
                             r"mode 1 \(right, never\) ended in chi-infinity"),
    ("(up, kink)", "[0, 0]", r"switch 1 \(\(up, kink\)\): the interrupt 'kink' is not differentiable at the "
                             r"switch state: the one-sided slopes of its level function along x\[1\] are 1 and -1; "
                             r"it uses abs\(\)"),
    ("(diag, hit)", "[0, 0]", r"the interrupt 'hit' is not differentiable at the switch state.*it uses inside"),
    ("(up, stepped)", "[0, 0]", r"the interrupt 'stepped' is a step function of the state \(it uses floor\(\)\)"),
    ("(lean, wall)", "[0, 1]", r"the interrupt 'wall' is a step function of the state \(it uses a grid lookup\)"),
])
def test_degenerate_programs(program, x0, message):
    model, prog = line_program(program, x0)
    with pytest.raises(MdlRuntimeError, match=message) as info:
        differentiate(model, prog)
    assert "\n" not in info.value.message


def test_empty_program(planar):
    model, _ = planar
    with pytest.raises(MdlRuntimeError, match="the program is empty"):
        differentiate(model, ())
    with pytest.raises(MdlRuntimeError, match="the program is empty"):
        check_optimality(model, (), 1e-3, 1, np.random.default_rng(0))


def test_discrete_system_is_refused():
    model = mdl.check(path=PROGRAMS / "maze.mdl")
    with pytest.raises(MdlRuntimeError, match="for continuous systems; 'maze' is discrete"):
        differentiate(model, model.modes[:2])


def test_start_state_of_the_wrong_size(planar):
    model, program = planar
    with pytest.raises(mdl.UsageError, match="the start state has 3 components, the system has 2"):
        analyse(model, program, 1e-3, 10, np.random.default_rng(0), x0=[1, 1, 1])


# ---- 4. the report --------------------------------------------------------------------------
def test_json_report(planar_best, planar_optimality):
    model, program = planar_best
    report = analyse(model, program, 1e-3, 50, np.random.default_rng(0))
    assert isinstance(report, RobustReport) and report.optimality is None
    report = RobustReport(report.status, report.message, report.problem, report.program, report.radius,
                          report.sensitivity, report.monte_carlo, planar_optimality[1], report.warnings)
    data = json.loads(report.to_json())
    assert data["program"] == [model.mode_name(m) for m in program]
    assert np.allclose(data["sensitivity"], report.sensitivity.matrix)
    assert len(data["sensitivity"]) == 2 and all(len(r) == 2 for r in data["sensitivity"])
    assert [m["switch"] for m in data["margins"]] == [1, 2, 3, 4, 5]
    assert all(0 < m["margin"] <= 1 and m["grazing"] is False for m in data["margins"])
    mc = data["monte_carlo"]
    assert mc["samples"] == 50 and mc["chi_infinity"] == 0 and mc["spread_max"] > 0
    assert isinstance(planar_optimality[1], Optimality)
    assert data["optimality"]["fraction"] == planar_optimality[1].fraction
    assert data["optimality"]["radius_estimate"] == planar_optimality[1].radius_estimate
    text = robust_text(report)
    assert text.startswith("status: ok (5 switches, all transversal)\n")
    assert "sensitivity dx_f/dx0:" in text and "monte carlo: 50 starts" in text and "optimality: " in text


def test_json_writes_non_finite_numbers_as_null():
    model = mdl.check(NONLINEAR, file="nl.mdl")
    report = analyse(model, model.programs["p"], 1e-3, 10, np.random.default_rng(0))
    text = report.to_json()
    assert "NaN" not in text and "Infinity" not in text
    noop = json.loads(text)["margins"][3]
    assert noop["cause"] == "noop" and noop["margin"] is None and noop["rate"] is None
    assert json.loads(text)["margins"][1]["flip_radius"] is None  # t >= 0.7 cannot hold at entry


@pytest.mark.slow
def test_plot(tmp_path, planar):
    model, program = planar
    report = analyse(model, program, 1e-2, 100, np.random.default_rng(0))
    out = tmp_path / "robust.png"
    plot_robust(model, report, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    graze_model, graze = line_program("(right, cubic)")
    report = analyse(graze_model, graze, 1e-3, 50, np.random.default_rng(0))
    svg = tmp_path / "graze.svg"
    plot_robust(graze_model, report, svg)
    assert svg.read_text().lstrip().startswith("<?xml")
