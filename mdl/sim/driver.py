"""The simulation core: one mode from a batch of states, compiled once per installation.

This module is the one implementation of the event semantics (design §3, README
"Semantics"): the entry rule with its right limit on the surface, trial steps and their
faults, cuts at jumps of the running cost, the interior-peak search, event location, the
polish of the event state, and every chi-infinity cause.  It is numba code with no model
in it: a model's field, level and break functions are machine code compiled from its
tapes (mdl/sim/native.py) and called through their addresses (mdl/sim/_calls.py), and its
numbers reach them as arrays.  So this module is compiled once, cached by numba next to
it (or in ``NUMBA_CACHE_DIR``), and serves every model and every edit of one.

Each row runs on its own (``run_row``), so a batch's results do not depend on how it is
split; ``run_batch`` runs rows in parallel threads.  Rows are independent and the
arithmetic is fixed, so results are the same to the last bit whatever the batch.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import types

from ._calls import breaks, field, jit, level
from ._tableau import RK_DENSE, RK_STAGES, RK_STAGES_EXT, dense_build, rk_error, rk_stages

# Termination causes of one mode, as small integers in batched results (their names:
# simulator.CAUSES).
INTERRUPT, NOOP, TIME_LIMIT, DIVERGED, NAN, STEP_LIMIT, SINGULAR, STIFF, DEADLINE = range(9)
MAX_STEPS = 200_000
# Why a trial step cannot be taken: the step fell below the rounding level of t,
# H_FLOOR * max(1, |t|); MAX_TRIES shrinks (0.2^100 reaches any floor).
H_FLOOR = 64 * 2.220446049250313e-16
MAX_TRIES = 100
# Step-size control of DOP853 (Hairer): err^(-1/8) with a safety factor, within bounds.
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0
# Stiffness (Hairer's test in DOP853): |h lambda| above STIFF_HLAMB on STIFF_RUN accepted
# steps in a row means the step is held by stability, not accuracy.  It ends the mode
# only after STIFF_MIN_STEPS steps: a short stiff stretch is integrated (slowly but right).
STIFF_HLAMB, STIFF_RUN, STIFF_MIN_STEPS = 6.1, 15, 2000
BREAK_SAMPLES = 16  # interior samples per step for the conditions of a running cost
BREAK_TOL = 1e-9  # the cut at a jump of the running cost, at least this fine
POLISH_TAYLOR = 1e-7  # polish moves an event state to first order by up to this part of the step
SURFACE_TOL = 1e3  # a state within SURFACE_TOL * event_tol of the surface is on it (entry rule)
TAYLOR_TERMS = 18  # e^{Ms} for ||M s|| <= 1/2: the remainder is below 0.5^18 / 18! ~ 6e-22
AFFINE_NORM_STEP = 0.5  # affine steps keep ||M|| h <= 1/2
# The integer and real parameters of a batch, by position (see simulator.run_mode).
I_N, I_W, I_COST, I_NLOCK, I_AFFINE, I_EDGE = range(6)
R_MAX_STEP, R_T, R_RTOL, R_ATOL, R_EVENT_TOL, R_DIVERGENCE, R_H_AFFINE = range(7)


# ---- helpers the model functions call by address --------------------------------------------------
@jit
def _sdist_parts(x, y, T, base):
    # Signed distance to a union of polygons and the nearest boundary point.  The table at
    # T[base]: the number of edges m, then m rows (x1, y1, x2, y2, polygon).
    m = int(T[base])
    best = np.inf
    bqx = 0.0
    bqy = 0.0
    i = 0
    while i < m:
        row = base + 1 + 5 * i
        poly = T[row + 4]
        inside = False
        dmin = np.inf
        qx_min = 0.0
        qy_min = 0.0
        while i < m and T[base + 1 + 5 * i + 4] == poly:
            row = base + 1 + 5 * i
            x1, y1, x2, y2 = T[row], T[row + 1], T[row + 2], T[row + 3]
            ex, ey = x2 - x1, y2 - y1
            seg = max(ex * ex + ey * ey, 1e-300)
            t = ((x - x1) * ex + (y - y1) * ey) / seg
            t = min(max(t, 0.0), 1.0)
            qx, qy = x1 + t * ex, y1 + t * ey
            d = math.hypot(x - qx, y - qy)
            if d < dmin:
                dmin, qx_min, qy_min = d, qx, qy
            dys = (y2 - y1) if y2 != y1 else 1.0
            if ((y1 > y) != (y2 > y)) and (x < (x2 - x1) * (y - y1) / dys + x1):
                inside = not inside
            i += 1
        s = -dmin if inside else dmin
        if s < best:
            best, bqx, bqy = s, qx_min, qy_min
    return best, bqx, bqy


_P = types.CPointer(types.float64)


@numba.cfunc(types.float64(types.float64, types.float64, _P), cache=True, error_model="numpy")
def sdist_c(x, y, p):
    m = int(p[0])
    T = numba.carray(p, 1 + 5 * m)
    return _sdist_parts(x, y, T, 0)[0]


@numba.cfunc(types.float64(types.float64, types.float64, types.float64, types.float64, _P), cache=True,
             error_model="numpy")
def sdist_rate_c(x, y, dx, dy, p):
    m = int(p[0])
    T = numba.carray(p, 1 + 5 * m)
    s, qx, qy = _sdist_parts(x, y, T, 0)
    gx, gy = x - qx, y - qy
    nrm = max(math.hypot(gx, gy), 1e-300)
    sign = -1.0 if s < 0 else 1.0
    return sign * (gx * dx + gy * dy) / nrm


@numba.cfunc(types.float64(types.float64, types.float64, _P), cache=True, error_model="numpy")
def grid_c(x, y, p):
    # The nearest cell is a wall, or lies off the map: 1.0, else 0.0.  The table: width,
    # height, then the cells by column (x1), each bottom to top.
    w = p[0]
    h = p[1]
    ix = np.rint(x)
    iy = np.rint(y)
    if not (0 <= ix < w and 0 <= iy < h):
        return 1.0
    return 1.0 if p[2 + int(ix) * int(h) + int(iy)] != 0.0 else 0.0


def helper_addresses() -> dict[str, int]:
    """The addresses the tapes' ``sdist``, ``sdist_rate`` and ``grid`` instructions call."""
    return {"sdist": sdist_c.address, "sdist_rate": sdist_rate_c.address, "grid": grid_c.address}


