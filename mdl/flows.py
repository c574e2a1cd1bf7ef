"""Batched flows of one mode: the exact affine flow and an adaptive Runge-Kutta (DOP853).

Both advance many augmented states at once with per-row step sizes, and both can
re-evaluate the flow at any time inside the last step (``advance``), which the simulator
uses to locate events: for the affine flow exactly (matrix exponential, Taylor series on a
short interval), for Runge-Kutta by a fresh step of the same method from the step start,
which is as accurate as the step itself.
"""

from __future__ import annotations

import numpy as np
import scipy.integrate
import scipy.linalg

# The Dormand-Prince 8(5,3) tableau, as scipy ships it (class attributes of DOP853).
_DOP = scipy.integrate.DOP853
_A = np.asarray(_DOP.A, dtype=float)
_B = np.asarray(_DOP.B, dtype=float)
_E3 = np.asarray(_DOP.E3, dtype=float)
_E5 = np.asarray(_DOP.E5, dtype=float)
_STAGES = _DOP.n_stages
_ERR_EXP = -1.0 / (_DOP.error_estimator_order + 1)
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0


class AffineFlow:
    """Exact flow of Y' = M [Y; 1]: steps of a fixed length h with e^{Mh}, Taylor inside.

    The step h keeps ||M|| h <= 1/2, so the state changes little within a step (the event
    search looks for crossings inside each step) and an 18-term Taylor series of e^{Ms},
    0 <= s <= h, is exact to rounding.
    """

    TERMS = 18  # ||Ms|| <= 1/2: the remainder is below 0.5^18 / 18! ~ 6e-22

    def __init__(self, M: np.ndarray, h_cap: float):
        self.M = M
        norm = float(np.linalg.norm(M, 2))
        self.h = h_cap if norm == 0 else min(h_cap, 0.5 / norm)
        self.E = scipy.linalg.expm(M * self.h)
        self.MT = np.ascontiguousarray(M.T)
        self._eigen = self._diagonalise(M)

    @staticmethod
    def _diagonalise(M: np.ndarray):
        """(lam, V, V^-1, x*) with x(s) = V e^{lam s} V^-1 (x - x*) + x*, when A is
        invertible and well diagonalisable; None sends ``advance`` to the Taylor series."""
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

    def first_step(self, Y: np.ndarray, h_max: np.ndarray) -> np.ndarray:
        return np.full(Y.shape[0], self.h)

    def step(self, Y, h_try, h_max):
        """One step per row: returns (Y1, h_used, h_next)."""
        h = np.minimum(self.h, h_max)
        full = h >= self.h
        Z = np.concatenate([Y, np.ones((Y.shape[0], 1))], axis=1)
        Y1 = np.empty_like(Y)
        if full.all():
            Y1[:] = (Z @ self.E.T)[:, :-1]
        else:
            Y1[full] = (Z[full] @ self.E.T)[:, :-1]
            Y1[~full] = self.advance(Y[~full], h[~full])
        return Y1, h, np.full_like(h, self.h)

    def advance(self, Y: np.ndarray, s: np.ndarray) -> np.ndarray:
        """e^{Ms} [Y; 1] per row, for 0 <= s <= h."""
        if self._eigen is not None and not np.iscomplexobj(Y):
            lam, VT, VinvT, xstar = self._eigen
            n = lam.size
            c = (Y[:, :n] - xstar) @ VinvT
            out = np.empty_like(Y)
            out[:, :n] = ((c * np.exp(np.outer(s, lam))) @ VT).real + xstar
            out[:, n] = Y[:, n] + s
            return out
        Z = np.concatenate([Y, np.ones((Y.shape[0], 1), dtype=Y.dtype)], axis=1)
        term = Z
        out = Z.copy()
        for k in range(1, self.TERMS):
            term = (term @ self.MT) * (s / k)[:, None]
            out += term
        return out[:, :-1]


