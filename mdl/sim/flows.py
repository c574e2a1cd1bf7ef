"""Flows inside one step: the exact affine flow and DOP853's dense output (compiled core)."""

from __future__ import annotations

import numpy as np

from ._calls import inline, jit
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


@jit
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
def seg_at(affine, y, s, h_step, n, MT, w, out, work, eig, Fd):
    # The state at s inside the step just taken from y: the exact affine flow, or the
    # dense output of the Runge-Kutta step (built by dense_build).
    if affine:
        lam, VT, VinvT, xstar = eig
        if lam.size:
            eigen_advance(y, s, lam, VT, VinvT, xstar, w - 1, out)
        else:
            affine_advance(y, s, MT, w, out, work)
    else:
        dense_eval(y, s, h_step, Fd, w, n, out)