# ---- flows -----------------------------------------------------------------------------------------
@jit
def _affine_advance(y, s, MT, w, out, work):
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
def _eigen_advance(y, s, lam, VT, VinvT, xstar, n, out):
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
def _affine_step(y, E, w, out):
    for j in range(w):
        v = E[j, w]
        for i in range(w):
            v += E[j, i] * y[i]
        out[j] = v


@jit
def _dense_eval(y, s, h, Fd, w, n, out):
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


@jit
def _seg_at(affine, y, s, h_step, n, MT, w, out, work, eig, Fd):
    # The state at s inside the step just taken from y: the exact affine flow, or the
    # dense output of the Runge-Kutta step (built by dense_build).
    if affine:
        lam, VT, VinvT, xstar = eig
        if lam.size:
            _eigen_advance(y, s, lam, VT, VinvT, xstar, w - 1, out)
        else:
            _affine_advance(y, s, MT, w, out, work)
    else:
        _dense_eval(y, s, h_step, Fd, w, n, out)


@jit
def _level_at(md, y, f, res):
    field(md, y, f)
    return level(md, y, f, res)


# ---- the conditions of a running cost ---------------------------------------------------------------
@jit
def _lock_differs(bits, y, first, nlock):
    # Whether the conditions (bits, 1.0/0.0) differ from the branches locked in y.
    for i in range(nlock):
        if (bits[i] != 0.0) != (y[first + i] > 0.5):
            return True
    return False


