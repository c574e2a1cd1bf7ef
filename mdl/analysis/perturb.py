"""Perturbed starts run through one program, against the linear prediction S dx0.

All perturbed starts run in one batched ``run_mode`` call per mode; the spread of the
final states is compared with the first-order map of mdl/analysis/sensitivity.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..base.errors import MdlRuntimeError
from ..model.ir import Model, ModeModel, ProgramModel
from ..sim.compile.compiled_system import CompiledSystem
from ..sim.run_mode import CAUSES, NOOP, run_mode
from .arguments import check_radius, check_samples
from .sensitivity import Sensitivity, differentiate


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


def draw(rng: np.random.Generator, samples: int, n: int, radius: float, distribution: str) -> np.ndarray:
    if distribution == "normal":  # N(0, radius^2 I)
        return radius * rng.standard_normal((samples, n))
    if distribution != "ball":
        raise MdlRuntimeError(f"unknown perturbation distribution '{distribution}' (ball or normal)")
    d = rng.standard_normal((samples, n))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return radius * d * rng.random((samples, 1)) ** (1.0 / n)  # uniform in the ball


def perturb(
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
    radius = check_radius(radius)
    samples = check_samples(samples, n=model.system.n)
    system = CompiledSystem.of(model, system)
    sens = sens or differentiate(model, modes, x0, system)
    n = model.system.n
    D = draw(rng, samples, n, radius, distribution)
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
