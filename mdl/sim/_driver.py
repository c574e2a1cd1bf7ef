# The compiled simulation driver: the same semantics as mdl/simulator.py, one row at a
# time, for numba.  This file is not imported: mdl/kernels.py appends its text to the
# generated per-model functions ``field(k, y, dy, out)`` and ``level(k, y, dy)`` and to
# the DOP853 tableau written out as code (``_rk_stages``, ``_rk_error``, ``_dense_build``
# and the counts RK_STAGES, RK_STAGES_EXT, RK_DENSE: see kernels.tableau_source), and
# compiles the whole module, so the driver calls them directly.  Keep it in step with
# simulator.py; tests/test_kernels.py compares the two on every shipped problem.
# fmt: off
# field, level, breaks and the tableau functions are defined by the generated part:
# ruff: noqa: F821
import math
import numba
import numpy as np

INTERRUPT, NOOP, TIME_LIMIT, DIVERGED, NAN, STEP_LIMIT, SINGULAR, STIFF = 0, 1, 2, 3, 4, 5, 6, 7
MAX_STEPS = 200000
# As mdl/flows.py and mdl/simulator.py: the step floor, the trial cap and the stiffness test.
H_FLOOR = 64 * 2.220446049250313e-16
MAX_TRIES = 100
STIFF_HLAMB = 6.1
STIFF_RUN = 15
STIFF_MIN_STEPS = 2000
POLISH_TAYLOR = 1e-7  # as simulator.POLISH_TAYLOR


@numba.njit(error_model="numpy", cache=True)
def _sdist_parts(x, y, E):
    # Signed distance to a union of polygons (edges: x1, y1, x2, y2, polygon) as in
    # mdl/ops.signed_distance, with the nearest boundary point for the derivative.
    best = np.inf
    bqx = 0.0
    bqy = 0.0
    m = E.shape[0]
    i = 0
    while i < m:
        poly = E[i, 4]
        inside = False
        dmin = np.inf
        qx_min = 0.0
        qy_min = 0.0
        while i < m and E[i, 4] == poly:
            x1, y1, x2, y2 = E[i, 0], E[i, 1], E[i, 2], E[i, 3]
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


@numba.njit(error_model="numpy", cache=True)
def _sdist(x, y, E):
    return _sdist_parts(x, y, E)[0]


@numba.njit(error_model="numpy", cache=True)
def _sdist_rate(x, y, dx, dy, E):
    s, qx, qy = _sdist_parts(x, y, E)
    gx, gy = x - qx, y - qy
    nrm = max(math.hypot(gx, gy), 1e-300)
    sign = -1.0 if s < 0 else 1.0
    return sign * (gx * dx + gy * dy) / nrm


@numba.njit(error_model="numpy", cache=True)
def _grid(x, y, cells):
    # mdl/ops.grid_lookup: the nearest cell is a wall, or lies off the map.
    ix = np.rint(x)
    iy = np.rint(y)
    w, h = cells.shape
    if not (0 <= ix < w and 0 <= iy < h):
        return True
    return cells[int(ix), int(iy)] != 0.0


@numba.njit(error_model="numpy", cache=True)
def _affine_advance(y, s, MT, w, out, work):
    # e^{Ms} [y; 1] by its Taylor series: ||M s|| <= 1/2 keeps 18 terms exact.  ``work``
    # (3, w + 1) is scratch space: allocating per call would dominate the run time.
    z = work[0]
    t = work[1]
    acc = work[2]
    for i in range(w):
        z[i] = y[i]
        acc[i] = y[i]
    z[w] = 1.0
    acc[w] = 1.0
    for kk in range(1, 18):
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


@numba.njit(error_model="numpy", cache=True)
def _eigen_advance(y, s, lam, VT, VinvT, xstar, n, out):
    # x(s) = V e^{lam s} V^-1 (x - x*) + x*, t(s) = t + s (see AffineFlow._diagonalise).
    for j in range(n):
        acc = 0.0
        for q in range(n):
            c = 0.0j
            for i in range(n):
                c += (y[i] - xstar[i]) * VinvT[i, q]
            acc += (c * np.exp(lam[q] * s) * VT[q, j]).real
        out[j] = acc + xstar[j]
    out[n] = y[n] + s


