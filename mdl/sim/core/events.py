"""Events inside a step: the interior peak of a guard, the crossing, the polished state.

The compiled core's rules for finding the first time an interrupt holds: crossings that
enter and leave within one step are found from the margin's values and rates at both ends
(a cubic Hermite peak, then a bracketed search for kinked margins); the crossing is then
located by safeguarded Newton on the margin, and for Runge-Kutta modes the state there is
taken from a fresh step of the method (``polish``).  Also the entry rule.
"""

from __future__ import annotations

import math

import numpy as np

from .model_calls import field_level, inline, jit, level, variable
from .dop853 import RK_STAGES, rk_stages
from .constants import LOCATE_ITERATIONS, PEAK_ITERATIONS, POLISH_TAYLOR, SURFACE_TOL
from .within_step import seg_at


@inline
def level_at(md, y, f, res):
    # The level function at y with its rate along the field there (the field left in f).
    return field_level(md, y, f, res)


@jit
def finite(v, w):
    for j in range(w):
        if not math.isfinite(v[j]):
            return False
    return True


@jit
def polish(md, y, hi, h, tol_t, w, rk, yr, probe):
    # The event state from a fresh step of DOP853 from y (Ks[0] is field(y)), not the
    # dense output ys at hi: the dense output is accurate to about rtol, a step of the
    # method far better.  A fresh step to hi; if the interrupt holds there and Newton on
    # its margin puts the crossing within tol_t, that is the end.  Else one Newton step,
    # just past the crossing: the state there is the fresh one moved along the field, to
    # first order when the move is below POLISH_TAYLOR of the step (the remainder is then
    # below rounding), else by another fresh step; it ends the mode if the interrupt holds
    # there.  Else the fresh state at hi if it holds; else the dense state, where it does.
    # ``rk``: the step's stages Ks (Ks[0] is field(y)), y1 and tmp as room; ``probe``: ys
    # the dense state at hi, f and res as room.  Returns the state (one of y1, yr, ys) and
    # L_f g there.
    Ks, y1, tmp = rk
    ys, f, res = probe
    ns = RK_STAGES
    rk_stages(md, y, hi, Ks, w, y1, tmp, variable(True))
    fin1 = finite(y1, w)
    m1 = np.nan
    d1 = np.nan
    in1 = False
    if fin1:
        m1, d1, in1 = level(md, y1, Ks[ns], res)
    s1 = hi - m1 / d1 if d1 != 0.0 else np.nan
    if fin1 and in1 and abs(s1 - hi) <= tol_t:
        return y1, d1
    s2 = s1 + 0.5 * tol_t
    if math.isfinite(s2) and d1 > 0.0 and 0.0 < s2 <= h:
        if abs(s2 - hi) <= POLISH_TAYLOR * h:
            for j in range(w):  # first order from y1: the remainder is below rounding
                yr[j] = y1[j] + (s2 - hi) * Ks[ns, j]
        else:
            rk_stages(md, y, s2, Ks, w, yr, tmp, variable(True))
        if finite(yr, w):
            _m2, d2, in2 = level_at(md, yr, f, res)
            if in2:
                return yr, d2
    if fin1 and in1:
        return y1, d1
    _me, rate, _he = level_at(md, ys, f, res)
    return ys, rate


@inline
def hermite_peak(m0, m1, d0, d1, h):
    # The interior maximum of the cubic Hermite interpolant of the margin on [0, h] from
    # its values and rates at both ends (-1: none).  The roots of p'(u) = 3a u^2 + 2b u + c
    # by the cancellation-free formula: a margin quadratic in time (x2^2 < eps on a
    # straight line) has a ~ 1e-17, not 0, and (-b + sqrt(disc)) / (3a) is then noise.
    a = 2 * m0 + h * d0 - 2 * m1 + h * d1
    b = -3 * m0 - 2 * h * d0 + 3 * m1 - h * d1
    c = h * d0
    disc = b * b - 3 * a * c
    best_s = -1.0
    best_v = -np.inf
    if disc < 0:
        return best_s
    q = -(b + (1.0 if b >= 0 else -1.0) * math.sqrt(disc))
    for which in range(2):
        if which == 0:
            if a == 0.0:
                continue
            u = q / (3 * a)
        else:
            if q == 0.0:
                continue
            u = c / q
        if 0.0 < u < 1.0 and 6 * a * u + 2 * b < 0:
            pu = ((a * u + b) * u + c) * u + m0
            if pu > best_v:
                best_v = pu
                best_s = u * h
    return best_s


