"""The switching structure a refinement keeps: what differs between two runs' structures,
and the edge of one structure's region along a segment of thresholds (bisection)."""

from __future__ import annotations

import numpy as np

from ..model.ir import Model
from .gradient import Evaluation, Objective

BISECTIONS = 40  # to a boundary: 2^-40 of the step
HALVINGS = 6  # of a step whose switching times do not look continuous


def difference(names: list[str], ref: Evaluation, new: Evaluation) -> str | None:
    """Why ``new`` has another switching structure than ``ref`` (None if it has the same);
    ``names`` are the modes of the string as the program names them."""
    if new.signature == ref.signature:
        return None
    a, b = ref.signature, new.signature
    for k, (ca, cb) in enumerate(zip(a[2], b[2])):
        where = f"switch {k + 1} ({names[k]})"
        if ca != cb:
            if cb == "noop":
                return f"{where} would vanish: its interrupt would hold at entry"
            if ca == "noop":
                return f"{where}, a no-op, would become a mode that runs"
            return f"{where} would end in chi-infinity ({cb})"
        if a[3][k] != b[3][k]:
            return f"{where} would graze its surface (|L_f g| < simulate.graze_tol)"
        if a[4] and b[4] and a[4][k] != b[4][k]:
            return f"mode {k + 1} ({names[k]}) would cross a jump of the running cost {b[4][k]} times, not {a[4][k]}"
    if len(a[2]) != len(b[2]) or a[0] != b[0]:
        if a[0] == "goal":
            return f"the goal would no longer be reached after mode {len(a[2])}"
        return f"the program would end after {len(b[2])} modes ({b[1]}), not {len(a[2])} ({a[1]})"
    return "the switching structure would change"


def jumped(e0: Evaluation, e1: Evaluation) -> bool:
    """Whether the switching times between two points of one structure fail the trapezoid
    test: a smooth tau(a) changes by (dtau0 + dtau1)/2 . d to third order, a jump does not."""
    d = e1.values - e0.values
    pred = 0.5 * (e0.dtau + e1.dtau) @ d
    err = np.abs(e1.tau - e0.tau - pred)
    scale = 0.5 * (np.abs(e0.dtau @ d) + np.abs(e1.dtau @ d))
    return bool(np.any(err > 0.25 * scale + 1e-7 * (1.0 + np.abs(e0.tau))))


class Search:
    """The feasible region of one structure, as seen from evaluated points."""

    def __init__(self, model: Model, objective: Objective, nominal: Evaluation, names: list[str]):
        self.model, self.objective, self.nominal, self.names = model, objective, nominal, names

    def reason(self, e0: Evaluation, e1: Evaluation, depth: int = 0) -> str | None:
        """Why the segment e0 -> e1 leaves the structure (None if it does not)."""
        why = difference(self.names, self.nominal, e1)
        if why is not None or not self.model.system.continuous:
            return why
        if not np.all(np.isfinite(e1.gradient)):
            return "the run would meet a jump of the running cost (a wall) tangentially: no derivative there"
        if not jumped(e0, e1):
            return None
        if depth >= HALVINGS:
            k = int(np.argmax(np.abs(e1.tau - e0.tau - 0.5 * (e0.dtau + e1.dtau) @ (e1.values - e0.values))))
            return f"switch {k + 1} ({self.names[k]}) would fire at a different crossing of its surface"
        mid = self.objective(0.5 * (e0.values + e1.values))
        return self.reason(e0, mid, depth + 1) or self.reason(mid, e1, depth + 1)

    def edge(self, good: Evaluation, bad_values: np.ndarray) -> tuple[Evaluation, str]:
        """The last point of the structure on the segment good -> bad, and what ends it."""
        bad = self.objective(bad_values)
        why = self.reason(good, bad) or "the switching structure would change"
        for _ in range(BISECTIONS):
            mid = self.objective(0.5 * (good.values + bad.values))
            if np.array_equal(mid.values, good.values) or np.array_equal(mid.values, bad.values):
                break
            # Short segments need few halvings to tell a jump from a curve.
            r = self.reason(good, mid, HALVINGS - 2)
            if r is None:
                good = mid
            else:
                bad, why = mid, r
        return good, why


__all__ = ["Search", "difference", "jumped"]