@jit
def _set_lock(y, first, nlock, bits):
    for i in range(nlock):
        y[first + i] = 1.0 if bits[i] != 0.0 else 0.0


@jit
def _cut_at_breaks(md, y, y1, h, n, w, first, nlock, event_tol, Ks, Fd, ys, tmp, bits):
    # End a step where a condition of the running cost changes, and relock it.  During a
    # step every condition reads its branch from lock columns of the state, so the
    # integrand is smooth there (DOP853 has negative weights: a jump inside a step can make
    # a positive cost negative).  After the step the conditions are evaluated at its end
    # and at BREAK_SAMPLES interior points of its cubic Hermite interpolant; where one
    # differs from the lock, the step is cut at the change (bisection on the dense output
    # to max(event_tol, BREAK_TOL)) and the next step starts there on the new branch.
    # Features thinner than 1/BREAK_SAMPLES of a step can be missed (simulate.max_step).
    # Returns (the step, whether the dense output is built in Fd); y1 is left at the
    # step's end with the lock columns set for the next step.
    hi = h
    breaks(md, y1, bits)
    changed = _lock_differs(bits, y, first, nlock)
    f0 = Ks[0]  # field(y) and field(y1): the step's first and last stage
    f1 = Ks[RK_STAGES]
    nb = BREAK_SAMPLES
    for j in range(1, nb + 1):
        u = 1.0 - j / (nb + 1.0)
        h00 = 2 * u ** 3 - 3 * u ** 2 + 1
        h10 = u ** 3 - 2 * u ** 2 + u
        h01 = -2 * u ** 3 + 3 * u ** 2
        h11 = u ** 3 - u ** 2
        for q in range(w):
            ys[q] = h00 * y[q] + h10 * h * f0[q] + h01 * y1[q] + h11 * h * f1[q]
        breaks(md, ys, bits)
        if _lock_differs(bits, y, first, nlock):
            hi = u * h
            changed = True
    if not changed:
        for i in range(nlock):
            y1[first + i] = y[first + i]
        return h, False
    dense_build(md, y, y1, h, Ks, w, Fd, tmp)  # y1 is still the step's own end
    lo = 0.0
    tol = max(event_tol, BREAK_TOL) * (1.0 + y[n])
    for _it in range(200):
        if hi - lo <= tol:
            break
        mid = 0.5 * (lo + hi)
        _dense_eval(y, mid, h, Fd, w, n, ys)
        breaks(md, ys, bits)
        if not _lock_differs(bits, y, first, nlock):
            lo = mid
        else:
            hi = mid
    _dense_eval(y, hi, h, Fd, w, n, ys)
    breaks(md, ys, bits)  # the new branches, just past the change
    _dense_eval(y, lo, h, Fd, w, n, y1)
    _set_lock(y1, first, nlock, bits)
    return lo, True


@jit
def _finite(v, w):
    for j in range(w):
        if not math.isfinite(v[j]):
            return False
    return True


# ---- events ----------------------------------------------------------------------------------------
@jit
def _polish(md, y, hi, h, tol_t, Ks, w, y1, yr, tmp, ys, f, res):
    # The event state from a fresh step of DOP853 from y (Ks[0] is field(y)), not the
    # dense output ys at hi: the dense output is accurate to about rtol, a step of the
    # method far better.  A fresh step to hi; if the interrupt holds there and Newton on
    # its margin puts the crossing within tol_t, that is the end.  Else one Newton step,
    # just past the crossing: the state there is the fresh one moved along the field, to
    # first order when the move is below POLISH_TAYLOR of the step (the remainder is then
    # below rounding), else by another fresh step; it ends the mode if the interrupt holds
    # there.  Else the fresh state at hi if it holds; else the dense state, where it does.
    # Returns the state (one of y1, yr, ys) and L_f g there.
    ns = RK_STAGES
    rk_stages(md, y, hi, Ks, w, y1, tmp, True)
    fin1 = _finite(y1, w)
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
            rk_stages(md, y, s2, Ks, w, yr, tmp, True)
        if _finite(yr, w):
            _m2, d2, in2 = _level_at(md, yr, f, res)
            if in2:
                return yr, d2
    if fin1 and in1:
        return y1, d1
    _me, rate, _he = _level_at(md, ys, f, res)
    return ys, rate


