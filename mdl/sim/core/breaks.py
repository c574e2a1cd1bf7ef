"""Running costs that jump: locked branches and steps cut where a condition changes.

During a Runge-Kutta step every condition of the running cost reads its branch from lock
columns of the state, so the integrand is smooth inside the step (DOP853 has negative
weights: a jump inside a step can make a positive cost negative).  After the step the
conditions are looked at inside it; where one changed, the step is cut there.
"""

from __future__ import annotations

from .model_calls import breaks, jit
from .dop853 import RK_STAGES, dense_build
from .constants import BREAK_SAMPLES, BREAK_TOL, LOCATE_ITERATIONS
from .within_step import dense_eval


@jit
def lock_differs(bits, y, first, nlock):
    # Whether the conditions (bits, 1.0/0.0) differ from the branches locked in y.
    for i in range(nlock):
        if (bits[i] != 0.0) != (y[first + i] > 0.5):
            return True
    return False


@jit
def set_lock(y, first, nlock, bits):
    for i in range(nlock):
        y[first + i] = 1.0 if bits[i] != 0.0 else 0.0


@jit
def cut_at_breaks(md, y, rk, h, n, w, locks, event_tol, Fd, ys, stalled):
    # End a step where a condition of the running cost changes, and relock it.  After
    # the step the conditions are evaluated at its end
    # and at BREAK_SAMPLES interior points of its cubic Hermite interpolant; where one
    # differs from the lock, the step is cut at the change (bisection on the dense output
    # to max(event_tol, BREAK_TOL)) and the next step starts there on the new branch.
    # Features thinner than 1/BREAK_SAMPLES of a step can be missed (simulate.max_step);
    # ``stalled``: the cuts before made no progress (a change within the cut tolerance of
    # the step's start is then not cut, see below).
    # ``rk`` is the Runge-Kutta step (its stages Ks, its end y1, scratch), ``locks`` the
    # lock columns (the first, their number, scratch bits for the conditions).
    # Returns (the step, whether the dense output is built in Fd); y1 is left at the
    # step's end with the lock columns set for the next step.
    Ks, y1, tmp = rk
    first, nlock, bits = locks
    hi = h
    breaks(md, y1, bits)
    changed = lock_differs(bits, y, first, nlock)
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
        if lock_differs(bits, y, first, nlock):
            hi = u * h
            changed = True
    if not changed:
        for i in range(nlock):
            y1[first + i] = y[first + i]
        return h, False
    dense_build(md, y, y1, h, Ks, w, Fd, tmp)  # y1 is still the step's own end
    lo = 0.0
    tol = max(event_tol, BREAK_TOL) * (1.0 + y[n])
    for _it in range(LOCATE_ITERATIONS):
        if hi - lo <= tol:
            break
        mid = 0.5 * (lo + hi)
        dense_eval(y, mid, h, Fd, w, n, ys)
        breaks(md, ys, bits)
        if not lock_differs(bits, y, first, nlock):
            lo = mid
        else:
            hi = mid
    if lo <= tol and stalled:
        # Cuts that made no progress, several in a row: the conditions chatter within
        # rounding (a state sliding along the edge of a wall, where the distance to it is
        # 0 or 1e-16 from one point to the next).  Cutting again would make no progress,
        # step after step, to the step limit; the step is kept whole instead, and the
        # branches are locked again from its end.
        breaks(md, y1, bits)
        set_lock(y1, first, nlock, bits)
        return h, True
    dense_eval(y, hi, h, Fd, w, n, ys)
    breaks(md, ys, bits)  # the new branches, just past the change
    dense_eval(y, lo, h, Fd, w, n, y1)
    set_lock(y1, first, nlock, bits)
    return lo, True
