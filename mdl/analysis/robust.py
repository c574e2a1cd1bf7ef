"""Appendix A: how a program's final state, and its optimality, depend on x0.

Three analyses of one program (a mode string) run from x0, gathered in a ``RobustReport``:

``differentiate`` (sensitivity.py)
    The first-order map dx_f/dx0 through every switch, a transversality margin per switch
    and a warning where a switch grazes its interrupt surface.
``perturb`` (perturb.py)
    Perturbed starts run through the same string, one batched ``run_mode`` call per mode:
    the spread of the final states against the linear prediction S dx0.
``check_optimality`` (optimality.py)
    Exact re-solves (explore + DP) from perturbed starts: is the string still optimal, and
    within what radius.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base.numbers import dumps, plain, short, vec
from ..model.ir import Model, ModeModel, ProgramModel
from ..sim.compile.compiled_system import CompiledSystem
from .arguments import check_radius, check_samples, with_x0
from .optimality import Optimality, check_optimality
from .perturb import MonteCarlo, perturb
from .sensitivity import SWITCH_COLUMNS, Sensitivity, Switch, differentiate

__all__ = ["MonteCarlo", "Optimality", "RobustReport", "Sensitivity", "Switch", "analyse", "check_optimality",
           "differentiate", "perturb"]

DEFAULT_MC_SAMPLES = 200
DEFAULT_OPT_SAMPLES = 8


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

    def to_dict(self) -> dict:
        """The record of ``mdl robust --json`` (schema in docs/commands.md): plain, JSON-ready."""
        s = self.sensitivity
        record = {
            "status": self.status,
            "message": self.message,
            "problem": self.problem,
            "program": list(self.program),
            "radius": self.radius,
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
            "warnings": list(self.warnings),
        }
        mc = self.monte_carlo
        if mc is not None:
            record["monte_carlo"] = {
                "radius": mc.radius, "samples": mc.samples, "distribution": mc.distribution, "finite": mc.finite,
                "chi_infinity": mc.chi, "chi_causes": dict(mc.chi_causes), "changed": mc.changed,
                "spread_mean": mc.spread_mean,
                "spread_max": mc.spread_max, "error_mean": mc.error_mean, "error_max": mc.error_max,
                "relative_error": mc.relative_error, "linear_max": mc.linear_max,
                "spread_per_radius": mc.spread_per_radius,
            }
        op = self.optimality
        if op is not None:
            record["optimality"] = {
                "status": op.status, "message": op.message, "radius": op.radius, "horizon": op.horizon,
                "samples": op.samples, "fraction": op.fraction, "radius_estimate": op.radius_estimate,
                "censored": op.censored, "nominal_cost": op.nominal_cost, "nominal_best": op.nominal_best,
                "direction_radii": op.direction_radii, "solves": op.solves, "seconds": op.seconds,
            }
        return plain(record)

    def to_json(self) -> str:
        return dumps(self.to_dict())

    def __repr__(self) -> str:
        return (f"<RobustReport {self.status}: {len(self.program)} modes, radius {short(self.radius)}, "
                f"singular values {vec(self.sensitivity.singular_values)}>")

    def _repr_html_(self) -> str:
        """The report in a notebook: the sensitivity, the switches, the perturbed runs."""
        from ..base import html

        s, mc, op = self.sensitivity, self.monte_carlo, self.optimality
        facts = [("program", " ".join(self.program)), ("final state", vec(s.final_state)),
                 ("singular values", vec(s.singular_values)), ("flip radius", short(s.flip_radius, 3))]
        if mc is not None:
            facts += [("monte carlo", f"{mc.samples} starts, {mc.distribution} of radius {short(mc.radius)}: spread "
                                      f"mean {short(mc.spread_mean)}, max {short(mc.spread_max)} (linear model max "
                                      f"{short(mc.linear_max)}); relative error {short(mc.relative_error, 3)}"),
                      ("perturbed runs", f"chi-infinity {mc.chi}; other no-op pattern {mc.changed}")]
        if op is not None:
            facts.append(("optimality", f"{op.message}; radius estimate {'at least ' * op.censored}"
                                        f"{short(op.radius_estimate, 3)} ({op.solves} exact solves)"))
        n = s.matrix.shape[0]
        rows = [(f"x_f[{i}]",) + tuple(short(v) for v in row) for i, row in enumerate(s.matrix, 1)]
        matrix = html.table(("dx_f/dx0",) + tuple(f"x0[{j}]" for j in range(1, n + 1)), rows, text=(0,))
        kind = "ok" if self.status == "ok" else "warning"
        return html.box(f"robustness: {html.tone(self.status, kind)} ({html.esc(self.message)})", html.facts(facts),
                        matrix, html.table(SWITCH_COLUMNS, [w.cells() for w in s.switches], text=(1,)),
                        html.notes("warning", self.warnings))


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
    system: CompiledSystem | None = None,
) -> RobustReport:
    """Sensitivity, Monte Carlo (``samples`` > 0) and optionally optimality, in one report.

    ``optimality_samples`` > 0 adds the exact re-solves (expensive); ``samples`` = 0 skips
    the Monte Carlo runs.  See ``differentiate``, ``perturb`` and ``check_optimality``.
    ``system`` reuses the model compiled by the caller (its start state does not matter).
    """
    radius = check_radius(radius)
    model = with_x0(model, x0)
    # The counts before any run: a count the memory cannot hold is refused, not found out.
    samples = check_samples(samples, n=model.system.n) if samples else 0
    if optimality_samples:
        optimality_samples = check_samples(optimality_samples, "optimality samples", model.system.n)
    system = CompiledSystem.of(model, system)
    sens = differentiate(model, modes, None, system, graze_tol)
    mc = perturb(model, modes, radius, samples, rng, distribution=distribution, system=system, sens=sens) \
        if samples else None
    opt = check_optimality(model, sens.trace.modes, radius, optimality_samples, rng, horizon, system=system) \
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