@jit
def _abandon(res_x, out, y, n, cause):
    # chi-infinity: where the mode was abandoned, its time, and an infinite cost.
    for i in range(n):
        res_x[i] = y[i]
    out[0] = y[n]
    out[1] = np.inf
    out[2] = cause


@jit
def _hermite_peak(m0, m1, d0, d1, h):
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
def _peak_search(md, affine, y, h, h_step, n, m0, m1, d0, d1, tol_t, MT, w, ys, work, eig, Fd, f, res):
    # A kinked margin, such as min(x - 0.999, 1.001 - x) of the narrow band
    # ``x > 0.999 and x < 1.001``, fits no cubic: its Hermite peak lands outside the band.
    # Where the margin rises at the start and falls at the end, bracket its peak by the
    # sign of its rate, probing where the end tangents meet (the kink itself for a
    # piecewise-linear margin), until the tangents bound it below 0 (exact for a concave
    # margin).  Returns a time inside the step where the interrupt holds, or -1.
    lo = 0.0
    hi = h
    mlo = m0
    mhi = m1
    dlo = d0
    dhi = d1
    for _it in range(60):
        meet = (mhi - mlo + dlo * lo - dhi * hi) / (dlo - dhi)
        if not (mlo + dlo * (meet - lo) >= 0.0 and hi - lo > tol_t):
            return -1.0
        width = hi - lo
        s = meet if math.isfinite(meet) else lo + 0.5 * width
        s = min(max(s, lo + 0.25 * width), hi - 0.25 * width)
        _seg_at(affine, y, s, h_step, n, MT, w, ys, work, eig, Fd)
        ms, ds, ins = _level_at(md, ys, f, res)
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


@jit
def _locate(md, affine, y, right, h, h_step, n, m0, m1, tol_t, MT, w, ys, work, eig, Fd, f, res):
    # Shrink [0, right] (interrupt false at 0, true at right) to the event time: Newton on
    # the margin with its exact rate, kept inside the bracket; regula falsi when Newton
    # leaves it, and bisection whenever the bracket failed to halve twice, so step-function
    # guards (grid cells) converge too.  The interrupt itself, not the margin's sign,
    # decides which end moves, so the result always satisfies it.
    lo = 0.0
    hi = right
    m_lo = m0
    if right < h:
        _seg_at(affine, y, hi, h_step, n, MT, w, ys, work, eig, Fd)
        m_hi, _dh, _hh = _level_at(md, ys, f, res)
    else:
        m_hi = m1
    newton = np.nan
    stale = 0
    for _it in range(200):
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
        _seg_at(affine, y, s, h_step, n, MT, w, ys, work, eig, Fd)
        ms, ds, ins = _level_at(md, ys, f, res)
        newton = s - ms / ds if ds != 0.0 else np.nan
        new_w = (s - lo) if ins else (hi - s)
        if use_newton:
            stale = 0
        elif new_w > 0.5 * width:
            stale += 1
        else:
            stale = 0
        if ins:
            hi = s
            m_hi = ms
        else:
            lo = s
            m_lo = ms
        # Newton converges to the root from one side: step just across it to close.
        if math.isfinite(newton) and abs(newton - s) < 0.5 * tol_t:
            newton = s - 0.5 * tol_t if ins else s + 0.5 * tol_t
    return hi


