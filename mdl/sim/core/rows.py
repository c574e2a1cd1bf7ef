"""What a row of a batch writes, for every kind of mode: its end in chi-infinity, its records.

A row's results are its end state (out_x[r]) and [tau, cost, cause, L_f g] (out_res[r]);
the integrator (continuous modes) and discrete.py (discrete ones) end a row here when it
does not end by its interrupt, and record the states along a run for plots.  The entry
check is here too, before any entry rule is judged, for both kinds: a start that is not
finite ends in NAN, one beyond ``simulate.divergence`` in DIVERGED, where it stands.
"""

from __future__ import annotations

import math

import numpy as np

from .constants import DIVERGED, NAN, NOOP
from .model_calls import jit


@jit
def abandon(res_x, out, y, n, cause):
    """chi-infinity: where the mode was abandoned (y), its time (y[n]) and an infinite cost."""
    for i in range(n):
        res_x[i] = y[i]
    out[0] = y[n]
    out[1] = np.inf
    out[2] = cause


@jit
def no_op(res_x, out, y, n):
    """The interrupt holds at entry (level semantics): the mode ends where it starts, at
    once, at no cost."""
    for i in range(n):
        res_x[i] = y[i]
    out[0] = 0.0
    out[1] = 0.0
    out[2] = NOOP


@jit
def entry_fault(y, n, divergence):
    """NAN where the state y[0:n] is not finite, DIVERGED where it lies beyond the
    divergence bound, else -1: decided before the entry rule, which an overflowed level
    function (a state of 1e200 squared) would decide at random."""
    big = 0.0
    for i in range(n):
        if not math.isfinite(y[i]):
            return NAN
        big = max(big, abs(y[i]))
    return DIVERGED if big > divergence else -1


@jit
def record(rec, count, y, w):
    """Row ``count[0]`` of ``rec`` = y[0:w] while there is room; the count goes on."""
    k = count[0]
    if k < rec.shape[0]:
        for j in range(w):
            rec[k, j] = y[j]
    count[0] = k + 1
