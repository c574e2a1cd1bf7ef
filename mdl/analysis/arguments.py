"""The arguments every analysis of Appendix A checks: a radius, a count, a start state."""

from __future__ import annotations

import dataclasses

from ..base.arguments import positive, state, whole
from ..base.errors import UsageError
from ..model.ir import Model, ModeModel, ProgramModel

# Perturbed starts are drawn as one (samples, n) array and run as one batch, of which the
# analysis holds about eight copies (starts, end states, runs, predictions): a copy may take
# 160 MB, 10^7 starts of a 2-state system (10^7 starts take minutes already), so a system of
# 300 states takes 66,666. More is a mistake, not a wish: refused before any run.
MAX_SAMPLES = 10_000_000
SAMPLE_BYTES = 160_000_000


def check_radius(radius: float) -> float:
    return positive(radius, "perturbation radius", "a positive number")


def check_samples(samples: int, what: str = "samples", n: int | None = None) -> int:
    """A count of perturbed starts from 1, at most ``MAX_SAMPLES`` and, of a system of
    ``n`` states, at most ``SAMPLE_BYTES`` of starts."""
    count = whole(samples, f"number of {what}", 1, MAX_SAMPLES)
    if n is not None and count * n * 8 > SAMPLE_BYTES:
        raise UsageError(f"the number of {what} must be at most {SAMPLE_BYTES // (8 * n):_} for a system of {n} "
                         f"states, got {count:_} ({count * n * 8 / 1e9:.3g} GB a copy of the starts, past "
                         f"{SAMPLE_BYTES / 1e6:.0f} MB)")
    return count


def with_x0(model: Model, x0) -> Model:
    if x0 is None:
        return model
    x = state(x0, model.system.n)
    return dataclasses.replace(model, system=dataclasses.replace(model.system, x0=x))


def mode_string(program, limit: int | None = None) -> tuple[ModeModel, ...]:
    """The flat mode string of a program or of a sequence of modes, cut after ``limit``
    (a ``repeat 10^9`` is not unrolled into memory: the switch cap ends its run first)."""
    if isinstance(program, ProgramModel):
        return program.flat(limit)
    return tuple(program)