# ---- one row ---------------------------------------------------------------------------------------
@jit
def _entry(md, y, n, w, event_tol, f, tmp, res):
    # Whether the interrupt counts as true at entry: it holds, except on the surface
    # (|g| / |grad g| within SURFACE_TOL * event_tol relative to the state), where the flow
    # decides: inside when it moves into the set (the right limit t -> 0+).
    m, dm, holds = _level_at(md, y, f, res)
    g2 = 0.0
    xn = 0.0
    for i in range(n):
        xn += y[i] * y[i]
    for i in range(n):
        for j in range(w):
            tmp[j] = 0.0
        tmp[i] = 1.0
        _m, gi, _h = level(md, y, tmp, res)
        g2 += gi * gi
    if math.isfinite(m) and abs(m) <= SURFACE_TOL * event_tol * (1.0 + math.sqrt(xn)) * math.sqrt(g2) + 1e-300:
        return dm > 0.0
    return holds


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
def _record(rec, count, y, w):
    k = count[0]
    if k < rec.shape[0]:
        for j in range(w):
            rec[k, j] = y[j]
    count[0] = k + 1


@jit
def _record_inside(rec, count, per_step, affine, y, upto, h_step, n, MT, w, ys, work, eig, Fd):
    # per_step states evenly inside [0, upto] of the step just taken from y (for plots).
    for q in range(1, per_step + 1):
        _seg_at(affine, y, upto * q / (per_step + 1.0), h_step, n, MT, w, ys, work, eig, Fd)
        _record(rec, count, ys, w)