@numba.njit(error_model="numpy", cache=True)
def _affine_step(y, E, w, out):
    for j in range(w):
        v = E[j, w]
        for i in range(w):
            v += E[j, i] * y[i]
        out[j] = v


@numba.njit(error_model="numpy", cache=True)
def _dense_eval(y, s, h, Fd, w, n, out):
    # flows.DenseSegment.at for one row: the state at s in [0, h] of the step from y.
    x = s / h if h > 0.0 else 0.0
    top = Fd.shape[0] - 1
    for j in range(w):
        v = 0.0
        for i in range(top, -1, -1):
            v += Fd[i, j]
            if (top - i) % 2 == 0:
                v *= x
            else:
                v *= 1.0 - x
        out[j] = y[j] + v
    out[n] = y[n] + s


@numba.njit(error_model="numpy", cache=True)
def _seg_at(affine, y, s, h_step, n, MT, w, out, work, eig, Fd):
    # The state at s inside the step just taken from y: the exact affine flow, or the
    # dense output of the Runge-Kutta step (built by _dense_build).
    if affine:
        lam, VT, VinvT, xstar = eig
        if lam.size:
            _eigen_advance(y, s, lam, VT, VinvT, xstar, w - 1, out)
        else:
            _affine_advance(y, s, MT, w, out, work)
    else:
        _dense_eval(y, s, h_step, Fd, w, n, out)


@numba.njit(error_model="numpy", cache=True)
def _level_at(k, y, f, w):
    field(k, y, y, f)
    return level(k, y, f)


@numba.njit(error_model="numpy", cache=True)
def _lock_of(y, first, nlock):
    bits = 0
    for i in range(nlock):
        if y[first + i] > 0.5:
            bits += 1 << i
    return bits


@numba.njit(error_model="numpy", cache=True)
def _set_lock(y, first, nlock, bits):
    for i in range(nlock):
        y[first + i] = 1.0 if (bits >> i) & 1 else 0.0


@numba.njit(error_model="numpy", cache=True)
def _cut_at_breaks(k, y, y1, h, n, w, first, nlock, event_tol, Ks, Fd, ys, tmp):
    # simulator._cut_at_breaks for one row: returns the (possibly shorter) step and
    # whether the dense output is built (in Fd, for the step over h from y), and leaves
    # y1 at its end with the lock columns set for the next step.
    lock = _lock_of(y, first, nlock)
    hi = h
    changed = breaks(k, y1) != lock
    f0 = Ks[0]  # field(y) and field(y1): the step's first and last stage
    f1 = Ks[RK_STAGES]
    nb = 16
    for j in range(1, nb + 1):
        u = 1.0 - j / (nb + 1.0)
        h00 = 2 * u ** 3 - 3 * u ** 2 + 1
        h10 = u ** 3 - 2 * u ** 2 + u
        h01 = -2 * u ** 3 + 3 * u ** 2
        h11 = u ** 3 - u ** 2
        for q in range(w):
            ys[q] = h00 * y[q] + h10 * h * f0[q] + h01 * y1[q] + h11 * h * f1[q]
        if breaks(k, ys) != lock:
            hi = u * h
            changed = True
    if not changed:
        _set_lock(y1, first, nlock, lock)
        return h, False
    _dense_build(k, y, y1, h, Ks, w, Fd, tmp)  # y1 is still the step's own end
    lo = 0.0
    tol = max(event_tol, 1e-9) * (1.0 + y[n])  # as simulator._cut_at_breaks
    for _it in range(200):
        if hi - lo <= tol:
            break
        mid = 0.5 * (lo + hi)
        _dense_eval(y, mid, h, Fd, w, n, ys)
        if breaks(k, ys) == lock:
            lo = mid
        else:
            hi = mid
    _dense_eval(y, hi, h, Fd, w, n, ys)
    new = breaks(k, ys)
    _dense_eval(y, lo, h, Fd, w, n, y1)
    _set_lock(y1, first, nlock, new)
    return lo, True


