"""Flows inside one step: the exact affine flow and DOP853's dense output (compiled core)."""

from __future__ import annotations

import math

import numpy as np

from .model_calls import inline, jit
from .constants import TAYLOR_TERMS


@jit
def affine_advance(y, s, MT, w, out, work):
    # e^{Ms} [y; 1] by its Taylor series: ||M s|| <= 1/2 keeps TAYLOR_TERMS exact.  ``work``
    # (3, w + 1) is scratch space: allocating per call would dominate the run time.
    z = work[0]
    t = work[1]
    acc = work[2]
    for i in range(w):
        z[i] = y[i]
        acc[i] = y[i]
    z[w] = 1.0
    acc[w] = 1.0
    for kk in range(1, TAYLOR_TERMS):
        for j in range(w + 1):
            v = 0.0
            for i in range(w + 1):
                v += z[i] * MT[i, j]
            t[j] = v * s / kk
        for j in range(w + 1):
            z[j] = t[j]
            acc[j] += t[j]
    for i in range(w):
        out[i] = acc[i]


@jit
def eigen_advance(y, s, lam, VT, VinvT, xstar, n, out):
    # x(s) = V e^{lam s} V^-1 (x - x*) + x*, t(s) = t + s (see affine.AffineFlow).
    for j in range(n):
        acc = 0.0
        for q in range(n):
            c = 0.0j
            for i in range(n):
                c += (y[i] - xstar[i]) * VinvT[i, q]
            acc += (c * np.exp(lam[q] * s) * VT[q, j]).real
        out[j] = acc + xstar[j]
    out[n] = y[n] + s


@inline
def eigen_advance_real(y, s, lam, VT, VinvT, P, n, out):
    # eigen_advance in real arithmetic, for a real decomposition (eigen_pack): the same
    # bits.  With every imaginary part 0 and every value finite, the real parts of the
    # complex products and sums are these real ones, but for the sign of a zero, and the
    # sums start at +0, which a zero of either sign leaves +0: (a + 0i)(b + 0i) has the real
    # part ab - 0*0, and numba's exp(x + 0i) is (e^x cos 0, e^x sin 0) = (e^x, 0).  A value
    # that is not finite (e^x overflowing, an infinite x - x*) makes every output not
    # finite, where the complex arithmetic may differ (inf * 0i is nan): that call is
    # done again by eigen_advance.
    for j in range(n):
        out[j] = 0.0
    for q in range(n):
        c = 0.0
        for i in range(n):
            c += (y[i] - P[i, 0]) * P[i, 2 + q]
        ce = c * math.exp(P[q, 1] * s)
        for j in range(n):
            out[j] += ce * P[q, 2 + n + j]
    ok = True
    for j in range(n):
        out[j] += P[j, 0]
        ok = ok and math.isfinite(out[j])
    if not ok:
        eigen_advance(y, s, lam, VT, VinvT, P[:, 0], n, out)
    out[n] = y[n] + s


@inline
def affine_step(y, E, w, out):
    for j in range(w):
        v = E[j, w]
        for i in range(w):
            v += E[j, i] * y[i]
        out[j] = v


@jit
def dense_eval(y, s, h, Fd, w, n, out):
    # The state at s in [0, h] of the step from y, from DOP853's dense output.
    x = s / h if h > 0.0 else 0.0
    top = Fd.shape[0] - 1
    for j in range(w):
        v = 0.0
        for i in range(top, -1, -1):  # Horner in x and 1 - x, alternately
            v += Fd[i, j]
            if (top - i) % 2 == 0:
                v *= x
            else:
                v *= 1.0 - x
        out[j] = y[j] + v
    out[n] = y[n] + s


@inline
def seg_at(step, s, out):
    # The state at s inside the step just taken: the exact affine flow, or the dense
    # output of the Runge-Kutta step (built by dense_build).  ``step`` is the step as the
    # core keeps it (integrator.run_row): (affine, y its start, h_step its length, n, w,
    # MT, work, eig, Fd).
    affine, y, h_step, n, w, MT, work, eig, Fd = step
    if affine:
        lam, VT, VinvT, P = eig
        if P.shape[1] > 1:
            eigen_advance_real(y, s, lam, VT, VinvT, P, w - 1, out)
        elif lam.size:
            eigen_advance(y, s, lam, VT, VinvT, P[:, 0], w - 1, out)
        else:
            affine_advance(y, s, MT, w, out, work)
    else:
        dense_eval(y, s, h_step, Fd, w, n, out)
