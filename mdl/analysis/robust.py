"""Appendix A: how a program's final state, and its optimality, depend on x0.

Three analyses of one program (a mode string) run from x0, gathered in a ``RobustReport``:

``sensitivity`` (mdl/sensitivity.py)
    The first-order map dx_f/dx0 through every switch, a transversality margin per switch
    and a warning where a switch grazes its interrupt surface.
``monte_carlo``
    Perturbed starts run through the same string, one batched ``run_mode`` call per mode:
    the spread of the final states against the linear prediction S dx0.
``optimality``
    Exact re-solves (explore + DP) from perturbed starts: is the string still optimal, and
    within what radius.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass

import numpy as np

from ..learn.dp import solve
from ..base.errors import MdlRuntimeError
from ..learn.explorer import Explorer, explore
from ..sim.interpreter import simulate
from ..model.ir import Model, ModeModel, ProgramModel
from .sensitivity import Sensitivity, Switch, mode_string, sensitivity
from ..sim.simulator import CAUSES, NOOP, run_mode
from ..sim.system import CompiledSystem

__all__ = [
    "MonteCarlo",
    "Optimality",
    "RobustReport",
    "Sensitivity",
    "Switch",
    "analyse",
    "monte_carlo",
    "optimality",
    "plot_robust",
    "robust_json",
    "robust_text",
    "sensitivity",
]

DEFAULT_MC_SAMPLES = 200
DEFAULT_OPT_SAMPLES = 8


@dataclass(frozen=True, eq=False)
class MonteCarlo:
    """Perturbed runs of one program against the linear prediction.

    ``deltas`` (samples, n) are the perturbations of x0, ``final_states`` (samples, n) where
    each run ended (NaN rows for chi-infinity), ``causes`` the cause of the mode that ended
    each run.  Spreads are |x_f - x_f0|, errors |x_f - x_f0 - S dx0| over finite runs;
    ``relative_error`` = error_mean / spread_mean; ``linear_max`` = sigma_max(S) radius,
    the largest spread the linear model allows on the ball (for normal perturbations
    sigma_max(S) radius sqrt(n)).  ``changed`` counts finite runs whose pattern of no-ops
    differs from the nominal one: the switching structure changed, which no linear model
    follows.
    """

    radius: float
    samples: int
    distribution: str
    finite: int
    chi: int
    chi_causes: tuple[tuple[str, int], ...]
    changed: int
    spread_mean: float
    spread_max: float
    error_mean: float
    error_max: float
    relative_error: float
    linear_max: float
    spread_per_radius: float
    nominal: np.ndarray
    deltas: np.ndarray
    final_states: np.ndarray
    causes: tuple[str, ...]
    changed_runs: np.ndarray  # bool (samples,): the switching structure changed


@dataclass(frozen=True, eq=False)
class Optimality:
    """Is the string still optimal from perturbed starts (exact re-solves)?

    ``fraction`` of the ``samples`` starts for which the string's cost is within ``tol``
    of the re-solved optimum; ``radius_estimate`` the smallest of the per-direction
    bisection estimates and the norms of failing samples (``censored`` when nothing
    failed: the string stayed optimal everywhere looked, the estimate is then ``radius``).
    """

    status: str  # "ok", or "not_optimal" when the string is not optimal at x0 itself
    message: str
    radius: float
    horizon: int
    samples: int
    fraction: float
    radius_estimate: float
    censored: bool
    nominal_cost: float
    nominal_best: float
    gaps: tuple[float, ...]  # cost of the string minus the re-solved optimum, per sample
    direction_radii: tuple[float, ...]
    solves: int
    seconds: float


@dataclass(frozen=True, eq=False)
class RobustReport:
    """Everything ``mdl robust`` reports about one program."""

    status: str  # "ok" or "grazing"
    message: str
    problem: str
    program: tuple[str, ...]
    radius: float
    sensitivity: Sensitivity
    monte_carlo: MonteCarlo | None
    optimality: Optimality | None
    warnings: tuple[str, ...]


# ---- checks ---------------------------------------------------------------------------------
def _check_radius(radius: float) -> float:
    r = float(radius)
    if not math.isfinite(r) or r <= 0:
        raise MdlRuntimeError(f"the perturbation radius must be a positive number, got {radius}")
    return r


def _check_samples(samples: int, what: str = "samples") -> int:
    if int(samples) != samples or samples < 1:
        raise MdlRuntimeError(f"the number of {what} must be a positive whole number, got {samples}")
    return int(samples)


def _with_x0(model: Model, x0) -> Model:
    if x0 is None:
        return model
    x = np.array(x0, dtype=float)
    if x.shape != (model.system.n,):
        raise MdlRuntimeError(f"the start state has {x.size} components, the system has {model.system.n}")
    return dataclasses.replace(model, system=dataclasses.replace(model.system, x0=x))


# ---- 2. Monte Carlo -------------------------------------------------------------------------
def _draw(rng: np.random.Generator, samples: int, n: int, radius: float, distribution: str) -> np.ndarray:
    if distribution == "normal":  # N(0, radius^2 I)
        return radius * rng.standard_normal((samples, n))
    if distribution != "ball":
        raise MdlRuntimeError(f"unknown perturbation distribution '{distribution}' (ball or normal)")
    d = rng.standard_normal((samples, n))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return radius * d * rng.random((samples, 1)) ** (1.0 / n)  # uniform in the ball


def monte_carlo(
    model: Model,
    modes: ProgramModel | tuple[ModeModel, ...],
    radius: float,
    samples: int,
    rng: np.random.Generator,
    x0: np.ndarray | None = None,
    *,
    distribution: str = "ball",
    system: CompiledSystem | None = None,
    sens: Sensitivity | None = None,
) -> MonteCarlo:
    """Run the string from ``samples`` perturbed starts and compare with S dx0.

    Parameters
    ----------
    radius : float
        Perturbations are uniform in the ball of this radius (``distribution="ball"``) or
        normal with this standard deviation per coordinate (``"normal"``).
    samples : int
        Number of perturbed starts; all run in one batched ``run_mode`` call per mode.
    rng : numpy.random.Generator
        The only source of randomness.
    sens : Sensitivity, optional
        A sensitivity already computed for the same model, string and x0.

    Returns
    -------
    MonteCarlo
        Spread and prediction-error statistics; chi-infinity runs are counted apart.
    """
    radius = _check_radius(radius)
    samples = _check_samples(samples)
    system = system or CompiledSystem(model)
    sens = sens or sensitivity(model, modes, x0, system)
    n = model.system.n
    D = _draw(rng, samples, n, radius, distribution)
    # Row 0 is the nominal start, so the reference x_f0 comes from the same batched runs.
    X = np.vstack([sens.x0, sens.x0 + D])
    cause = np.full(X.shape[0], NOOP, dtype=np.int8)
    alive = np.ones(X.shape[0], dtype=bool)
    changed = np.zeros(X.shape[0], dtype=bool)
    for mode, seg in zip(sens.trace.modes, sens.trace.segments):
        idx = np.nonzero(alive)[0]
        if idx.size == 0:
            break
        out = run_mode(system.mode(mode), X[idx], model.simulate)
        X[idx], cause[idx] = out.x, out.cause
        alive[idx] = out.finite
        changed[idx] |= (out.cause == NOOP) != (seg.cause == "noop")
    if not alive[0]:
        raise MdlRuntimeError("the nominal run did not complete in the batched rerun")
    x_f0 = X[0]
    Xf = np.where(alive[1:, None], X[1:], np.nan)
    ok = alive[1:]
    with np.errstate(all="ignore"):
        spread = np.linalg.norm(Xf[ok] - x_f0, axis=1)
        error = np.linalg.norm(Xf[ok] - x_f0 - D[ok] @ sens.matrix.T, axis=1)
        sigma = sens.singular_values
        linear_max = float(sigma[0] * radius * (1.0 if distribution == "ball" else math.sqrt(n)))
    causes = tuple(CAUSES[c] if not a else "end" for c, a in zip(cause[1:], ok))
    chi = tuple((c, causes.count(c)) for c in sorted(set(causes)) if c != "end")
    s_mean, s_max = _stats(spread)
    e_mean, e_max = _stats(error)
    rel = e_mean / s_mean if s_mean > 0 else math.nan
    return MonteCarlo(
        radius, samples, distribution, int(ok.sum()), int((~ok).sum()), chi, int((changed[1:] & ok).sum()),
        s_mean, s_max, e_mean, e_max, rel, linear_max, s_max / radius, x_f0.copy(), D, Xf, causes,
        changed[1:] & ok,
    )


def _stats(a: np.ndarray) -> tuple[float, float]:
    """(mean, max), NaN for no finite runs."""
    return (float(np.mean(a)), float(np.max(a))) if a.size else (math.nan, math.nan)


# ---- 3. optimality --------------------------------------------------------------------------
def _gap(model: Model, system: CompiledSystem, modes, x0, horizon: int, exactly: bool) -> tuple[float, float, float]:
    """(cost of the string, re-solved optimum, gap) from start x0, costs by exact simulation.

    The DP optimum lives on a graph whose states were merged within merge_tol; its program
    is re-simulated, so both costs compared are exact runs, and merging cannot make the
    string look suboptimal.
    """
    m2 = _with_x0(model, x0)
    ex = Explorer(m2, system)
    try:
        layers = explore(ex, horizon)
    finally:
        ex.close()  # its worker processes, if it forked any
    sol = solve(ex, layers, exactly)
    best = simulate(m2, tuple(m2.modes[a] for a in sol.program), system=system).cost
    own = simulate(m2, modes, system=system).cost
    best = min(best, own)
    return own, best, (own - best if math.isfinite(own) else math.inf)


def optimality(
    model: Model,
    modes: ProgramModel | tuple[ModeModel, ...],
    radius: float,
    samples: int,
    rng: np.random.Generator,
    horizon: int | None = None,
    *,
    x0: np.ndarray | None = None,
    directions: int = 2,
    steps: int = 4,
    tol: float = 1e-9,
    system: CompiledSystem | None = None,
) -> Optimality:
    """Re-solve exactly from perturbed starts: is the string still optimal?

    Every check explores the whole layered graph from the perturbed start and solves it by
    DP (``samples + 1 + directions * (steps + 1)`` solves at most): keep the counts small.

    Parameters
    ----------
    radius : float
        Starts are drawn uniformly in the ball of this radius around x0.
    samples : int
        Number of random starts (the fraction is over these).
    rng : numpy.random.Generator
        The only source of randomness (starts and bisection directions).
    horizon : int, optional
        N of the re-solves (default: learn.horizon).
    directions, steps : int
        Bisect the distance to the first loss of optimality along this many random
        directions, with this many halvings each (0 directions: samples only).
    tol : float
        The string is optimal when its cost is within tol (1 + |optimum|) of the optimum.
    """
    radius = _check_radius(radius)
    samples = _check_samples(samples)
    model = _with_x0(model, x0)
    modes = mode_string(modes, model.simulate.max_switches + 1)
    if not modes:
        raise MdlRuntimeError("the program is empty: there is no string whose optimality to test")
    N = model.learn.horizon if horizon is None else int(horizon)
    if N < len(modes):
        raise MdlRuntimeError(f"the program has {len(modes)} modes, more than the horizon {N}; give a horizon of "
                              f"at least {len(modes)}")
    system = system or CompiledSystem(model)
    exactly = model.learn.exactly
    t0 = time.perf_counter()
    x0 = model.system.x0
    n = x0.size
    solves = 0

    def gap_at(x):
        nonlocal solves
        solves += 1
        return _gap(model, system, modes, x, N, exactly)

    def still(g, best):
        return g <= tol * (1.0 + abs(best))

    def optimal_at(x) -> bool:
        _, best, g = gap_at(x)
        return still(g, best)

    own0, best0, g0 = gap_at(x0)
    if not math.isfinite(own0):
        raise MdlRuntimeError("the program does not complete from x0, so it cannot be optimal there")
    D = _draw(rng, samples, n, radius, "ball")
    gaps, fails = [], []
    for d in D:
        _, best, g = gap_at(x0 + d)
        gaps.append(g)
        if not still(g, best):
            fails.append(float(np.linalg.norm(d)))
    fraction = 1.0 - len(fails) / samples
    units = _draw(rng, directions, n, 1.0, "normal") if directions > 0 else np.zeros((0, n))
    radii = [_bisect(lambda r: optimal_at(x0 + r * u / np.linalg.norm(u)), radius, steps) for u in units]
    estimate = min([radius] + fails + radii)
    censored = not fails and all(r == radius for r in radii)
    status, message = "ok", f"still optimal for {fraction:.0%} of {samples} starts within {radius:.3g}"
    if not still(g0, best0):
        status = "not_optimal"
        message = f"the string is not optimal at x0 itself: its cost exceeds the optimum by {g0:.6g}"
        estimate = 0.0
    return Optimality(status, message, radius, N, samples, fraction, estimate, censored, own0, best0, tuple(gaps),
                      tuple(radii), solves, time.perf_counter() - t0)


def _bisect(optimal_at, radius: float, steps: int) -> float:
    """Distance along one direction to the first loss of optimality, to radius / 2^(steps+1).

    Returns ``radius`` when the string is still optimal there (censored: optimal as far as
    we looked); assumes one change of optimality along the segment, as bisection must.
    """
    if optimal_at(radius):
        return radius
    lo, hi = 0.0, radius
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if optimal_at(mid) else (lo, mid)
    return 0.5 * (lo + hi)


# ---- 4. the report --------------------------------------------------------------------------
def analyse(
    model: Model,
    modes: ProgramModel | tuple[ModeModel, ...],
    radius: float,
    samples: int,
    rng: np.random.Generator,
    x0: np.ndarray | None = None,
    *,
    optimality_samples: int = 0,
    horizon: int | None = None,
    graze_tol: float | None = None,
    distribution: str = "ball",
) -> RobustReport:
    """Sensitivity, Monte Carlo (``samples`` > 0) and optionally optimality, in one report.

    ``optimality_samples`` > 0 adds the exact re-solves (expensive); ``samples`` = 0 skips
    the Monte Carlo runs.  See ``sensitivity``, ``monte_carlo`` and ``optimality``.
    """
    radius = _check_radius(radius)
    model = _with_x0(model, x0)
    system = CompiledSystem(model)
    sens = sensitivity(model, modes, None, system, graze_tol)
    mc = monte_carlo(model, modes, radius, samples, rng, distribution=distribution, system=system, sens=sens) \
        if samples else None
    opt = optimality(model, sens.trace.modes, radius, optimality_samples, rng, horizon, system=system) \
        if optimality_samples else None
    warnings = list(sens.warnings)
    for sw in sens.switches:
        if sw.flip_radius < radius:
            warnings.append(f"switch {sw.index} ({sw.mode}): a perturbation of x0 of about {sw.flip_radius:.3g} "
                            f"(< radius {radius:.3g}) flips whether its interrupt holds at entry, so a no-op "
                            "appears or disappears; the linear model holds only well inside that")
    if mc is not None and mc.changed:
        warnings.append(f"{mc.changed} of {mc.samples} perturbed runs switched with another pattern of no-ops "
                        "than the nominal run")
    if mc is not None and mc.chi:
        warnings.append(f"{mc.chi} of {mc.samples} perturbed runs ended in chi-infinity "
                        f"({', '.join(f'{c}: {k}' for c, k in mc.chi_causes)})")
    names = tuple(model.mode_name(m) for m in sens.trace.modes)
    return RobustReport(sens.status, sens.message, model.name, names, radius, sens, mc, opt, tuple(warnings))


def _clean(v):
    """JSON-ready values: arrays to lists, non-finite numbers to null."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_clean(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v


