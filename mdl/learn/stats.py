"""What an exploration counts: nodes per depth, merges, no-ops, chi-infinity and its causes,
the transitions integrated and the model time they took, the seconds of each phase."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..sim.run_mode import CAUSES, NOOP, TIME_LIMIT


@dataclass
class Stats:
    per_depth: list[int] = field(default_factory=list)  # (x, k) nodes per depth
    merges: int = 0  # transitions whose end state merged with a known one
    noops: int = 0
    chi: int = 0  # transitions into chi-infinity
    chi_causes: dict[str, int] = field(default_factory=dict)
    integrated: int = 0  # transitions integrated
    pruned: int = 0
    seconds: dict[str, float] = field(default_factory=dict)
    # Model time (steps, in a discrete system) of the integrated transitions, and of those
    # that ended in chi-infinity by the time limit: what a time limit costs learning.
    time_integrated: float = 0.0
    time_limited: float = 0.0

    def count(self, cause: np.ndarray, merged: int, tau: np.ndarray) -> None:
        """A batch of integrated transitions: their causes and durations, and how many of
        their end states merged with a state known before."""
        spent = np.where(np.isfinite(tau), tau, 0.0)
        self.time_integrated += float(spent.sum())
        self.time_limited += float(spent[cause == TIME_LIMIT].sum())
        self.integrated += int(cause.size)
        self.noops += int((cause == NOOP).sum())
        bad = cause[cause > NOOP]
        self.chi += int(bad.size)
        for c in np.unique(bad):
            self.chi_causes[CAUSES[c]] = self.chi_causes.get(CAUSES[c], 0) + int((bad == c).sum())
        self.merges += merged


__all__ = ["Stats"]