class RungeKuttaFlow:
    """Adaptive DOP853 with per-row error control on the augmented state."""

    def __init__(self, field, rtol: float, atol: float, max_h: float = np.inf):
        self.field = field
        self.rtol = rtol
        self.atol = atol
        self.max_h = max_h

    def _stages(self, Y, h):
        K = np.empty((_STAGES + 1,) + Y.shape, dtype=Y.dtype)
        K[0] = self.field(Y)
        hc = h[:, None]
        for s in range(1, _STAGES):
            dy = np.tensordot(_A[s, :s], K[:s], axes=(0, 0))
            K[s] = self.field(Y + hc * dy)
        Y1 = Y + hc * np.tensordot(_B, K[:_STAGES], axes=(0, 0))
        K[_STAGES] = self.field(Y1)
        return Y1, K

    def first_step(self, Y: np.ndarray, h_max: np.ndarray) -> np.ndarray:
        """Hairer's initial step estimate, per row."""
        F = self.field(Y)
        scale = self.atol + np.abs(Y) * self.rtol
        d0 = np.sqrt(np.mean((Y / scale) ** 2, axis=1))
        d1 = np.sqrt(np.mean((F / scale) ** 2, axis=1))
        h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / np.maximum(d1, 1e-300))
        h0 = np.minimum(h0, h_max)
        Y1 = Y + h0[:, None] * F
        d2 = np.sqrt(np.mean(((self.field(Y1) - F) / scale) ** 2, axis=1)) / np.maximum(h0, 1e-300)
        big = np.maximum(d1, d2)
        h1 = np.where(big <= 1e-15, np.maximum(1e-6, h0 * 1e-3), (0.01 / np.maximum(big, 1e-300)) ** (1 / 8))
        return np.minimum(np.minimum(100 * h0, h1), np.minimum(h_max, self.max_h))

    def _error(self, Y, Y1, K, h):
        scale = self.atol + np.maximum(np.abs(Y), np.abs(Y1)) * self.rtol
        e5 = np.tensordot(_E5, K, axes=(0, 0)) / scale
        e3 = np.tensordot(_E3, K, axes=(0, 0)) / scale
        n5 = np.sum(e5 * e5, axis=1)
        n3 = np.sum(e3 * e3, axis=1)
        denom = n5 + 0.01 * n3
        w = Y.shape[1]
        with np.errstate(invalid="ignore", divide="ignore"):
            err = np.where(denom > 0, np.abs(h) * n5 / np.sqrt(denom * w), 0.0)
        return err

    def step(self, Y, h_try, h_max):
        """One accepted step per row: returns (Y1, h_used, h_next)."""
        B = Y.shape[0]
        Y1 = np.empty_like(Y)
        h_used = np.empty(B)
        h_next = np.empty(B)
        todo = np.arange(B)
        h = np.minimum(np.minimum(h_try, h_max), self.max_h)
        for _ in range(60):
            Yt, Kt = self._stages(Y[todo], h[todo])
            err = self._error(Y[todo], Yt, Kt, h[todo])
            bad = ~np.isfinite(err)
            ok = (err <= 1.0) | bad  # a NaN step is "accepted": the simulator reports it
            with np.errstate(divide="ignore", over="ignore"):
                factor = np.where(err == 0, MAX_FACTOR, SAFETY * np.power(np.where(err > 0, err, 1.0), _ERR_EXP))
            idx = todo[ok]
            Y1[idx] = Yt[ok]
            h_used[idx] = h[idx]
            h_next[idx] = h[idx] * np.clip(factor[ok], MIN_FACTOR, MAX_FACTOR)
            rej = todo[~ok]
            h[rej] = h[rej] * np.clip(factor[~ok], MIN_FACTOR, 1.0)
            todo = rej
            if todo.size == 0:
                break
        if todo.size:  # the step size collapsed: take what we have, flagged by a NaN row
            Y1[todo] = np.nan
            h_used[todo] = h[todo]
            h_next[todo] = h[todo]
        return Y1, h_used, h_next

    def advance(self, Y: np.ndarray, s: np.ndarray) -> np.ndarray:
        """A single step of length s per row (s within the last accepted step)."""
        return self._stages(Y, s)[0]
