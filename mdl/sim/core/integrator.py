"""The integrator: one mode from each row of a batch of states, compiled once per installation.

This package's compiled modules are the one implementation of the event semantics
(docs/semantics.md): the entry rule with its right limit on the surface (events.py),
trial steps and their faults (here), cuts at jumps of the running cost (breaks.py), the
interior-peak search, event location and the polish of the event state (events.py), and
every chi-infinity cause (here), with every constant in constants.py.  It is numba code
with no model in it: a model's field, level and break functions are machine code compiled
from its tapes (compile/native.py) and called through their addresses (model_calls.py), and
its numbers reach them as arrays.  So it is compiled once, kept as an object file (objects.py),
and serves every model and every edit of one.

Each row runs on its own (``run_row``), so a batch's results do not depend on how it is
split; batches.run_batch runs chunks of rows on several threads (threads.py).  Rows are
independent and the arithmetic is fixed, so results are the same to the last bit
whatever the batch.
"""

from __future__ import annotations

import math

from .model_calls import breaks, field, inline, jit, level, variable
from .dop853 import RK_STAGES, dense_build, rk_error, rk_stages
from .breaks import cut_at_breaks, set_lock
from .constants import (BREAK_TOL, DEADLINE, DIVERGED, H_FLOOR, I_COST, I_EDGE, I_N, I_NLOCK, I_W,
                        INTERRUPT, MAX_FACTOR, MAX_STALLS, MAX_STEPS, MAX_TRIES, MIN_FACTOR, NAN, R_ATOL,
                        R_DIVERGENCE, R_EVENT_TOL, R_H_AFFINE, R_MAX_STEP, R_RTOL, R_T, SAFETY, SINGULAR, STEP_LIMIT,
                        STIFF, STIFF_HLAMB, STIFF_MIN_STEPS, STIFF_RUN, TIME_LIMIT, TIME_LIMIT_SLACK)
from .events import entry_inside, hermite_peak, level_at, locate, peak_search, polish
from .rows import abandon, entry_fault, no_op, record
from .within_step import affine_advance, affine_step, seg_at


@jit
def _first_step(md, y, w, T, rtol, atol, f, tmp, ys):
    # Hairer's initial step estimate for DOP853.
    scale_d0 = 0.0
    scale_d1 = 0.0
    field(md, y, f)
    for j in range(w):
        sc = atol + abs(y[j]) * rtol
        scale_d0 += (y[j] / sc) ** 2
        scale_d1 += (f[j] / sc) ** 2
    d0 = math.sqrt(scale_d0 / w)
    d1 = math.sqrt(scale_d1 / w)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, T)
    for j in range(w):
        tmp[j] = y[j] + h0 * f[j]
    field(md, tmp, ys)
    d2 = 0.0
    for j in range(w):
        sc = atol + abs(y[j]) * rtol
        d2 += ((ys[j] - f[j]) / sc) ** 2
    d2 = math.sqrt(d2 / w) / max(h0, 1e-300)
    big = max(d1, d2)
    h1 = max(1e-6, h0 * 1e-3) if big <= 1e-15 else (0.01 / max(big, 1e-300)) ** (1.0 / 8.0)
    return min(min(100 * h0, h1), T)


@jit
def _record_inside(recording, step, upto, out):
    # per_step states evenly inside [0, upto] of the step just taken (for plots).
    rec, count, per_step = recording
    w = step[4]
    for q in range(1, per_step + 1):
        seg_at(step, upto * q / (per_step + 1.0), out)
        record(rec, count, out, w)


