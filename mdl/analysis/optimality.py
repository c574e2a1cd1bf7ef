"""Is a program still optimal from perturbed starts?  Exact re-solves (explore + DP)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..base.errors import MdlRuntimeError
from ..learn.dp import solve
from ..learn.explorer import Explorer, explore
from ..model.ir import Model, ModeModel, ProgramModel
from ..sim.compile.compiled_system import CompiledSystem
from ..sim.run_program import simulate
from .arguments import check_radius, check_samples, mode_string, with_x0
from .perturb import draw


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


def _gap(model: Model, system: CompiledSystem, modes, x0, horizon: int, exactly: bool) -> tuple[float, float, float]:
    """(cost of the string, re-solved optimum, gap) from start x0, costs by exact simulation.

    The DP optimum lives on a graph whose states were merged within merge_tol; its program
    is re-simulated, so both costs compared are exact runs, and merging cannot make the
    string look suboptimal.
    """
    m2 = with_x0(model, x0)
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


def check_optimality(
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
    radius = check_radius(radius)
    samples = check_samples(samples, "optimality samples", model.system.n)
    model = with_x0(model, x0)
    modes, N = _string_and_horizon(model, modes, horizon)
    system = CompiledSystem.of(model, system)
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
    D = draw(rng, samples, n, radius, "ball")
    gaps, fails = [], []
    for d in D:
        _, best, g = gap_at(x0 + d)
        gaps.append(g)
        if not still(g, best):
            fails.append(float(np.linalg.norm(d)))
    fraction = 1.0 - len(fails) / samples
    units = draw(rng, directions, n, 1.0, "normal") if directions > 0 else np.zeros((0, n))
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


def _string_and_horizon(model: Model, modes, horizon: int | None) -> tuple[tuple[ModeModel, ...], int]:
    modes = mode_string(modes, model.simulate.max_switches + 1)
    if not modes:
        raise MdlRuntimeError("the program is empty: there is no string whose optimality to test")
    N = model.learn.horizon if horizon is None else int(horizon)
    if N < len(modes):
        raise MdlRuntimeError(f"the program has {len(modes)} modes, more than the horizon {N}; give a horizon of "
                              f"at least {len(modes)}")
    return modes, N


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
