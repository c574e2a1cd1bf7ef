"""Run one mode from a batch of states: Lebesgue sampling with interrupt semantics.

This is the hot path of ``run``, ``learn`` and ``robust``: one call advances a whole
batch of (state, mode) pairs.  Semantics (design §3): the interrupt is looked for from
t = 0; one already true at entry ends the mode at once (a no-op) unless the state lies on
the interrupt surface with the flow leaving the set (the right limit t -> 0+); the event
is the first time the interrupt holds, found to ``event_tol``, including crossings that
enter and leave the set within one integrator step; a mode that never fires ends in
chi-infinity with its cause.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .flows import STEP_SINGULAR, AffineFlow, RungeKuttaFlow
from ..model.ir import SimSettings
from .system import CompiledMode

# Termination causes of one mode, as small integers in batched results.
INTERRUPT, NOOP, TIME_LIMIT, DIVERGED, NAN, STEP_LIMIT, SINGULAR, STIFF, DEADLINE = range(9)
CAUSES = ("interrupt", "noop", "time_limit", "diverged", "nan", "step_limit", "singular", "stiff", "deadline")
MAX_STEPS = 200_000
# Stiffness (Hairer's test in DOP853): |h lambda| above STIFF_HLAMB on STIFF_RUN accepted
# steps in a row means the step is held by stability, not accuracy.  It ends the mode
# only after STIFF_MIN_STEPS steps: a short stiff stretch is integrated (slowly but right).
STIFF_HLAMB, STIFF_RUN, STIFF_MIN_STEPS = 6.1, 15, 2000
BREAK_SAMPLES = 16  # interior samples per step for the conditions of a running cost
POLISH_TAYLOR = 1e-7  # _polish moves an event state to first order by up to this part of the step
# The compiled kernels pay off for Runge-Kutta modes from small batches on (about 4x
# numpy); for the exact affine flow only in large batches (about 2x), so "auto" compiles
# for affine-only work only when a batch is large.
COMPILED_MIN_BATCH = 64
COMPILED_MIN_AFFINE = 512
# A small batch starts on numpy, but rows still running after HANDOFF_STEPS steps (a stiff
# mode whose steps are tiny, an interrupt that never fires) are started again on the
# compiled kernels, from their start states, so the semantics are the same: numpy takes
# about 0.3 ms a step here (a minute to reach MAX_STEPS), the kernels microseconds.
HANDOFF_STEPS = 5000


@dataclass(frozen=True)
class Outcome:
    """Results of running one mode from B states.

    Attributes
    ----------
    x : ndarray, shape (B, n)
        State where the mode ended (for chi-infinity: where it was abandoned).
    tau : ndarray, shape (B,)
        Duration in the mode (model time, or steps for a discrete system).
    cost : ndarray, shape (B,)
        Running cost over the mode plus the per-mode cost; inf for chi-infinity.
    cause : ndarray of int8, shape (B,)
        Index into ``CAUSES``.
    rate : ndarray, shape (B,)
        L_f g, the rate of the interrupt's level function along the flow at the switch
        (transversality; NaN where it does not apply).
    """

    x: np.ndarray
    tau: np.ndarray
    cost: np.ndarray
    cause: np.ndarray
    rate: np.ndarray

    @property
    def finite(self) -> np.ndarray:
        return self.cause <= NOOP


def _new_outcome(B: int, n: int) -> dict:
    return {
        "x": np.full((B, n), np.nan),
        "tau": np.zeros(B),
        "cost": np.full(B, np.inf),
        "cause": np.zeros(B, dtype=np.int8),
        "rate": np.full(B, np.nan),
    }


def run_mode(cm: CompiledMode, X0: np.ndarray, sim: SimSettings, budget=None) -> Outcome:
    """Run mode ``cm`` from every row of ``X0`` (B, n) until its interrupt fires.

    ``budget`` (a ``stopping.Budget``, optional) is checked between integrator steps of
    the numpy backend; when it says stop, the rows still running end with ``DEADLINE``.
    """
    X0 = np.asarray(X0, dtype=float)
    if X0.ndim != 2:
        raise ValueError("X0 must have shape (B, n)")
    with np.errstate(all="ignore"):
        kernel = _kernel_for(cm, X0.shape[0], sim)
        if kernel is not None:
            from .kernels import run_compiled

            out = run_compiled(kernel[0], cm, kernel[1], X0, sim)
        elif cm.system.model.system.continuous:
            # Not under a wall-clock limit: the kernels do not look at the clock inside a
            # mode, and --time-limit promises to stop there.
            strict = budget is not None and budget.deadline is not None
            out = _run_continuous(cm, X0, sim, budget, handoff=sim.backend == "auto" and not strict)
        else:
            out = _run_discrete(cm, X0, sim)
        fin = out["cause"] <= NOOP
        if fin.any():
            out["cost"][fin] += cm.system.mode_cost(out["x"][fin])
    return Outcome(**out)


def _kernel_for(cm: CompiledMode, B: int, sim: SimSettings):
    """(module, mode index) when this batch should run on the compiled kernels."""
    if sim.backend == "numpy" or not cm.system.model.system.continuous:
        return None
    if sim.backend == "auto" and B < (COMPILED_MIN_AFFINE if cm.affine is not None else COMPILED_MIN_BATCH):
        return None
    return _compiled(cm)


def _compiled(cm: CompiledMode):
    """(module, mode index) of the compiled kernels, or None when the model has none."""
    k = cm.system.mode_index.get(cm.mode.key)
    if k is None:
        return None
    module = cm.system.kernels
    return None if module is None else (module, k)


def _on_surface(cm: CompiledMode, Y: np.ndarray, m: np.ndarray, tol: float) -> np.ndarray:
    """Rows within ``tol`` (relative to the state) of the interrupt surface, by |m| / |grad m|."""
    n = cm.layout.n
    grad2 = np.zeros(Y.shape[0])
    h = 1e-30
    for i in range(n):
        V = np.zeros_like(Y, dtype=complex)
        V[:, i] = 1j * h
        g = np.imag(cm.level(Y + V)) / h
        grad2 += g * g
    scale = tol * (1.0 + np.linalg.norm(Y[:, :n], axis=1))
    return np.abs(m) <= scale * np.sqrt(grad2) + 1e-300


def entry_inside(cm: CompiledMode, Y: np.ndarray, tol: float) -> np.ndarray:
    """Whether the interrupt counts as true at entry (design §3, right-limit rule)."""
    holds = cm.holds(Y)
    m = cm.level(Y)
    surface = np.isfinite(m) & _on_surface(cm, Y, m, tol)
    if surface.any():
        rate = cm.level_rate(Y[surface])
        holds = holds.copy()
        holds[surface] = rate > 0
    return holds


def _flow_for(cm: CompiledMode, sim: SimSettings):
    key = (sim.time_limit, sim.rtol, sim.atol, sim.max_step)
    flow = cm.flows.get(key)  # e^{Mh} and the eigen-decomposition are worth keeping
    if flow is None:
        if cm.affine is not None:
            flow = AffineFlow(cm.affine, sim.time_limit)
        else:
            flow = RungeKuttaFlow(cm.field, sim.rtol, sim.atol, sim.max_step, t_col=cm.layout.n)
        cm.flows[key] = flow
    return flow


def _hermite_peak(m0, m1, d0, d1, h):
    """Interior maximum of the cubic Hermite interpolant of the margin on [0, h].

    Returns (s_peak, value); s_peak is NaN where the cubic has no interior maximum.
    """
    # p(u) on u in [0, 1]: p = m0 H00 + h d0 H10 + m1 H01 + h d1 H11
    a = 2 * m0 + h * d0 - 2 * m1 + h * d1  # u^3
    b = -3 * m0 - 2 * h * d0 + 3 * m1 - h * d1  # u^2
    c = h * d0  # u
    disc = b * b - 3 * a * c
    s_peak = np.full(m0.shape, np.nan)
    val = np.full(m0.shape, -np.inf)
    # Roots of p'(u) = 3a u^2 + 2b u + c by the cancellation-free formula: a margin that is
    # quadratic in time (x2^2 < eps on a straight line) has a ~ 1e-17, not 0, and
    # (-b + sqrt(disc)) / (3a) then put the peak anywhere, missing a narrow crossing.
    with np.errstate(all="ignore"):
        q = -(b + np.where(b >= 0, 1.0, -1.0) * np.sqrt(np.maximum(disc, 0)))
        roots = (q / (3 * a), c / q)
    for u in roots:
        second = 6 * a * u + 2 * b
        ok = (disc >= 0) & (u > 0) & (u < 1) & (second < 0) & np.isfinite(u)
        pu = ((a * u + b) * u + c) * u + m0
        better = ok & (pu > val)
        s_peak = np.where(better, u * h, s_peak)
        val = np.where(better, pu, val)
    return s_peak, val


def _interior_hit(cm: CompiledMode, seg, rows, m0, m1, d0, d1, h, tol_t):
    """A time s in (0, h) for each of ``rows`` of the step ``seg`` where the interrupt
    holds inside the step (NaN: none).

    First the peak of the cubic Hermite interpolant of the margin (exact for a margin
    quadratic in time).  A kinked margin, such as min(x - 0.999, 1.001 - x) of the narrow
    band ``x > 0.999 and x < 1.001``, fits no cubic: its Hermite peak lands outside the
    band and the crossing was missed.  So where the margin rises at the start and falls at
    the end, the peak is then bracketed by the sign of the margin's rate, probing where
    the end tangents meet (the kink itself for a piecewise-linear margin), until the
    tangents bound the margin below zero (exact for a concave margin).
    """
    s_hit = np.full(m0.shape, np.nan)
    s_pk, _ = _hermite_peak(m0, m1, d0, d1, h)
    has = np.nonzero(np.isfinite(s_pk))[0]
    if has.size:
        ins = cm.holds(seg.at(rows[has], s_pk[has]))
        s_hit[has[ins]] = s_pk[has][ins]
    idx = np.nonzero(np.isnan(s_hit) & (d0 > 0) & (d1 < 0))[0]
    lo, hi = np.zeros(idx.size), h[idx].copy()
    mlo, mhi, dlo, dhi = m0[idx], m1[idx], d0[idx], d1[idx]
    for _ in range(60):
        with np.errstate(all="ignore"):
            meet = (mhi - mlo + dlo * lo - dhi * hi) / (dlo - dhi)
            live = (mlo + dlo * (meet - lo) >= 0) & (hi - lo > tol_t[idx])
        if not live.any():
            break
        idx, lo, hi, mlo, mhi, dlo, dhi, meet = (a[live] for a in (idx, lo, hi, mlo, mhi, dlo, dhi, meet))
        w = hi - lo
        s = np.clip(np.where(np.isfinite(meet), meet, lo + 0.5 * w), lo + 0.25 * w, hi - 0.25 * w)
        Ys = seg.at(rows[idx], s)
        ins = cm.holds(Ys)
        with np.errstate(all="ignore"):
            ms, ds = cm.level(Ys), cm.level_rate(Ys)
        s_hit[idx[ins]] = s[ins]
        up = ds > 0
        lo, mlo, dlo = np.where(up, s, lo), np.where(up, ms, mlo), np.where(up, ds, dlo)
        hi, mhi, dhi = np.where(up, hi, s), np.where(up, mhi, ms), np.where(up, dhi, ds)
        keep = ~ins & (ds != 0) & np.isfinite(ms) & np.isfinite(ds)
        idx, lo, hi, mlo, mhi, dlo, dhi = (a[keep] for a in (idx, lo, hi, mlo, mhi, dlo, dhi))
    return s_hit


def _refine(cm: CompiledMode, seg, rows, lo, hi, m_lo, m_hi, tol_t, newton=None):
    """Shrink [lo, hi] (interrupt false at lo, true at hi) to the event time, for each of
    ``rows`` of the step ``seg``.

    Newton on the margin with its exact time derivative (L_f g by the complex step),
    kept inside the bracket; regula falsi when Newton leaves it, and bisection whenever
    the bracket failed to halve, so step-function guards (grid cells) converge too.  The
    interrupt itself, not the margin's sign, decides which end moves, so the result
    always satisfies it.
    """
    # A first Newton step from the step's end, where the margin's rate is already known.
    newton = np.full(lo.shape, np.nan) if newton is None else newton
    # Newton steps are exempt from the halving rule: near the root they shrink the bracket
    # from one side only, then the closing step below crosses it.
    stale = np.zeros(lo.shape, dtype=np.int8)
    for _ in range(200):
        width = hi - lo
        open_ = width > tol_t
        if not open_.any():
            break
        idx = np.nonzero(open_)[0]
        ml, mh, w, l, h = m_lo[idx], m_hi[idx], width[idx], lo[idx], hi[idx]
        with np.errstate(all="ignore"):
            secant = l + w * ml / (ml - mh)
        s = np.where(np.isfinite(secant) & (ml < 0) & (mh > 0), secant, l + 0.5 * w)
        nt = newton[idx]
        use_newton = np.isfinite(nt) & (nt > l) & (nt < h)
        s = np.where(use_newton, nt, s)
        s = np.where(~use_newton & (stale[idx] >= 2), l + 0.5 * w, s)
        s = np.clip(s, l + 0.25 * tol_t[idx], h - 0.25 * tol_t[idx])
        Ys = seg.at(rows[idx], s)
        inside = cm.holds(Ys)
        ms = cm.level(Ys)
        with np.errstate(all="ignore"):
            ds = cm.level_rate(Ys)
            newton[idx] = s - ms / ds
        new_w = np.where(inside, s - l, h - s)
        stale[idx] = np.where(use_newton, 0, np.where(new_w > 0.5 * w, stale[idx] + 1, 0))
        il, ih = idx[~inside], idx[inside]
        lo[il], m_lo[il] = s[~inside], ms[~inside]
        hi[ih], m_hi[ih] = s[inside], ms[inside]
        # Newton converges to the root from one side: step just across it to close.
        near = np.abs(newton[idx] - s) < 0.5 * tol_t[idx]
        if near.any():
            k = idx[near]
            newton[k] = np.where(inside[near], s[near] - 0.5 * tol_t[k], s[near] + 0.5 * tol_t[k])
    return hi


def _polish(cm: CompiledMode, flow, Y, hi, h, tol_t, F0, Ye):
    """The event state from a fresh step of DOP853 from Y (field F0), not the dense output.

    The dense output, on which the event was located at ``hi`` (its state ``Ye``), is
    accurate to about rtol; a step of the method itself to far better (the old way, and
    what sensitivities by finite differences need).  So: a fresh step to hi; if the
    interrupt holds there and Newton on its margin puts the crossing within tol_t, that
    is the end.  Else one Newton step on that margin, just past the crossing (inside the
    step taken): the state there is the fresh one moved along the field, to first order
    when the move is below POLISH_TAYLOR of the step (its remainder is then below
    rounding), else by another fresh step; it ends the mode if the interrupt holds there.
    Else the fresh state at hi if it holds; else the dense state, where it does.
    """
    with np.errstate(all="ignore"):
        Y1 = flow.fresh_step(Y, hi, F0)
        fin1 = np.all(np.isfinite(Y1), axis=1)
        in1 = cm.holds(Y1) & fin1
        F1 = cm.field(Y1)
        m1 = cm.level(Y1)
        d1 = np.imag(cm.level(Y1 + 1e-30j * F1)) / 1e-30  # cm.level_rate with F1 at hand
        s1 = hi - m1 / d1
        out = Ye.copy()
        done = in1 & (np.abs(s1 - hi) <= tol_t)
        out[done] = Y1[done]
        s2 = s1 + 0.5 * tol_t
        two = ~done & np.isfinite(s2) & (d1 > 0) & (s2 > 0) & (s2 <= h)
        if two.any():
            near = np.abs(s2 - hi)[two] <= POLISH_TAYLOR * h[two]
            Y2 = Y1[two] + (s2 - hi)[two, None] * F1[two]
            if not near.all():
                far = np.nonzero(two)[0][~near]
                Y2[~near] = flow.fresh_step(Y[far], s2[far], F0[far])
            in2 = cm.holds(Y2) & np.all(np.isfinite(Y2), axis=1)
            idx = np.nonzero(two)[0]
            out[idx[in2]] = Y2[in2]
            done[idx[in2]] = True
        rest = ~done & in1
        out[rest] = Y1[rest]
    return out


def _break_bits(cm: CompiledMode, Y: np.ndarray) -> np.ndarray:
    X = Y[:, : cm.layout.n]
    U = cm.law(X)
    bits = np.zeros(Y.shape[0], dtype=np.int64)
    for i, test in enumerate(cm.break_tests):
        bits |= np.asarray(test(X, U, None), dtype=np.int64) << i
    return bits


def _cut_at_breaks(cm: CompiledMode, seg, Ya, Y1, h, event_tol):
    """End a step where a condition of the running cost changes, and relock it.

    During a step every condition of the running cost reads its branch from lock columns
    of the state, so the integrand is smooth there; an integrand that jumps inside a step
    fools the error estimate (DOP853 has negative weights: a positive cost can come out
    negative).  After the step, the conditions are evaluated at its end and at
    BREAK_SAMPLES interior points of the step's cubic Hermite interpolant, so entering and
    leaving within a step is seen (features thinner than 1/BREAK_SAMPLES of a step can be
    missed: simulate.max_step bounds the step for that).  Where one differs from the lock,
    the step is cut at the change, found by bisection to max(event_tol, 1e-9), and the
    next step starts there locked to the new branch.  The error is at most jump x width.
    Returns (Y1, h, the rows cut).
    """
    lock_cols = list(cm.layout.lock_cols)
    lock = _pack(Ya[:, lock_cols])
    finite = np.all(np.isfinite(Y1), axis=1)
    hi = h.copy()
    changed = (_break_bits(cm, Y1) != lock) & finite
    # Look inside the step on the cubic Hermite interpolant of the state (the field at both
    # ends is the step's first and last stage); the change itself is then located on the
    # dense output.
    F0 = seg.f0 if seg.f0 is not None else cm.field(Ya)
    F1 = seg.f1 if seg.f1 is not None else cm.field(Y1)
    for frac in np.linspace(1.0, 0.0, BREAK_SAMPLES + 2)[1:-1]:
        u = frac
        h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
        Yu = h00 * Ya + (h10 * h)[:, None] * F0 + h01 * Y1 + (h11 * h)[:, None] * F1
        earlier = (_break_bits(cm, Yu) != lock) & finite
        hi = np.where(earlier, frac * h, hi)
        changed |= earlier
    flip = np.nonzero(changed)[0]
    Y1 = Y1.copy()
    if flip.size:
        lo = np.zeros(flip.size)
        hi = hi[flip]
        # To 1e-9 at most: the cost error is the jump times this width.
        tol = max(event_tol, 1e-9) * (1.0 + Ya[flip, cm.layout.n])
        start = lock[flip]
        for _ in range(200):
            open_ = hi - lo > tol
            if not open_.any():
                break
            mid = 0.5 * (lo + hi)
            same = _break_bits(cm, seg.at(flip, mid)) == start
            lo = np.where(open_ & same, mid, lo)
            hi = np.where(open_ & ~same, mid, hi)
        h = h.copy()
        Y1[flip] = seg.at(flip, lo)
        h[flip] = lo
        new = _break_bits(cm, seg.at(flip, hi))
        Y1[np.ix_(flip, lock_cols)] = _unpack(new, len(lock_cols))
    keep = np.setdiff1d(np.arange(Y1.shape[0]), flip)
    if keep.size:
        Y1[np.ix_(keep, lock_cols)] = _unpack(_break_bits(cm, Y1[keep]), len(lock_cols))
    return Y1, h, flip


def _pack(bits: np.ndarray) -> np.ndarray:
    out = np.zeros(bits.shape[0], dtype=np.int64)
    for i in range(bits.shape[1]):
        out |= (bits[:, i] > 0.5).astype(np.int64) << i
    return out


def _unpack(bits: np.ndarray, count: int) -> np.ndarray:
    return np.stack([((bits >> i) & 1).astype(float) for i in range(count)], axis=1)


def _run_continuous(cm: CompiledMode, X0: np.ndarray, sim: SimSettings, budget=None, handoff=False) -> dict:
    # handoff: the rows still running after HANDOFF_STEPS steps go to the compiled kernels.
    B, n = X0.shape
    lay = cm.layout
    out = _new_outcome(B, n)
    Y = np.zeros((B, lay.width))
    Y[:, :n] = X0
    if lay.lock_cols:
        with np.errstate(all="ignore"):
            Y[:, list(lay.lock_cols)] = _unpack(_break_bits(cm, Y), len(lay.lock_cols))
    bad = ~np.all(np.isfinite(X0), axis=1)
    out["cause"][bad] = NAN
    out["x"][bad] = X0[bad]
    inside = np.zeros(B, dtype=bool)
    inside[~bad] = entry_inside(cm, Y[~bad], sim.event_tol * 1e3)
    if cm.edge:
        armed = ~inside
    else:
        armed = np.ones(B, dtype=bool)
        noop = inside & ~bad
        out["cause"][noop] = NOOP
        out["x"][noop] = X0[noop]
        out["cost"][noop] = 0.0
        bad |= noop
    rows = np.nonzero(~bad)[0]
    if rows.size == 0:
        return out
    flow = _flow_for(cm, sim)
    Ya, armed = Y[rows], armed[rows]
    T = sim.time_limit
    h_try = flow.first_step(Ya, np.full(rows.size, T))
    ma = cm.level(Ya)
    da = cm.level_rate(Ya)
    rk = isinstance(flow, RungeKuttaFlow)
    stiff_run = np.zeros(rows.size, dtype=np.int64)
    F0 = None  # field(Ya) from the last stage of the previous step (Runge-Kutta)
    for step in range(MAX_STEPS):
        if budget is not None and budget.reason() is not None:
            _finish(out, rows, Ya, DEADLINE, lay, None)
            return out
        if handoff and step == HANDOFF_STEPS and (kernel := _compiled(cm)) is not None:
            from .kernels import run_compiled

            for key, value in run_compiled(kernel[0], cm, kernel[1], X0[rows], sim).items():
                out[key][rows] = value
            return out
        t = Ya[:, n]
        Y1, h, h_try, seg = flow.step(Ya, h_try, T - t, F0, segment=True)
        F1 = seg.f1
        fault = flow.fault if rk else np.zeros(rows.size, dtype=np.int8)
        if rk:
            stiff_run = np.where(flow.hlamb > STIFF_HLAMB, stiff_run + 1, 0)
        if cm.break_tests:
            Y1, h, flip = _cut_at_breaks(cm, seg, Ya, Y1, h, sim.event_tol)
            if flip.size and F1 is not None:  # a cut step ends elsewhere, on a new branch
                F1 = F1.copy()
                F1[flip] = cm.field(Y1[flip])
        with np.errstate(all="ignore"):
            m1 = cm.level(Y1)
            d1 = cm.level_rate(Y1)
        hold1 = cm.holds(Y1)
        finite = np.all(np.isfinite(Y1), axis=1)
        hit = armed & hold1 & finite
        right = np.where(hit, h, np.nan)
        # A crossing that enters and leaves within this step: look at the interior peak.
        quiet = armed & ~hold1 & finite
        if quiet.any():
            q = np.nonzero(quiet)[0]
            s_in = _interior_hit(cm, seg, q, ma[q], m1[q], da[q], d1[q], h[q],
                                 sim.event_tol * (1.0 + Ya[q, n]))
            found = np.isfinite(s_in)
            right[q[found]] = s_in[found]
            hit[q[found]] = True
        singular = fault == STEP_SINGULAR
        done_nan = ~finite & ~singular
        diverged = finite & ~hit & (np.max(np.abs(Y1[:, :n]), axis=1) > sim.divergence)
        timeout = finite & ~hit & ~diverged & (Y1[:, n] >= T * (1 - 1e-15))
        stiff = finite & ~hit & ~diverged & ~timeout & (stiff_run >= STIFF_RUN) & (step >= STIFF_MIN_STEPS)
        if hit.any():
            k = np.nonzero(hit)[0]
            lo = np.zeros(k.size)
            hi = right[k].copy()
            Yhi = seg.at(k, hi) if np.any(hi < h[k]) else Y1[k]
            m_hi = cm.level(Yhi)
            tol_t = sim.event_tol * (1.0 + Ya[k, n])
            with np.errstate(all="ignore"):
                first = np.where(hi < h[k], np.nan, h[k] - m1[k] / d1[k])
            hi = _refine(cm, seg, k, lo, hi, ma[k].copy(), m_hi, tol_t, first)
            Ye = seg.at(k, hi)
            if rk:
                Ye = _polish(cm, flow, Ya[k], hi, h[k], tol_t, seg.f0[k], Ye)
            _finish(out, rows[k], Ye, INTERRUPT, lay, cm)
        for mask, cause in ((done_nan, NAN), (singular, SINGULAR), (diverged, DIVERGED), (timeout, TIME_LIMIT),
                            (stiff, STIFF)):
            if mask.any():
                src = Ya if cause in (NAN, SINGULAR) else Y1
                _finish(out, rows[mask], src[mask], cause, lay, None)
        if cm.edge:
            armed = armed | (~hold1 & finite)
        keep = ~(hit | done_nan | singular | diverged | timeout | stiff)
        if not keep.any():
            return out
        rows, Ya, armed, h_try = rows[keep], Y1[keep], armed[keep], h_try[keep]
        ma, da, stiff_run = m1[keep], d1[keep], stiff_run[keep]
        F0 = None if F1 is None else F1[keep]
    _finish(out, rows, Ya, STEP_LIMIT, lay, None)
    return out


def _finish(out: dict, rows, Y, cause: int, lay, cm: CompiledMode | None) -> None:
    n = lay.n
    out["x"][rows] = Y[:, :n]
    out["tau"][rows] = Y[:, n]
    out["cause"][rows] = cause
    if cause == INTERRUPT:
        out["cost"][rows] = Y[:, lay.cost_col] if lay.cost_col is not None else 0.0
        out["rate"][rows] = cm.level_rate(Y)
    else:
        out["cost"][rows] = np.inf


def _run_discrete(cm: CompiledMode, X0: np.ndarray, sim: SimSettings) -> dict:
    B, n = X0.shape
    sysc = cm.system
    model = sysc.model
    out = _new_outcome(B, n)
    clocks = model.system.clocks
    C = np.zeros((B, len(clocks)))
    X = X0.copy()
    hold0 = np.asarray(cm.guard(X, cm.law(X) if cm.uses_input else None, C), dtype=bool)
    cost = np.zeros(B)
    if cm.edge:
        armed = ~hold0
        active = np.ones(B, dtype=bool)
    else:
        armed = np.ones(B, dtype=bool)
        out["cause"][hold0] = NOOP
        out["x"][hold0] = X0[hold0]
        out["cost"][hold0] = 0.0
        active = ~hold0
    limit = int(sim.time_limit)
    rows = np.nonzero(active)[0]
    X, C, armed = X[rows], C[rows], armed[rows]
    for _ in range(limit):
        if rows.size == 0:
            return out
        U = cm.law(X)
        Xn = np.asarray(sysc.flow(X, U, None), dtype=float)
        step_cost = sysc.running(Xn, U, None) if sysc.running is not None else 0.0
        cost_rows = cost[rows] + np.asarray(step_cost, dtype=float)
        C = C.copy()
        for k, clock in enumerate(clocks):
            if clock.kind == "steps":
                C[:, k] += 1
            elif clock.kind == "distance":
                d = Xn[:, list(clock.coords)] - X[:, list(clock.coords)]
                C[:, k] += np.sqrt(np.sum(d * d, axis=1))
        cost[rows] = cost_rows
        finite = np.all(np.isfinite(Xn), axis=1)
        Un = cm.law(Xn) if cm.uses_input else None
        hold = np.asarray(cm.guard(Xn, Un, C), dtype=bool) & finite
        hit = armed & hold
        diverged = finite & ~hit & (np.max(np.abs(Xn), axis=1) > sim.divergence)
        steps = C[:, 0]
        for mask, cause in ((hit, INTERRUPT), (~finite, NAN), (diverged, DIVERGED)):
            if mask.any():
                r = rows[mask]
                out["x"][r] = Xn[mask] if cause != NAN else X[mask]
                out["tau"][r] = steps[mask]
                out["cause"][r] = cause
                out["cost"][r] = cost[r] if cause == INTERRUPT else np.inf
        armed = armed | ~hold
        keep = ~(hit | ~finite | diverged)
        rows, X, C, armed = rows[keep], Xn[keep], C[keep], armed[keep]
    if rows.size:
        out["x"][rows] = X
        out["tau"][rows] = C[:, 0]
        out["cause"][rows] = TIME_LIMIT
        out["cost"][rows] = np.inf
    return out


def sample_segment(cm: CompiledMode, x: np.ndarray, tau: float, sim: SimSettings, per_step: int = 8) -> np.ndarray:
    """States along one mode from x for a duration tau, for plots: (K, n), x first.

    Continuous modes are sampled at every integrator step and ``per_step`` points inside
    it; discrete modes at every step.
    """
    n = x.size
    pts = [np.array(x, dtype=float)]
    with np.errstate(all="ignore"):
        if not cm.system.model.system.continuous:
            X = x[None, :].astype(float)
            for _ in range(int(round(tau))):
                X = np.asarray(cm.system.flow(X, cm.law(X), None), dtype=float)
                pts.append(X[0].copy())
            return np.array(pts)
        if tau <= 0:
            return np.array(pts)
        flow = _flow_for(cm, sim)
        Y = np.zeros((1, cm.layout.width))
        Y[0, :n] = x
        h_try = flow.first_step(Y, np.array([tau]))
        for _ in range(MAX_STEPS):
            t = Y[0, n]
            if t >= tau * (1 - 1e-12):
                break
            Y1, h, h_try = flow.step(Y, h_try, np.array([tau - t]))
            fr = np.linspace(0, 1, per_step + 1)[1:-1]
            inner = flow.advance(np.repeat(Y, fr.size, axis=0), fr * h[0])
            pts.extend(inner[:, :n])
            pts.append(Y1[0, :n].copy())
            Y = Y1
            if not np.all(np.isfinite(Y1)):
                break
    return np.array(pts)