@jit
def _inside_step(md, step, rk, spk, h, ends, tol_t, probe, dense_ok, dop):
    # A crossing that enters and leaves within the step: the interior peak of the margin
    # (``spk``, the Hermite peak, > 0 when there is one), then for a kinked margin the
    # bracketed search.  Returns (a time inside the step where the interrupt holds or -1,
    # whether the dense output is built).  Called only when either may find one: a call
    # with this many arrays costs their reference counts, and most steps need neither.
    # ``dop``: None for the exact flow (see run_row).
    _affine, y, h_step, _n, w, _MT, _work, _eig, Fd = step
    Ks, y1, tmp = rk
    ys, f, res = probe
    if spk > 0.0:
        if dop is not None and not dense_ok:
            dense_build(md, y, y1, h_step, Ks, w, Fd, tmp)
            dense_ok = True
        seg_at(step, spk, ys)
        _mp, _dp, hp = level_at(md, ys, f, res)
        if hp:
            return spk, dense_ok
    if ends[2] > 0.0 and ends[3] < 0.0:
        if dop is not None and not dense_ok:
            dense_build(md, y, y1, h_step, Ks, w, Fd, tmp)
            dense_ok = True
        return peak_search(md, step, h, ends, tol_t, probe), dense_ok
    return -1.0, dense_ok


@inline
def _event(md, step, rk, at, ends, tol_t, cost_col, probe, yr, outs, recording, dop):
    # The interrupt holds at ``right`` inside the step of length h (``at`` is (right, h)):
    # locate the crossing, take the state there (polished for Runge-Kutta), and end the
    # row: its end state into outs[0], [tau, running cost, INTERRUPT, L_f g] into outs[1].
    # ``dop``: None for the exact flow (see run_row).
    _affine, y, _h_step, n, w, _MT, _work, _eig, _Fd = step
    ys, f, res = probe
    res_x, out = outs
    right, h = at
    hi, rate, fresh = locate(md, step, right, h, ends[0], ends[1], tol_t, probe)
    if recording[0].shape[0] > 0:
        _record_inside(recording, step, hi, yr)
    if not fresh:  # else ys is the state at hi already, and rate L_f g there
        seg_at(step, hi, ys)
    ye = ys
    if dop is None:
        if not fresh:
            _me, rate, _he = level_at(md, ys, f, res)
    else:
        ye, rate = polish(md, y, hi, h, tol_t, w, rk, yr, probe)
    for i in range(n):
        res_x[i] = ye[i]
    out[0] = ye[n]
    out[1] = ye[cost_col] if cost_col >= 0 else 0.0
    out[2] = INTERRUPT
    out[3] = rate
    if recording[0].shape[0] > 0:
        record(recording[0], recording[1], ye, w)


@inline
def _trial_step(md, y, h, floor, rtol, atol, rk, w, k0_valid):
    # One accepted DOP853 step from y, tried first with h.  A trial that is not finite is
    # rejected like an inaccurate one and the step shrinks, so the solution is followed to
    # the edge of the field's domain (NAN); a step below ``floor`` (the rounding level of
    # t) with finite values is a singularity (SINGULAR).  ``k0_valid``: Ks[0] holds
    # field(y) already.  Returns (the step taken, the next step's first try, -1), or with
    # no step accepted (the last step tried, it again, NAN or SINGULAR).
    Ks, y1, tmp = rk
    fault = SINGULAR
    saw_nan = False
    for _try in range(MAX_TRIES):
        rk_stages(md, y, h, Ks, w, y1, tmp, k0_valid)
        k0_valid = True  # a retry starts from the same y
        field_ok = True
        for j in range(w):
            if not math.isfinite(Ks[0, j]):
                field_ok = False
        if not field_ok:  # the field is not finite at y: no step helps
            fault = NAN
            break
        err = rk_error(y, y1, Ks, h, rtol, atol, w)
        trial_ok = math.isfinite(err)
        for j in range(w):
            if not math.isfinite(y1[j]):
                trial_ok = False
        if trial_ok and err <= 1.0:
            fac = MAX_FACTOR if err == 0.0 else min(MAX_FACTOR, max(MIN_FACTOR, SAFETY * err ** (-1.0 / 8.0)))
            return h, h * fac, -1
        if not trial_ok:
            saw_nan = True
        h = h * (min(1.0, max(MIN_FACTOR, SAFETY * err ** (-1.0 / 8.0))) if trial_ok else MIN_FACTOR)
        if h < floor:
            break
    return h, h, NAN if fault == NAN or saw_nan else SINGULAR


