"""Batched flows of one mode: the exact affine flow and an adaptive Runge-Kutta (DOP853).

Both advance many augmented states at once with per-row step sizes, and both give the
flow at any time inside the step just taken (``step(..., segment=True)`` returns a segment
whose ``at`` the simulator uses to locate events): for the affine flow exactly (matrix
exponential, Taylor series on a short interval), for Runge-Kutta by DOP853's dense output,
the 7th-order interpolant of the step from its stages and three more field evaluations,
built only for the rows that need it; evaluating it costs no field evaluation.  The dense
output is accurate to about rtol, a step of the method far better, so the state at an
event is then taken by a fresh step from the step start (``fresh_step``, see
simulator._polish); ``advance`` does the same for plots.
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
# The dense output: three extra stages (their rows of the extended tableau; the field is
# autonomous, so C_EXTRA is not needed) and the coefficients D of its interpolant.
_A_EXTRA = np.asarray(_DOP.A_EXTRA, dtype=float)
_D = np.asarray(_DOP.D, dtype=float)
_STAGES_EXT = _A_EXTRA.shape[1]  # 16
_ERR_EXP = -1.0 / (_DOP.error_estimator_order + 1)
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0
assert _DOP.C[_STAGES - 1] == 1.0  # the last stage sits at t + h: the stiffness test needs it
# Why a row could take no step (RungeKuttaFlow.fault): the field is NaN there or just
# ahead, or the step fell below the rounding level of the state (a singularity).
STEP_OK, STEP_NAN, STEP_SINGULAR = 0, 1, 2
H_FLOOR = 64 * np.finfo(float).eps  # relative to max(1, |t|): below this a step moves no clock
MAX_TRIES = 100  # 0.2^100 reaches any floor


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

    def step(self, Y, h_try, h_max, F0=None, segment=False):
        """One step per row: returns (Y1, h_used, h_next), and with ``segment`` the flow
        inside the step (an ``AffineSegment``).  ``F0`` is unused (see RungeKuttaFlow)."""
        h = np.minimum(self.h, h_max)
        full = h >= self.h
        Z = np.concatenate([Y, np.ones((Y.shape[0], 1))], axis=1)
        Y1 = np.empty_like(Y)
        if full.all():
            Y1[:] = (Z @ self.E.T)[:, :-1]
        else:
            Y1[full] = (Z[full] @ self.E.T)[:, :-1]
            Y1[~full] = self.advance(Y[~full], h[~full])
        if segment:
            return Y1, h, np.full_like(h, self.h), AffineSegment(self, Y)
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

    def __init__(self, field, rtol: float, atol: float, max_h: float = np.inf, t_col: int | None = None):
        self.field = field
        self.rtol = rtol
        self.atol = atol
        self.max_h = max_h
        self.t_col = t_col  # the time column: the step floor, and t + s exactly in the dense output

    def _stages(self, Y, h, F0=None):
        K = np.empty((_STAGES + 1,) + Y.shape, dtype=Y.dtype)
        K[0] = self.field(Y) if F0 is None else F0
        hc = h[:, None]
        for s in range(1, _STAGES):
            dy = np.tensordot(_A[s, :s], K[:s], axes=(0, 0))
            Ys = Y + hc * dy
            K[s] = self.field(Ys)
        self._last_stage = Ys  # the last stage's point, at t + h (c = 1): for the stiffness test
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

    def step(self, Y, h_try, h_max, F0=None, segment=False):
        """One accepted step per row: returns (Y1, h_used, h_next), and with ``segment``
        its dense output (a ``DenseSegment``).  ``F0``, when given, is field(Y) (the last
        stage of the previous step: first same as last).

        A trial step whose stages are not finite is rejected like an inaccurate one, and
        the step shrinks: the solution is followed up to the edge of the field's domain
        rather than abandoned a whole step before it.  Per row, ``self.fault`` then says
        why no step could be taken (``STEP_NAN``: the field is NaN at the row, or a
        trial of the step was not finite, the edge of its domain; ``STEP_SINGULAR``:
        the step fell to the rounding level of t with finite values, a singularity) and ``self.hlamb`` is Hairer's stiffness estimate
        |h lambda| of the accepted step (DOP853 is stable to about 6.1).
        """
        B = Y.shape[0]
        Y1 = np.empty_like(Y)
        h_used = np.empty(B)
        h_next = np.empty(B)
        K = np.empty((_STAGES + 1,) + Y.shape, dtype=Y.dtype) if segment else None
        self.fault = np.zeros(B, dtype=np.int8)
        self.hlamb = np.zeros(B)
        todo = np.arange(B)
        h = np.minimum(np.minimum(h_try, h_max), self.max_h)
        # Below the floor a step does not move the time any more.
        t = Y[:, self.t_col] if self.t_col is not None else np.zeros(B)
        floor = H_FLOOR * np.maximum(1.0, np.abs(t))
        saw_nan = np.zeros(B, dtype=bool)  # a trial of this step was not finite: a domain edge
        for _ in range(MAX_TRIES):
            Yt, Kt = self._stages(Y[todo], h[todo], None if F0 is None else F0[todo])
            if F0 is None:  # every row is in the first pass; retries start from the same states
                F0 = Kt[0]
            with np.errstate(all="ignore"):
                err = self._error(Y[todo], Yt, Kt, h[todo])
            finite = np.isfinite(err) & np.all(np.isfinite(Yt), axis=1)
            ok = finite & (err <= 1.0)
            with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
                factor = np.where(err == 0, MAX_FACTOR, SAFETY * np.power(np.where(err > 0, err, 1.0), _ERR_EXP))
            factor = np.where(finite, factor, MIN_FACTOR)
            idx = todo[ok]
            Y1[idx] = Yt[ok]
            if K is not None:
                K[:, idx] = Kt[:, ok]
            h_used[idx] = h[idx]
            h_next[idx] = h[idx] * np.clip(factor[ok], MIN_FACTOR, MAX_FACTOR)
            if ok.any():
                with np.errstate(all="ignore"):
                    num = np.sum((Kt[_STAGES][ok] - Kt[_STAGES - 1][ok]) ** 2, axis=1)
                    den = np.sum((Yt[ok] - self._last_stage[ok]) ** 2, axis=1)
                    self.hlamb[idx] = np.where(den > 0, h[idx] * np.sqrt(num / np.where(den > 0, den, 1.0)), 0.0)
            rej = todo[~ok]
            saw_nan[todo[~finite]] = True
            h[rej] = h[rej] * np.clip(factor[~ok], MIN_FACTOR, 1.0)
            # No step is possible from a state where the field itself is not finite, nor
            # once the step is below the rounding level of the state.
            dead = ~np.all(np.isfinite(Kt[0][~ok]), axis=1) | (h[rej] < floor[rej])
            if dead.any():
                gone = rej[dead]
                nan_like = ~np.all(np.isfinite(Kt[0][~ok][dead]), axis=1) | saw_nan[gone]
                self.fault[gone] = np.where(nan_like, STEP_NAN, STEP_SINGULAR)
                Y1[gone] = np.nan
                h_used[gone] = h[gone]
                h_next[gone] = h[gone]
            todo = rej[~dead]
            if todo.size == 0:
                break
        if todo.size:  # rejected MAX_TRIES times without reaching the floor
            self.fault[todo] = np.where(saw_nan[todo], STEP_NAN, STEP_SINGULAR)
            Y1[todo] = np.nan
            h_used[todo] = h[todo]
            h_next[todo] = h[todo]
        if segment:
            return Y1, h_used, h_next, DenseSegment(self, Y, Y1, h_used, K)
        return Y1, h_used, h_next

    def advance(self, Y: np.ndarray, s: np.ndarray) -> np.ndarray:
        """A single step of length s per row (for plots; events are located on the dense output)."""
        return self._stages(Y, s)[0]

    def fresh_step(self, Y: np.ndarray, s: np.ndarray, F0: np.ndarray) -> np.ndarray:
        """``advance`` with F0 = field(Y) at hand: the end state of an event (simulator._polish)."""
        return self._stages(Y, s, F0)[0]


class AffineSegment:
    """The exact flow inside the step just taken from Y: ``at(rows, s)``, 0 <= s <= h."""

    f0 = f1 = None  # no stages to reuse

    def __init__(self, flow: AffineFlow, Y: np.ndarray):
        self.flow = flow
        self.Y = Y

    def at(self, rows: np.ndarray, s: np.ndarray) -> np.ndarray:
        return self.flow.advance(self.Y[rows], s)


class DenseSegment:
    """DOP853's dense output of the step just taken, per row: Y -> Y1 over h.

    ``at(rows, s)`` is the state at s in [0, h] of each of ``rows``, from the 7th-order
    interpolant of Hairer's DOP853 (as scipy's ``Dop853DenseOutput``): its coefficients
    take three more field evaluations per row, made once, for the rows asked for.  The
    interpolant covers every column of Y (clocks, running cost; lock columns have a zero
    field and stay constant); the time column is t + s exactly.  ``f0``, ``f1`` are the
    field at both ends (the first and last stages).  Keep in step with _dense_build and
    _dense_eval of mdl/_driver.py.
    """

    def __init__(self, flow: RungeKuttaFlow, Y, Y1, h, K):
        self.flow = flow
        self.Y = Y
        self.Y1 = Y1  # the step's own end (before any cut at a break)
        self.h = h.copy()
        self.K = K
        self._F = None
        self._built = np.zeros(Y.shape[0], dtype=bool)

    @property
    def f0(self):
        return self.K[0]

    @property
    def f1(self):
        return self.K[_STAGES]

    def _build(self, rows: np.ndarray) -> None:
        need = rows[~self._built[rows]]
        if need.size == 0:
            return
        need = np.unique(need)
        if self._F is None:
            self._F = np.empty((_D.shape[0] + 3,) + self.Y.shape, dtype=self.Y.dtype)
        Y = self.Y[need]
        h = self.h[need][:, None]
        K = np.empty((_STAGES_EXT,) + Y.shape, dtype=Y.dtype)
        K[: _STAGES + 1] = self.K[:, need]
        for e in range(_A_EXTRA.shape[0]):
            s = _STAGES + 1 + e
            K[s] = self.flow.field(Y + h * np.tensordot(_A_EXTRA[e, :s], K[:s], axes=(0, 0)))
        dY = self.Y1[need] - Y
        F = self._F
        F[0, need] = dY
        F[1, need] = h * K[0] - dY
        F[2, need] = 2 * dY - h * (K[_STAGES] + K[0])
        F[3:, need] = h[None] * np.tensordot(_D, K, axes=(1, 0))
        self._built[need] = True

    def at(self, rows: np.ndarray, s: np.ndarray) -> np.ndarray:
        self._build(rows)
        h = self.h[rows]
        with np.errstate(all="ignore"):
            x = np.where(h > 0, s / h, 0.0)[:, None]
        F = self._F[:, rows]
        y = np.zeros(F.shape[1:], dtype=F.dtype)
        top = F.shape[0] - 1
        for i in range(top, -1, -1):  # Horner in x and 1 - x, alternately
            y += F[i]
            y *= x if (top - i) % 2 == 0 else 1 - x
        out = self.Y[rows] + y
        tc = self.flow.t_col
        if tc is not None:
            out[:, tc] = self.Y[rows, tc] + s
        return out