@jit
def run_row(md, ints, reals, E, MT, eig, Y0, r, out_x, out_res, stop, rec, rec_n, per_step, scratch):
    """Run the mode from row r of Y0 (the augmented start state) until its interrupt.

    Writes the end state to out_x[r] and [tau, running cost, cause, L_f g] to out_res[r].
    ``stop[0]`` set by another thread ends the row in DEADLINE at its next step.  With a
    non-empty ``rec`` (K, w), the states along the run are recorded (the start, then
    ``per_step`` points inside each step and its end, then the event), their count in
    rec_n[0] (which may exceed K: then only the first K are kept).  ``scratch`` holds the
    buffers of the calling chunk: allocating per row costs more than a short run.
    """
    n, w, cost_col, nlock = ints[I_N], ints[I_W], ints[I_COST], ints[I_NLOCK]
    affine, edge = ints[I_AFFINE] != 0, ints[I_EDGE] != 0
    max_step, T, rtol, atol = reals[R_MAX_STEP], reals[R_T], reals[R_RTOL], reals[R_ATOL]
    event_tol, divergence, h_aff = reals[R_EVENT_TOL], reals[R_DIVERGENCE], reals[R_H_AFFINE]
    Fd, Ks, work, vec, bits, res = scratch
    recording = rec.shape[0] > 0
    res_x = out_x[r]
    out = out_res[r]
    ns = RK_STAGES
    k0_valid = False  # Ks[0] holds field(y): the last stage of the step before (first same as last)
    f = vec[0]
    tmp = vec[1]
    y = vec[2]
    for j in range(w):
        y[j] = Y0[r, j]
    y1 = vec[3]
    ys = vec[4]
    yr = vec[5]
    if recording:
        _record(rec, rec_n, y, w)
    # -- entry: level semantics with the right-limit rule on the surface
    for j in range(n):
        if not math.isfinite(y[j]):
            for i in range(n):
                res_x[i] = y[i]
            out[2] = NAN
            out[1] = np.inf
            return
    inside = _entry(md, y, n, w, event_tol, f, tmp, res)
    armed = True
    if edge:
        armed = not inside
    elif inside:
        for i in range(n):
            res_x[i] = y[i]
        out[0] = 0.0
        out[1] = 0.0
        out[2] = NOOP
        return
    # -- stepping
    if affine:
        h_try = min(h_aff, T)
    else:
        h_try = _first_step(md, y, w, T, rtol, atol, f, tmp, ys)
    m0, d0v, _h0 = _level_at(md, y, f, res)
    stiff_run = 0
    for _step in range(MAX_STEPS):
        if stop[0] != 0:
            _abandon(res_x, out, y, n, DEADLINE)
            return
        t = y[n]
        hmax = T - t
        cut = False
        dense_ok = False  # the dense output of this step, built when first needed
        if affine:
            h = min(h_aff, hmax)
            h_step = h
            if h >= h_aff:
                _affine_step(y, E, w, y1)
            else:
                _affine_advance(y, h, MT, w, y1, work)
        else:
            h = min(h_try, hmax, max_step)
            accepted = False
            floor = H_FLOOR * max(1.0, abs(t))  # below it a step does not move the time
            fault = SINGULAR
            saw_nan = False  # a trial of this step was not finite: the edge of the domain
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
                    h_try = h * fac
                    accepted = True
                    break
                # A trial that is not finite is rejected like an inaccurate one, and the
                # step shrinks: the solution is followed to the edge of the field's domain.
                if not trial_ok:
                    saw_nan = True
                h = h * (min(1.0, max(MIN_FACTOR, SAFETY * err ** (-1.0 / 8.0))) if trial_ok else MIN_FACTOR)
                if h < floor:
                    break
            if not accepted and fault == SINGULAR and saw_nan:
                fault = NAN
            if not accepted:
                _abandon(res_x, out, y, n, fault)
                return
            h_step = h  # the step the dense output interpolates, even when cut below
            # Hairer's stiffness estimate: the last stage (tmp, at t + h) against y1.
            num = 0.0
            den = 0.0
            for j in range(w):
                num += (Ks[ns, j] - Ks[ns - 1, j]) ** 2
                den += (y1[j] - tmp[j]) ** 2
            if den > 0.0 and h * math.sqrt(num / den) > STIFF_HLAMB:
                stiff_run += 1
            else:
                stiff_run = 0
            if nlock > 0:
                h, dense_ok = _cut_at_breaks(md, y, y1, h, n, w, w - nlock, nlock, event_tol, Ks, Fd, ys, tmp, bits)
                cut = h != h_step
            # field(y1), the last stage, is the next step's first unless the step was cut
            # (copied at the end: the dense output still needs this step's first stage).
            k0_valid = not cut
        finite = True
        for j in range(w):
            if not math.isfinite(y1[j]):
                finite = False
        if not finite:
            _abandon(res_x, out, y, n, NAN)
            return
        if affine or cut:
            m1, d1v, hold1 = _level_at(md, y1, f, res)
        else:
            m1, d1v, hold1 = level(md, y1, Ks[ns], res)  # field(y1) is at hand
        hit = armed and hold1
        right = h
        # A crossing that enters and leaves within this step: look at the interior peak.
        if armed and not hold1:
            spk = _hermite_peak(m0, m1, d0v, d1v, h)
            if spk > 0.0:
                if not (affine or dense_ok):
                    dense_build(md, y, y1, h_step, Ks, w, Fd, tmp)
                    dense_ok = True
                _seg_at(affine, y, spk, h_step, n, MT, w, ys, work, eig, Fd)
                _mp, _dp, hp = _level_at(md, ys, f, res)
                if hp:
                    hit = True
                    right = spk
            if not hit and d0v > 0.0 and d1v < 0.0:
                if not (affine or dense_ok):
                    dense_build(md, y, y1, h_step, Ks, w, Fd, tmp)
                    dense_ok = True
                spk = _peak_search(md, affine, y, h, h_step, n, m0, m1, d0v, d1v, event_tol * (1.0 + t), MT, w,
                                   ys, work, eig, Fd, f, res)
                if spk > 0.0:
                    hit = True
                    right = spk
        if hit:
            if not (affine or dense_ok):
                dense_build(md, y, y1, h_step, Ks, w, Fd, tmp)
                dense_ok = True
            tol_t = event_tol * (1.0 + t)
            hi = _locate(md, affine, y, right, h, h_step, n, m0, m1, tol_t, MT, w, ys, work, eig, Fd, f, res)
            if recording:
                _record_inside(rec, rec_n, per_step, affine, y, hi, h_step, n, MT, w, yr, work, eig, Fd)
            _seg_at(affine, y, hi, h_step, n, MT, w, ys, work, eig, Fd)
            ye = ys
            if affine:
                _me, rate, _he = _level_at(md, ys, f, res)
            else:
                ye, rate = _polish(md, y, hi, h, tol_t, Ks, w, y1, yr, tmp, ys, f, res)
            for i in range(n):
                res_x[i] = ye[i]
            out[0] = ye[n]
            out[1] = ye[cost_col] if cost_col >= 0 else 0.0
            out[2] = INTERRUPT
            out[3] = rate
            if recording:
                _record(rec, rec_n, ye, w)
            return
        if recording:
            if not (affine or dense_ok):
                dense_build(md, y, y1, h_step, Ks, w, Fd, tmp)
            _record_inside(rec, rec_n, per_step, affine, y, h, h_step, n, MT, w, yr, work, eig, Fd)
            _record(rec, rec_n, y1, w)
        big = 0.0
        for i in range(n):
            big = max(big, abs(y1[i]))
        if big > divergence:
            _abandon(res_x, out, y1, n, DIVERGED)
            return
        if y1[n] >= T * (1 - 1e-15):
            _abandon(res_x, out, y1, n, TIME_LIMIT)
            return
        if stiff_run >= STIFF_RUN and _step >= STIFF_MIN_STEPS:
            _abandon(res_x, out, y1, n, STIFF)
            return
        if edge and not hold1:
            armed = True
        if k0_valid and not affine:
            for j in range(w):
                Ks[0, j] = Ks[ns, j]
        for j in range(w):
            y[j] = y1[j]
        m0 = m1
        d0v = d1v
    _abandon(res_x, out, y, n, STEP_LIMIT)


