"""A program's cost over a start set: each start run as ``mdl run --x0`` runs it, then the
objective (mean or max) of the costs.

The one evaluation of a program over starts: ``mdl learn`` reports the learned program's
and the single-start optimum's with it, and ``mdl robust --starts`` compares any programs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base.numbers import plain
from ..model.ir import Model, ModeModel, ProgramModel
from ..sim.compile.compiled_system import CompiledSystem
from ..sim.run_program import simulate
from .product import aggregate

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


@dataclass(frozen=True)
class OverStarts:
    """The costs of one program from each start of a set, and their objective.

    ``costs[i]`` is what ``mdl run --x0`` of start i gives (inf where the run ends in
    chi-infinity); ``ends[i]`` how that run ended (``end``, ``goal`` or the chi-infinity
    cause); ``value`` the objective of the costs (mean or max; inf when one is).
    """

    objective: str
    starts: np.ndarray  # (K, n)
    costs: np.ndarray  # (K,)
    ends: tuple[str, ...]
    value: float

    @property
    def size(self) -> int:
        return int(self.costs.size)

    @property
    def chi(self) -> dict[str, int]:
        """Starts whose run ended in chi-infinity, by cause."""
        out: dict[str, int] = {}
        for end in self.ends:
            if end not in ("end", "goal"):
                out[end] = out.get(end, 0) + 1
        return dict(sorted(out.items()))

    def summary(self) -> dict:
        """mean, max, min and quantiles of the costs (over the finite ones: ``finite``
        says how many; with one infinite the mean and max are inf)."""
        c = self.costs
        fin = c[np.isfinite(c)]
        q = np.quantile(fin, QUANTILES) if fin.size else np.full(len(QUANTILES), np.nan)
        return {"mean": float(aggregate(c, "mean")), "max": float(aggregate(c, "max")),
                "min": float(c.min()) if c.size else float("nan"), "finite": int(fin.size),
                "quantiles": {f"{p:g}": float(v) for p, v in zip(QUANTILES, q)}}

    def to_dict(self) -> dict:
        return plain({"objective": self.objective, "starts": self.size, "cost": self.value, **self.summary(),
                      "chi_infinity": sum(self.chi.values()), "chi_causes": self.chi,
                      "per_start": [{"start": tuple(map(float, x)), "cost": float(c), "end": e}
                                    for x, c, e in zip(self.starts, self.costs, self.ends)]})


@dataclass(frozen=True)
class Nominal:
    """The single-start optimum (learned from x0 alone) and its costs over the same starts:
    what learning over the set bought, or cost."""

    program: tuple[ModeModel, ...]
    over: OverStarts


def evaluate(model: Model, program: ProgramModel | tuple[ModeModel, ...], starts: np.ndarray, objective: str,
             system: CompiledSystem | None = None, budget=None) -> OverStarts:
    """Run ``program`` from every row of ``starts`` (K, n) by the interpreter; the costs
    and their ``objective`` ("mean" or "max")."""
    system = CompiledSystem.of(model, system)
    costs, ends = np.empty(starts.shape[0]), []
    for i, x in enumerate(starts):
        trace = simulate(model, program, x, system=system, budget=budget)
        costs[i] = trace.cost if trace.status != "incomplete" else np.inf
        ends.append(trace.cause)
    return OverStarts(objective, np.array(starts, dtype=float), costs, tuple(ends), float(aggregate(costs, objective)))


__all__ = ["Nominal", "OverStarts", "QUANTILES", "evaluate"]