@jit
def peak_search(md, step, h, ends, tol_t, probe):
    # A kinked margin, such as min(x - 0.999, 1.001 - x) of the narrow band
    # ``x > 0.999 and x < 1.001``, fits no cubic: its Hermite peak lands outside the band.
    # Where the margin rises at the start and falls at the end, bracket its peak by the
    # sign of its rate, probing where the end tangents meet (the kink itself for a
    # piecewise-linear margin), until the tangents bound it below 0 (exact for a concave
    # margin).  ``ends``: (m0, m1, d0, d1), the margin and its rate at both ends of the
    # step (``step``, as seg_at takes it); ``probe``: (ys, f, res), room for a state
    # looked at.  Returns a time inside the step where the interrupt holds, or -1.
    m0, m1, d0, d1 = ends
    ys, f, res = probe
    lo = 0.0
    hi = h
    mlo = m0
    mhi = m1
    dlo = d0
    dhi = d1
    for _it in range(PEAK_ITERATIONS):
        meet = (mhi - mlo + dlo * lo - dhi * hi) / (dlo - dhi)
        if not (mlo + dlo * (meet - lo) >= 0.0 and hi - lo > tol_t):
            return -1.0
        width = hi - lo
        s = meet if math.isfinite(meet) else lo + 0.5 * width
        s = min(max(s, lo + 0.25 * width), hi - 0.25 * width)
        seg_at(step, s, ys)
        ms, ds, ins = level_at(md, ys, f, res)
        if ins:
            return s
        if ds == 0.0 or not (math.isfinite(ms) and math.isfinite(ds)):
            return -1.0
        if ds > 0.0:
            lo = s
            mlo = ms
            dlo = ds
        else:
            hi = s
            mhi = ms
            dhi = ds
    return -1.0


@inline
def locate(md, step, right, h, m0, m1, tol_t, probe):
    # Shrink [0, right] (interrupt false at 0, true at right) to the event time: Newton on
    # the margin with its exact rate, kept inside the bracket; regula falsi when Newton
    # leaves it, and bisection whenever the bracket failed to halve twice, so step-function
    # guards (grid cells) converge too.  The interrupt itself, not the margin's sign,
    # decides which end moves, so the result always satisfies it.  Returns (the time,
    # L_f g there, whether ys holds the state there): the last state looked at is often
    # the end, which then need not be computed again.  ``step`` as seg_at takes it,
    # ``probe`` (ys, f, res) the room for a state looked at.
    ys, f, res = probe
    lo = 0.0
    hi = right
    m_lo = m0
    d_hi = np.nan
    fresh = right < h
    if fresh:
        seg_at(step, hi, ys)
        m_hi, d_hi, _hh = level_at(md, ys, f, res)
    else:
        m_hi = m1
    newton = np.nan
    stale = 0
    for _it in range(LOCATE_ITERATIONS):
        width = hi - lo
        if width <= tol_t:
            break
        s = lo + 0.5 * width
        if m_lo < 0.0 and m_hi > 0.0:
            sec = lo + width * m_lo / (m_lo - m_hi)
            if math.isfinite(sec):
                s = sec
        use_newton = math.isfinite(newton) and lo < newton < hi
        if use_newton:
            s = newton
        elif stale >= 2:
            s = lo + 0.5 * width
        s = min(max(s, lo + 0.25 * tol_t), hi - 0.25 * tol_t)
        seg_at(step, s, ys)
        ms, ds, ins = level_at(md, ys, f, res)
        newton = s - ms / ds if ds != 0.0 else np.nan
        new_w = (s - lo) if ins else (hi - s)
        if use_newton:
            stale = 0
        elif new_w > 0.5 * width:
            stale += 1
        else:
            stale = 0
        fresh = ins
        if ins:
            hi = s
            m_hi = ms
            d_hi = ds
        else:
            lo = s
            m_lo = ms
        # Newton converges to the root from one side: step just across it to close.
        if math.isfinite(newton) and abs(newton - s) < 0.5 * tol_t:
            newton = s - 0.5 * tol_t if ins else s + 0.5 * tol_t
    return hi, d_hi, fresh


@jit
def _gradient_norm(md, y, n, w, tmp, res, big):
    # |grad g| at y when the sum of the squares of its components overflowed: the components
    # scaled by the largest, ``big``, first (inf or NaN where a component is not finite).
    s = 0.0
    for i in range(n):
        for j in range(w):
            tmp[j] = 0.0
        tmp[i] = 1.0
        _m, gi, _h = level(md, y, tmp, res)
        s += (gi / big) * (gi / big)
    return big * math.sqrt(s)


@inline
def entry_inside(md, y, n, w, event_tol, f, tmp, res):
    # Whether the interrupt counts as true at entry: it holds, except on the surface
    # (|g| / |grad g| within SURFACE_TOL * event_tol relative to the state), where the flow
    # decides: inside when it moves into the set (the right limit t -> 0+).  The surface
    # test is taken only with finite terms: squares that overflow (a state of 1e200, or a
    # gradient of 7e234) are taken by scaled norms, and a bound that is still not finite
    # decides nothing, the interrupt's truth does.
    m, dm, holds = level_at(md, y, f, res)
    g2 = 0.0
    xn = 0.0
    x_big = 0.0
    g_big = 0.0
    for i in range(n):
        xn += y[i] * y[i]
        x_big = max(x_big, abs(y[i]))
    for i in range(n):
        for j in range(w):
            tmp[j] = 0.0
        tmp[i] = 1.0
        _m, gi, _h = level(md, y, tmp, res)
        g2 += gi * gi
        g_big = max(g_big, abs(gi))
    x_norm = math.sqrt(xn)
    if not math.isfinite(xn):
        x_norm = 0.0
        for i in range(n):
            x_norm += (y[i] / x_big) * (y[i] / x_big)
        x_norm = x_big * math.sqrt(x_norm)
    g_norm = math.sqrt(g2) if math.isfinite(g2) else _gradient_norm(md, y, n, w, tmp, res, g_big)
    bound = SURFACE_TOL * event_tol * (1.0 + x_norm) * g_norm
    if math.isfinite(m) and math.isfinite(bound) and abs(m) <= bound + 1e-300:
        return dm > 0.0
    return holds
