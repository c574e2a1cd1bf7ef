"""The arguments every analysis of Appendix A checks: a radius, a count, a start state."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..base.errors import UsageError
from ..model.ir import Model, ModeModel, ProgramModel


# Perturbed starts are drawn as one (samples, n) array and run as one batch: 10^7 starts of
# a 2-state system are 160 MB a copy, and take minutes; more is a mistake, not a wish.
MAX_SAMPLES = 10_000_000


def check_radius(radius: float) -> float:
    r = float(radius)
    if not math.isfinite(r) or r <= 0:
        raise UsageError(f"the perturbation radius must be a positive number, got {radius}")
    return r


def check_samples(samples: int, what: str = "samples") -> int:
    if int(samples) != samples or samples < 1:
        raise UsageError(f"the number of {what} must be a positive whole number, got {samples}")
    if samples > MAX_SAMPLES:
        raise UsageError(f"the number of {what} must be at most {MAX_SAMPLES:_}, got {samples:_}")
    return int(samples)


def with_x0(model: Model, x0) -> Model:
    if x0 is None:
        return model
    x = np.array(x0, dtype=float)
    if x.shape != (model.system.n,):
        raise UsageError(f"the start state has {x.size} components, the system has {model.system.n}")
    if not np.isfinite(x).all():
        raise UsageError(f"the start state must be finite, got {list(x)}")
    return dataclasses.replace(model, system=dataclasses.replace(model.system, x0=x))


def mode_string(program, limit: int | None = None) -> tuple[ModeModel, ...]:
    """The flat mode string of a program or of a sequence of modes, cut after ``limit``
    (a ``repeat 10^9`` is not unrolled into memory: the switch cap ends its run first)."""
    if isinstance(program, ProgramModel):
        return program.flat(limit)
    return tuple(program)