def robust_json(report: RobustReport) -> str:
    """One JSON object: sensitivity matrix, margins per switch, Monte Carlo, optimality."""
    s = report.sensitivity
    record = {
        "status": report.status,
        "message": report.message,
        "problem": report.problem,
        "program": list(report.program),
        "radius": report.radius,
        "x0": s.x0,
        "final_state": s.final_state,
        "sensitivity": s.matrix,
        "singular_values": s.singular_values,
        "flip_radius": s.flip_radius,
        "graze_tol": s.graze_tol,
        "margins": [
            {"switch": w.index, "mode": w.mode, "cause": w.cause, "tau": w.tau, "state": w.state,
             "rate": w.rate, "margin": w.transversality, "flip_radius": w.flip_radius, "dtau": w.dtau,
             "grazing": w.cause == "interrupt" and not w.transversality >= s.graze_tol}
            for w in s.switches
        ],
        "monte_carlo": None,
        "optimality": None,
        "warnings": list(report.warnings),
    }
    mc = report.monte_carlo
    if mc is not None:
        record["monte_carlo"] = {
            "radius": mc.radius, "samples": mc.samples, "distribution": mc.distribution, "finite": mc.finite,
            "chi_infinity": mc.chi, "chi_causes": dict(mc.chi_causes), "changed": mc.changed,
            "spread_mean": mc.spread_mean,
            "spread_max": mc.spread_max, "error_mean": mc.error_mean, "error_max": mc.error_max,
            "relative_error": mc.relative_error, "linear_max": mc.linear_max,
            "spread_per_radius": mc.spread_per_radius,
        }
    op = report.optimality
    if op is not None:
        record["optimality"] = {
            "status": op.status, "message": op.message, "radius": op.radius, "horizon": op.horizon,
            "samples": op.samples, "fraction": op.fraction, "radius_estimate": op.radius_estimate,
            "censored": op.censored, "nominal_cost": op.nominal_cost, "nominal_best": op.nominal_best,
            "direction_radii": op.direction_radii, "solves": op.solves, "seconds": op.seconds,
        }
    return json.dumps(_clean(record), indent=2, allow_nan=False)