@numba.njit(error_model="numpy", cache=True)
def _finite(v, w):
    for j in range(w):
        if not math.isfinite(v[j]):
            return False
    return True


@numba.njit(error_model="numpy", cache=True)
def _polish(k, y, hi, h, tol_t, Ks, w, y1, yr, tmp, ys, f):
    # simulator._polish for one row: the event state from a fresh step from y (Ks[0] is
    # field(y)), ys the dense one at hi.  Returns the state (one of y1, yr, ys) and L_f g.
    ns = RK_STAGES
    _rk_stages(k, y, hi, Ks, w, y1, tmp, True)
    fin1 = _finite(y1, w)
    m1 = np.nan
    d1 = np.nan
    in1 = False
    if fin1:
        m1, d1, in1 = level(k, y1, Ks[ns])
    s1 = hi - m1 / d1 if d1 != 0.0 else np.nan
    if fin1 and in1 and abs(s1 - hi) <= tol_t:
        return y1, d1
    s2 = s1 + 0.5 * tol_t
    if math.isfinite(s2) and d1 > 0.0 and 0.0 < s2 <= h:
        if abs(s2 - hi) <= POLISH_TAYLOR * h:
            for j in range(w):  # first order from y1: the remainder is below rounding
                yr[j] = y1[j] + (s2 - hi) * Ks[ns, j]
        else:
            _rk_stages(k, y, s2, Ks, w, yr, tmp, True)
        if _finite(yr, w):
            _m2, d2, in2 = _level_at(k, yr, f, w)
            if in2:
                return yr, d2
    if fin1 and in1:
        return y1, d1
    _me, rate, _he = _level_at(k, ys, f, w)
    return ys, rate


@numba.njit(error_model="numpy", cache=True)
def _abandon(res_x, res, y, n, cause):
    # chi-infinity: where the mode was abandoned, its time, and an infinite cost.
    for i in range(n):
        res_x[i] = y[i]
    res[0] = y[n]
    res[1] = np.inf
    res[2] = cause


@numba.njit(error_model="numpy", cache=True)
def _hermite_peak(m0, m1, d0, d1, h):
    a = 2 * m0 + h * d0 - 2 * m1 + h * d1
    b = -3 * m0 - 2 * h * d0 + 3 * m1 - h * d1
    c = h * d0
    disc = b * b - 3 * a * c
    best_s = -1.0
    best_v = -np.inf
    if disc < 0:
        return best_s
    # The cancellation-free roots of 3a u^2 + 2b u + c, as in simulator._hermite_peak: a
    # margin quadratic in time has a ~ 1e-17, and (-b + sqrt(disc)) / (3a) is then noise.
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


@numba.njit(error_model="numpy", cache=True)
def _peak_search(k, affine, y, h, h_step, n, m0, m1, d0, d1, tol_t, MT, w, ys, work, eig, Fd, f):
    # simulator._interior_hit after its Hermite peak: bracket the margin's peak by the
    # sign of its rate, probing where the end tangents meet, until they bound it below 0.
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
        ms, ds, ins = _level_at(k, ys, f, w)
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


