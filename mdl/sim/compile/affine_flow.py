"""The exact flow of an affine mode, Y' = M [Y; 1], as data for the compiled core.

The core steps an affine mode with a fixed step h that keeps ||M|| h <= 1/2, by the
matrix E = e^{Mh}, and evaluates the flow inside a step by the eigen-decomposition of the
state block (when it is well conditioned) or by the 18-term Taylor series of e^{Ms},
0 <= s <= h, exact to rounding.  This module computes those matrices once per mode and
time limit.
"""

from __future__ import annotations

import numpy as np

from ..core.constants import AFFINE_NORM_STEP
from . import exponentials


class AffineFlow:
    """E = e^{Mh}, M^T, the step h, and (lam, V^T, V^-T, x*) or None, for one mode."""

    def __init__(self, M: np.ndarray, h_cap: float):
        self.M = M
        norm = float(np.linalg.norm(M, 2))
        self.h = h_cap if norm == 0 else min(h_cap, AFFINE_NORM_STEP / norm)
        # scipy's expm, kept on disk (exponentials.py): scipy.linalg is 0.3 s of imports.
        self.E = exponentials.expm(M * self.h)
        self.MT = np.ascontiguousarray(M.T)
        self.eigen = self._diagonalise(M)

    @staticmethod
    def _diagonalise(M: np.ndarray):
        """(lam, V^T, V^-T, x*) with x(s) = V e^{lam s} V^-1 (x - x*) + x*, when A is
        invertible and well diagonalisable; None sends the core to the Taylor series."""
        n = M.shape[0] - 2
        A, b = M[:n, :n], M[:n, n + 1]
        if n == 0 or np.linalg.cond(A) > 1e10:
            return None
        lam, V = np.linalg.eig(A)
        if not np.all(np.isfinite(lam)) or np.linalg.cond(V) > 1e4:
            return None
        xstar = -np.linalg.solve(A, b)  # the equilibrium
        Vinv = np.linalg.inv(V)
        return lam, np.ascontiguousarray(V.T), np.ascontiguousarray(Vinv.T), xstar

    def driver_eigen(self) -> tuple:
        """The eigen-decomposition as the core takes it (empty arrays: none)."""
        if self.eigen is None:
            return (np.zeros(0, complex), np.zeros((0, 0), complex), np.zeros((0, 0), complex), np.zeros(0))
        lam, VT, VinvT, xstar = self.eigen
        return tuple(np.ascontiguousarray(a, dtype=complex) for a in (lam, VT, VinvT)) + (
            np.ascontiguousarray(xstar, dtype=float),)