@jit
def new_scratch(w, nlock):
    """The buffers of one chunk of rows (see run_row)."""
    Fd = np.empty((RK_DENSE, w))
    Ks = np.empty((RK_STAGES_EXT, w))
    work = np.empty((3, w + 1))
    vec = np.empty((6, w))
    bits = np.empty(max(nlock, 1))
    res = np.empty(3)
    return Fd, Ks, work, vec, bits, res


@numba.njit(error_model="numpy", cache=True, nogil=True, parallel=True)
def run_batch(md, ints, reals, E, MT, eig, Y0, out_x, out_res, stop):
    """run_row for every row of Y0, in parallel chunks."""
    rows = Y0.shape[0]
    chunks = min(rows, 64)
    rec = np.empty((0, Y0.shape[1]))
    for c in numba.prange(chunks):
        scratch = new_scratch(ints[I_W], ints[I_NLOCK])
        rec_n = np.zeros(1, dtype=np.int64)
        for r in range(c * rows // chunks, (c + 1) * rows // chunks):
            run_row(md, ints, reals, E, MT, eig, Y0, r, out_x, out_res, stop, rec, rec_n, 0, scratch)


@jit
def run_recorded(md, ints, reals, E, MT, eig, Y0, out_x, out_res, stop, rec, per_step):
    """run_row for the one row of Y0, recording its states into rec; returns their count."""
    scratch = new_scratch(ints[I_W], ints[I_NLOCK])
    rec_n = np.zeros(1, dtype=np.int64)
    run_row(md, ints, reals, E, MT, eig, Y0, 0, out_x, out_res, stop, rec, rec_n, per_step, scratch)
    return rec_n[0]


@jit
def evaluate(md, Y, F, L, bits):
    """At every row of Y (B, w): the field into F (B, w), [g, L_f g, holds] of the level
    function into L (B, 3), and the running cost's conditions into bits (B, >= nlock)."""
    res = np.empty(3)
    for r in range(Y.shape[0]):
        field(md, Y[r], F[r])
        m, dm, holds = level(md, Y[r], F[r], res)
        L[r, 0] = m
        L[r, 1] = dm
        L[r, 2] = 1.0 if holds else 0.0
        breaks(md, Y[r], bits[r])