def robust_text(report: RobustReport) -> str:
    """The plain lines ``mdl robust`` prints on stdout (numbers by mdl.report.short)."""
    from ..ui.report import short, vec  # lazily: mdl.report brings rich with it

    s = report.sensitivity
    out = [f"status: {report.status} ({report.message})", f"program: {' '.join(report.program)}",
           f"final state: {vec(s.final_state)}", "sensitivity dx_f/dx0:"]
    out += [f"  {vec(row)}" for row in s.matrix]
    out.append(f"singular values: {vec(s.singular_values)}")
    out.append("switch  mode  tau  L_f g  margin  flip radius")
    out += [f"  {w.index}  {w.mode}  {short(w.tau)}  {short(w.rate, 3)}  {short(w.transversality, 3)}  "
            f"{short(w.flip_radius, 3)}" + ("  (no-op)" if w.cause == "noop" else "") for w in s.switches]
    mc = report.monte_carlo
    if mc is not None:
        out.append(f"monte carlo: {mc.samples} starts, {mc.distribution} of radius {short(mc.radius)}: spread mean "
                   f"{short(mc.spread_mean)}, max {short(mc.spread_max)} (linear model max {short(mc.linear_max)}); "
                   f"prediction error mean {short(mc.error_mean)}, max {short(mc.error_max)}; relative error "
                   f"{short(mc.relative_error, 3)}; chi-infinity {mc.chi}; other no-op pattern {mc.changed}")
    op = report.optimality
    if op is not None:
        bound = "at least " if op.censored else ""
        out.append(f"optimality: {op.message}; radius estimate {bound}{short(op.radius_estimate, 3)} "
                   f"(horizon {op.horizon}, {op.solves} exact solves, {op.seconds:.1f} s)")
    return "\n".join(out) + "\n"


def plot_robust(model: Model, report: RobustReport, path) -> None:
    """Draw the report to PNG or SVG: see mdl/robust_plot.py."""
    from ..ui.robust_plot import plot_robust as draw

    draw(model, report, path)