@numba.njit(error_model="numpy", cache=True)
def run_row(k, affine, Y0, r, n, w, cost_col, nlock, max_step, T, rtol, atol, event_tol, divergence, surf_tol, edge,
            E, MT, h_aff, eig, out_x, out_res, Fd, Ks, work, vec):
    # Row r of Y0 in, row r of out_x (the end state) and out_res ([tau, running cost,
    # cause, rate]) out.  Ks (stages, with the dense output's extra ones), Fd (the dense
    # output's coefficients), work and vec (6 vectors of w) are scratch space owned by the
    # calling chunk: allocating per row costs more than a short run.
    res_x = out_x[r]
    res = out_res[r]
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
    # -- entry: level semantics with the right-limit rule on the surface
    for j in range(n):
        if not math.isfinite(y[j]):
            for i in range(n):
                res_x[i] = y[i]
            res[2] = NAN
            res[1] = np.inf
            return
    m, dm, holds = _level_at(k, y, f, w)
    inside = holds
    g2 = 0.0
    xn = 0.0
    for i in range(n):
        xn += y[i] * y[i]
    for i in range(n):
        for j in range(w):
            tmp[j] = 0.0
        tmp[i] = 1.0
        _m, gi, _h = level(k, y, tmp)
        g2 += gi * gi
    if math.isfinite(m) and abs(m) <= surf_tol * (1.0 + math.sqrt(xn)) * math.sqrt(g2) + 1e-300:
        inside = dm > 0.0
    armed = True
    if edge:
        armed = not inside
    elif inside:
        for i in range(n):
            res_x[i] = y[i]
        res[0] = 0.0
        res[1] = 0.0
        res[2] = NOOP
        return
    # -- stepping
    if affine:
        h_try = min(h_aff, T)
    else:
        scale_d0 = 0.0
        scale_d1 = 0.0
        field(k, y, y, f)
        for j in range(w):
            sc = atol + abs(y[j]) * rtol
            scale_d0 += (y[j] / sc) ** 2
            scale_d1 += (f[j] / sc) ** 2
        d0 = math.sqrt(scale_d0 / w)
        d1 = math.sqrt(scale_d1 / w)
        h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
        h0 = min(h0, T)
        # The rest of Hairer's estimate, as RungeKuttaFlow.first_step: without it the two
        # backends started from different steps and disagreed wherever steps matter (the
        # state where a NaN run is abandoned, crossings found inside a step).
        for j in range(w):
            tmp[j] = y[j] + h0 * f[j]
        field(k, tmp, tmp, ys)
        d2 = 0.0
        for j in range(w):
            sc = atol + abs(y[j]) * rtol
            d2 += ((ys[j] - f[j]) / sc) ** 2
        d2 = math.sqrt(d2 / w) / max(h0, 1e-300)
        big = max(d1, d2)
        h1 = max(1e-6, h0 * 1e-3) if big <= 1e-15 else (0.01 / max(big, 1e-300)) ** (1.0 / 8.0)
        h_try = min(min(100 * h0, h1), T)
    m0, d0v, _h0 = _level_at(k, y, f, w)
    stiff_run = 0
    for _step in range(MAX_STEPS):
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
                _rk_stages(k, y, h, Ks, w, y1, tmp, k0_valid)
                k0_valid = True  # a retry starts from the same y
                field_ok = True
                for j in range(w):
                    if not math.isfinite(Ks[0, j]):
                        field_ok = False
                if not field_ok:  # the field is not finite at y: no step helps
                    fault = NAN
                    break
                err = _rk_error(y, y1, Ks, h, rtol, atol, w)
                trial_ok = math.isfinite(err)
                for j in range(w):
                    if not math.isfinite(y1[j]):
                        trial_ok = False
                if trial_ok and err <= 1.0:
                    fac = 10.0 if err == 0.0 else min(10.0, max(0.2, 0.9 * err ** (-1.0 / 8.0)))
                    h_try = h * fac
                    accepted = True
                    break
                # A trial that is not finite is rejected like an inaccurate one (flows.py).
                if not trial_ok:
                    saw_nan = True
                h = h * (min(1.0, max(0.2, 0.9 * err ** (-1.0 / 8.0))) if trial_ok else 0.2)
                if h < floor:
                    break
            if not accepted and fault == SINGULAR and saw_nan:
                fault = NAN
            if not accepted:
                _abandon(res_x, res, y, n, fault)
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
                h, dense_ok = _cut_at_breaks(k, y, y1, h, n, w, w - nlock, nlock, event_tol, Ks, Fd, ys, tmp)
                cut = h != h_step
            # field(y1), the last stage, is the next step's first unless the step was cut
            # (copied at the end: the dense output still needs this step's first stage).
            k0_valid = not cut
        finite = True
        for j in range(w):
            if not math.isfinite(y1[j]):
                finite = False
        if not finite:
            _abandon(res_x, res, y, n, NAN)
            return
        if affine or cut:
            m1, d1v, hold1 = _level_at(k, y1, f, w)
        else:
            m1, d1v, hold1 = level(k, y1, Ks[ns])  # field(y1) is at hand
        hit = armed and hold1
        right = h
        if armed and not hold1:
            spk = _hermite_peak(m0, m1, d0v, d1v, h)
            if spk > 0.0:
                if not (affine or dense_ok):
                    _dense_build(k, y, y1, h_step, Ks, w, Fd, tmp)
                    dense_ok = True
                _seg_at(affine, y, spk, h_step, n, MT, w, ys, work, eig, Fd)
                _mp, _dp, hp = _level_at(k, ys, f, w)
                if hp:
                    hit = True
                    right = spk
            if not hit and d0v > 0.0 and d1v < 0.0:
                if not (affine or dense_ok):
                    _dense_build(k, y, y1, h_step, Ks, w, Fd, tmp)
                    dense_ok = True
                spk = _peak_search(k, affine, y, h, h_step, n, m0, m1, d0v, d1v, event_tol * (1.0 + t), MT, w,
                                   ys, work, eig, Fd, f)
                if spk > 0.0:
                    hit = True
                    right = spk
        if hit:
            if not (affine or dense_ok):
                _dense_build(k, y, y1, h_step, Ks, w, Fd, tmp)
                dense_ok = True
            lo = 0.0
            hi = right
            m_lo = m0
            if right < h:
                _seg_at(affine, y, hi, h_step, n, MT, w, ys, work, eig, Fd)
                m_hi, _dh, _hh = _level_at(k, ys, f, w)
            else:
                m_hi = m1
            tol_t = event_tol * (1.0 + t)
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
                ms, ds, ins = _level_at(k, ys, f, w)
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
                if math.isfinite(newton) and abs(newton - s) < 0.5 * tol_t:
                    newton = s - 0.5 * tol_t if ins else s + 0.5 * tol_t
            _seg_at(affine, y, hi, h_step, n, MT, w, ys, work, eig, Fd)
            ye = ys
            if affine:
                _me, rate, _he = _level_at(k, ys, f, w)
            else:
                ye, rate = _polish(k, y, hi, h, tol_t, Ks, w, y1, yr, tmp, ys, f)
            for i in range(n):
                res_x[i] = ye[i]
            res[0] = ye[n]
            res[1] = ye[cost_col] if cost_col >= 0 else 0.0
            res[2] = INTERRUPT
            res[3] = rate
            return
        big = 0.0
        for i in range(n):
            big = max(big, abs(y1[i]))
        if big > divergence:
            _abandon(res_x, res, y1, n, DIVERGED)
            return
        if y1[n] >= T * (1 - 1e-15):
            _abandon(res_x, res, y1, n, TIME_LIMIT)
            return
        if stiff_run >= STIFF_RUN and _step >= STIFF_MIN_STEPS:
            _abandon(res_x, res, y1, n, STIFF)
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
    for i in range(n):
        res_x[i] = y[i]
    res[0] = y[n]
    res[1] = np.inf
    res[2] = STEP_LIMIT


@numba.njit(error_model="numpy", cache=True, parallel=True)
def run_batch(k, affine, Y0, n, w, cost_col, nlock, max_step, T, rtol, atol, event_tol, divergence, surf_tol, edge,
              E, MT, h_aff, lam, VT, VinvT, xstar, out_x, out_res):
    eig = (lam, VT, VinvT, xstar)
    rows = Y0.shape[0]
    chunks = min(rows, 64)
    for c in numba.prange(chunks):
        Fd = np.empty((RK_DENSE, w))
        Ks = np.empty((RK_STAGES_EXT, w))
        work = np.empty((3, w + 1))
        vec = np.empty((6, w))
        for r in range(c * rows // chunks, (c + 1) * rows // chunks):
            run_row(k, affine, Y0, r, n, w, cost_col, nlock, max_step, T, rtol, atol, event_tol, divergence,
                    surf_tol, edge, E, MT, h_aff, eig, out_x, out_res, Fd, Ks, work, vec)