@inline
def _stiff(rk, h, w):
    # Hairer's stiffness estimate of the step just accepted: |h lambda| from its last
    # stage (tmp, at t + h) against its end y1, above STIFF_HLAMB.
    Ks, y1, tmp = rk
    num = 0.0
    den = 0.0
    for j in range(w):
        num += (Ks[RK_STAGES, j] - Ks[RK_STAGES - 1, j]) ** 2
        den += (y1[j] - tmp[j]) ** 2
    return den > 0.0 and h * math.sqrt(num / den) > STIFF_HLAMB


# Inlined into its one caller, as are the parts that run once a row (the entry rule, the
# event and its location) and the trial step: a call passes each array as seven arguments
# and counts its references, which cost more than the arithmetic of a short affine row
# (0.70 -> 0.40 us).  The arrays travel in tuples, which cost nothing inlined: ``mode``
# (md, ints, reals, E, MT, eig) as run_mode.parameters gives it, ``step`` (the step just
# taken, as within_step.seg_at reads it), ``rk`` (the Runge-Kutta step: stages, end,
# scratch), ``probe`` (a state looked at inside the step, its field, its level).
# One function: the integration loop of one mode, step by step; its parts (trial steps,
# breaks, interior peaks, the event) are functions, the loop keeps the state between them.
@inline
def run_row(mode, Y0, r, out_x, out_res, stop, recording, scratch, dop):
    """Run the mode from row r of Y0 (the augmented start state) until its interrupt.

    Writes the end state to out_x[r] and [tau, running cost, cause, L_f g] to out_res[r].
    ``stop[0]`` set by another thread ends the row in DEADLINE at its next step.  With a
    non-empty ``rec`` (K, w) of ``recording`` (rec, rec_n, per_step), the states along the
    run are recorded (the start, then ``per_step`` points inside each step and its end,
    then the event), their count in rec_n[0] (which may exceed K: then only the first K
    are kept).  ``scratch`` holds the buffers of the calling chunk: allocating per row
    costs more than a short run.  ``dop`` is None for an affine mode (the exact flow), else
    the mode runs on DOP853: numba drops the code of the branches on a None argument before
    it types them (and on nothing else), so each entry point compiles one kind's code.
    """
    md, ints, reals, E, MT, eig = mode
    rec, rec_n, _per_step = recording
    n, w, cost_col, nlock = ints[I_N], ints[I_W], ints[I_COST], ints[I_NLOCK]
    affine, edge = dop is None, ints[I_EDGE] != 0
    max_step, T, rtol, atol = reals[R_MAX_STEP], reals[R_T], reals[R_RTOL], reals[R_ATOL]
    event_tol, divergence, h_aff = reals[R_EVENT_TOL], reals[R_DIVERGENCE], reals[R_H_AFFINE]
    Fd, Ks, work, vec, bits, res = scratch
    recording_on = rec.shape[0] > 0
    res_x = out_x[r]
    out = out_res[r]
    f, tmp, y, y1, ys, yr = vec[0], vec[1], vec[2], vec[3], vec[4], vec[5]
    rk = (Ks, y1, tmp)
    probe = (ys, f, res)
    locks = (w - nlock, nlock, bits)
    for j in range(w):
        y[j] = Y0[r, j]
    if nlock > 0:  # each condition of the running cost locked to its branch at the start
        breaks(md, y, bits)
        set_lock(y, w - nlock, nlock, bits)
    if recording_on:
        record(rec, rec_n, y, w)
    # -- entry: chi-infinity first (not finite, beyond the bound), then level semantics with
    # the right-limit rule on the surface
    fault = entry_fault(y, n, divergence)
    if fault >= 0:
        abandon(res_x, out, y, n, fault)
        return
    inside = entry_inside(md, y, n, w, event_tol, f, tmp, res)
    armed = not inside if edge else True
    if inside and not edge:
        no_op(res_x, out, y, n)
        return
    # -- stepping
    if dop is None:
        h_try = min(h_aff, T)
    else:
        h_try = _first_step(md, y, w, T, rtol, atol, f, tmp, ys)
    m0, d0v, _h0 = level_at(md, y, f, res)
    stiff_run = 0
    stalls = 0  # cuts at a running cost's break in a row that made no progress
    k0_valid = variable(False)  # Ks[0] holds field(y): the last stage of the step before (first same as last)
    for _step in range(MAX_STEPS):
        if stop[0] != 0:
            abandon(res_x, out, y, n, variable(DEADLINE))
            return
        t = y[n]
        cut = False
        dense_ok = False  # the dense output of this step, built when first needed
        if dop is None:
            h = min(h_aff, T - t)
            h_step = h
            if h >= h_aff:
                affine_step(y, E, w, y1)
            else:
                affine_advance(y, h, MT, w, y1, work)
        else:
            h, h_try, fault = _trial_step(md, y, min(h_try, T - t, max_step), H_FLOOR * max(1.0, abs(t)), rtol, atol,
                                          rk, w, k0_valid)
            if fault >= 0:
                abandon(res_x, out, y, n, fault)
                return
            h_step = h  # the step the dense output interpolates, even when cut below
            stiff_run = stiff_run + 1 if _stiff(rk, h, w) else 0
            if nlock > 0:
                h, dense_ok = cut_at_breaks(md, y, rk, h, n, w, locks, event_tol, Fd, ys, stalls >= MAX_STALLS)
                cut = h != h_step
                stalls = stalls + 1 if cut and h <= max(event_tol, BREAK_TOL) * (1.0 + t) else 0
            # field(y1), the last stage, is the next step's first unless the step was cut
            # (copied at the end: the dense output still needs this step's first stage).
            k0_valid = not cut
        for j in range(w):
            if not math.isfinite(y1[j]):
                abandon(res_x, out, y, n, variable(NAN))
                return
        if affine or cut:
            m1, d1v, hold1 = level_at(md, y1, f, res)
        else:
            m1, d1v, hold1 = level(md, y1, Ks[RK_STAGES], res)  # field(y1) is at hand
        step = (affine, y, h_step, n, w, MT, work, eig, Fd)
        hit = armed and hold1
        right = h
        if armed and not hold1:
            spk = hermite_peak(m0, m1, d0v, d1v, h)
            if spk > 0.0 or (d0v > 0.0 and d1v < 0.0):
                spk, dense_ok = _inside_step(md, step, rk, spk, h, (m0, m1, d0v, d1v), event_tol * (1.0 + t), probe,
                                             dense_ok, dop)
                if spk > 0.0:
                    hit = True
                    right = spk
        if hit:
            if dop is not None and not dense_ok:
                dense_build(md, y, y1, h_step, Ks, w, Fd, tmp)
            _event(md, step, rk, (right, h), (m0, m1), event_tol * (1.0 + t), cost_col, probe, yr, (res_x, out),
                   recording, dop)
            return
        if recording_on:
            if dop is not None and not dense_ok:
                dense_build(md, y, y1, h_step, Ks, w, Fd, tmp)
            _record_inside(recording, step, h, yr)
            record(rec, rec_n, y1, w)
        big = 0.0
        for i in range(n):
            big = max(big, abs(y1[i]))
        if big > divergence:
            abandon(res_x, out, y1, n, variable(DIVERGED))
            return
        if y1[n] >= T * (1 - TIME_LIMIT_SLACK):
            abandon(res_x, out, y1, n, variable(TIME_LIMIT))
            return
        if stiff_run >= STIFF_RUN and _step >= STIFF_MIN_STEPS:
            abandon(res_x, out, y1, n, variable(STIFF))
            return
        if edge and not hold1:
            armed = True
        if k0_valid and not affine:
            for j in range(w):
                Ks[0, j] = Ks[RK_STAGES, j]
        for j in range(w):
            y[j] = y1[j]
        m0 = m1
        d0v = d1v
    abandon(res_x, out, y, n, variable(STEP_LIMIT))
