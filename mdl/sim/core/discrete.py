"""Discrete modes on the compiled core: x+ = delta(x, kappa(x)), step by step, until the interrupt.

The rules (README, Semantics; the numpy stepping that this replaced, to the bit): from the
augmented row y = [x, steps, distance clocks, cost] one step computes the row it lands on
and whether the interrupt holds there, in one call of the model's machine code (the mode's
field-and-level function, compile/tape_step.py).  At entry: a start that is not finite or
beyond the divergence bound ends in chi-infinity (rows.entry_fault); then an interrupt that
holds is a no-op (level semantics) or must first fail (edge).  Each step: a state that is
not finite ends the mode in NAN at the state the step began from (the steps counting the
failed one); the interrupt holding there ends it by INTERRUPT; else a state beyond the
bound ends it in DIVERGED where it landed.  After the limit of steps (simulate.time_limit,
at most MAX_STEPS) it ends in TIME_LIMIT (or STEP_LIMIT).  The stop flag (--time-limit,
Ctrl-C) is looked at every BUDGET_STEPS steps: DEADLINE.
"""

from __future__ import annotations

import math

from .constants import (BUDGET_STEPS, DEADLINE, DIVERGED, I_COST, I_EDGE, I_LIMIT_CAUSE, I_N, I_STEPS, I_W, INTERRUPT,
                        NAN, R_DIVERGENCE)
from .model_calls import field_level, inline, level, variable
from .rows import abandon, entry_fault, no_op, record


# One function: the stepping loop of one discrete mode; the loop keeps the state between steps.
@inline
def run_discrete_row(mode, Y0, r, out_x, out_res, stop, recording, scratch):
    """Run the discrete mode from row r of Y0 until its interrupt: the end state into
    out_x[r], [steps, running cost, cause, NaN] into out_res[r] (as integrator.run_row;
    with a non-empty ``rec`` of ``recording`` the row at entry and after every step)."""
    md, ints, reals, _E, _MT, _eig = mode
    rec, rec_n, _per_step = recording
    n, w, cost_col, edge = ints[I_N], ints[I_W], ints[I_COST], ints[I_EDGE] != 0
    limit, limit_cause, divergence = ints[I_STEPS], ints[I_LIMIT_CAUSE], reals[R_DIVERGENCE]
    vec, res = scratch[3], scratch[5]
    y, y1 = vec[2], vec[3]
    res_x = out_x[r]
    out = out_res[r]
    recording_on = rec.shape[0] > 0
    for j in range(w):
        y[j] = Y0[r, j]
    if recording_on:
        record(rec, rec_n, y, w)
    fault = entry_fault(y, n, divergence)
    if fault >= 0:
        abandon(res_x, out, y, n, fault)
        return
    _m, _dm, holds = level(md, y, y, res)
    if holds and not edge:
        no_op(res_x, out, y, n)
        return
    armed = not holds
    for step in range(limit):
        if step % BUDGET_STEPS == 0 and stop[0] != 0:
            abandon(res_x, out, y, n, variable(DEADLINE))
            return
        _m, _dm, hold = field_level(md, y, y1, res)
        if recording_on:
            record(rec, rec_n, y1, w)
        finite = True
        big = 0.0
        for i in range(n):
            if not math.isfinite(y1[i]):
                finite = False
            big = max(big, abs(y1[i]))
        if not finite:  # where the step began, the steps counting the one that failed
            abandon(res_x, out, y, n, variable(NAN))
            out[0] = y1[n]
            return
        if hold and (armed or not edge):
            for i in range(n):
                res_x[i] = y1[i]
            out[0] = y1[n]
            out[1] = y1[cost_col] if cost_col >= 0 else 0.0
            out[2] = INTERRUPT
            return
        if big > divergence:
            abandon(res_x, out, y1, n, variable(DIVERGED))
            return
        armed = armed or not hold
        for j in range(w):
            y[j] = y1[j]
    abandon(res_x, out, y, n, limit_cause)
