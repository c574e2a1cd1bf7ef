"""Obstacles and grids for the tapes: helpers of the compiled core, called by address.

A tape's ``sdist``, ``sdist_rate`` and ``grid`` instructions call these C functions
(``HELPERS``: compiled once, like the core's entry points, and kept as object files by
objects.py); their tables of numbers live in the calling function's constant vector, so a
wall moved is data, not code.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import types

from .model_calls import jit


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


def sdist_c(x, y, p):
    m = int(p[0])
    T = numba.carray(p, 1 + 5 * m)
    return _sdist_parts(x, y, T, 0)[0]


def sdist_rate_c(x, y, dx, dy, p):
    m = int(p[0])
    T = numba.carray(p, 1 + 5 * m)
    s, qx, qy = _sdist_parts(x, y, T, 0)
    gx, gy = x - qx, y - qy
    nrm = max(math.hypot(gx, gy), 1e-300)
    sign = -1.0 if s < 0 else 1.0
    return sign * (gx * dx + gy * dy) / nrm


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


# The C functions a tape calls, by the name of its instruction: (signature, function).
_XY = types.float64(types.float64, types.float64, _P)
HELPERS = {"sdist": (_XY, sdist_c),
           "sdist_rate": (types.float64(types.float64, types.float64, types.float64, types.float64, _P), sdist_rate_c),
           "grid": (_XY, grid_c)}
