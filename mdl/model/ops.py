"""The operations of the expression language on batched numpy values.

Every value here carries a leading batch axis: a scalar is shape (B,), a vector (B, n),
a matrix (B, n, m).  The checker folds constants with these same functions (B = 1) and the
compiler strings them together, so a constant and a computed value can never disagree.
"""

from __future__ import annotations

import numpy as np


def _lift(a: np.ndarray, rank: int) -> np.ndarray:
    """Append axes so a batched scalar (B,) broadcasts against a (B, n, ...) value."""
    while a.ndim < rank:
        a = a[..., None]
    return a


def _pair(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rank = max(a.ndim, b.ndim)
    return _lift(a, rank), _lift(b, rank)


def add(a, b):
    a, b = _pair(a, b)
    return a + b


def sub(a, b):
    a, b = _pair(a, b)
    return a - b


def div(a, b):
    a, b = _pair(a, b)
    return a / b


def power(a, b):
    a, b = _pair(a, b)
    return a**b


def scale(a, b):
    """Product where at least one side is a scalar."""
    a, b = _pair(a, b)
    return a * b


def matvec(a, v):
    return np.einsum("bij,bj->bi", a, v)


def matmat(a, b):
    return np.matmul(a, b)


def neg(a):
    return -a


def _real(a):
    # Comparisons and branch choices look at the real part, so the complex-step
    # derivative (mdl/sim/compile/closures.py) flows through conditionals unchanged.
    return a.real if np.iscomplexobj(a) else a


def compare(op: str, a, b):
    a, b = _pair(_real(a), _real(b))
    if op == "<":
        return a < b
    if op == "<=":
        return a <= b
    if op == ">":
        return a > b
    if op == ">=":
        return a >= b
    if op == "==":
        eq = a == b
        return eq.reshape(eq.shape[0], int(np.prod(eq.shape[1:]))).all(axis=1) if eq.ndim > 1 else eq
    ne = a != b
    return ne.reshape(ne.shape[0], int(np.prod(ne.shape[1:]))).any(axis=1) if ne.ndim > 1 else ne


def logical_and(a, b):
    return a & b


def logical_or(a, b):
    return a | b


def logical_not(a):
    return ~a


def cond(test, then, orelse):
    return np.where(_lift(test, max(then.ndim, orelse.ndim)), *_pair(then, orelse))


def stack(items):
    """``[a, b, c]``: scalars to a vector, vectors (rows) to a matrix."""
    return np.stack(np.broadcast_arrays(*items), axis=1)


def index(a, positions):
    """Static indexing; ``positions`` holds ints or (start, stop) slices, 0-based."""
    key = (slice(None),) + tuple(slice(p[0], p[1]) if isinstance(p, tuple) else p for p in positions)
    return a[key]


def _abs(a):
    return np.where(_real(a) < 0, -a, a) if np.iscomplexobj(a) else np.abs(a)


def _sign(a):
    return np.sign(_real(a))


def _floor(a):
    return np.floor(_real(a))


def _ceil(a):
    return np.ceil(_real(a))


def _atan2(y, x):
    y, x = _pair(y, x)
    if np.iscomplexobj(y) or np.iscomplexobj(x):
        yr, xr = _real(y), _real(x)
        yi, xi = np.imag(y), np.imag(x)
        return np.arctan2(yr, xr) + 1j * (xr * yi - yr * xi) / (xr**2 + yr**2)
    return np.arctan2(y, x)


def _minmax(pick_first_if, args):
    if len(args) == 1:  # reduce a vector
        a = args[0]
        idx = (np.argmin if pick_first_if == "<" else np.argmax)(_real(a), axis=1)
        return np.take_along_axis(a, idx[:, None], axis=1)[:, 0]
    out = args[0]
    for b in args[1:]:
        out, b = _pair(out, b)
        better = _real(b) < _real(out) if pick_first_if == "<" else _real(b) > _real(out)
        out = np.where(better, b, out)
    return out


# Below this a sum of squares has lost digits to underflow; above the square root of the
# largest float it has overflowed: there the norm is taken of the vector scaled by its
# largest component (an x0 of [1e200, 1e200] has norm 1.4e200, not inf).
NORM_TINY = 1e-290


def _norm(a):
    if a.ndim == 1:
        return _abs(a)
    axes = tuple(range(1, a.ndim))
    sq = np.sum(a * a, axis=axes)
    out = np.sqrt(sq)
    with np.errstate(all="ignore"):
        m = np.max(np.abs(_real(a)), axis=axes)
        bad = (~np.isfinite(_real(sq)) | (_real(sq) < NORM_TINY)) & np.isfinite(m) & (m > 0)
        if bad.any():
            k = np.nonzero(bad)[0]
            scaled = a[k] / _lift(m[k], a.ndim)
            out = out.copy()
            out[k] = m[k] * np.sqrt(np.sum(scaled * scaled, axis=axes))
    return out


def _dot(a, b):
    return np.sum(a * b, axis=1)


def _clamp(x, lo, hi):
    return _minmax(">", [_minmax("<", [x, hi]), lo])


def _sum(a):
    return np.sum(a, axis=tuple(range(1, a.ndim))) if a.ndim > 1 else a


ELEMENTWISE = {
    "sin": np.sin,
    "cos": np.cos,
    "tan": np.tan,
    "exp": np.exp,
    "log": np.log,
    "sqrt": np.sqrt,
    "tanh": np.tanh,
    "abs": _abs,
    "sign": _sign,
    "floor": _floor,
    "ceil": _ceil,
}

FUNCTIONS = {
    **{name: (lambda f: (lambda a: f(a)))(f) for name, f in ELEMENTWISE.items()},
    "atan2": _atan2,
    "min": lambda *args: _minmax("<", list(args)),
    "max": lambda *args: _minmax(">", list(args)),
    "norm": _norm,
    "dot": _dot,
    "clamp": _clamp,
    "sum": _sum,
}


def grid_lookup(cells: np.ndarray, p):
    """``maze[p]``: true where the nearest cell to p is a wall or lies off the map."""
    p = _real(p)
    ix = np.rint(p[:, 0])
    iy = np.rint(p[:, 1])
    w, h = cells.shape
    ok = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h) & np.isfinite(ix) & np.isfinite(iy)
    out = np.ones(p.shape[0], dtype=bool)
    out[ok] = cells[ix[ok].astype(np.intp), iy[ok].astype(np.intp)]
    return out


_EDGE_CACHE: dict[int, tuple] = {}


def _edges(polygons):
    """All edges of all polygons as arrays, with the first edge index of each polygon."""
    key = id(polygons)
    hit = _EDGE_CACHE.get(key)
    if hit is not None and hit[0] is polygons:
        return hit[1]
    a = np.concatenate([np.asarray(poly, dtype=float) for poly in polygons])
    b = np.concatenate([np.roll(np.asarray(poly, dtype=float), -1, axis=0) for poly in polygons])
    starts = np.cumsum([0] + [len(poly) for poly in polygons[:-1]])
    owner = np.repeat(np.arange(len(polygons)), [len(poly) for poly in polygons])
    d = b - a
    seg = np.maximum(np.sum(d * d, axis=1), 1e-300)
    dy_safe = np.where(b[:, 1] != a[:, 1], b[:, 1] - a[:, 1], 1.0)
    edges = (a[:, 0], a[:, 1], b[:, 0], b[:, 1], d[:, 0], d[:, 1], seg, dy_safe, starts, owner)
    _EDGE_CACHE[key] = (polygons, edges)
    return edges


def signed_distance(polygons, p):
    """Signed distance to the union of polygons: negative inside any of them.

    All edges of all polygons are handled at once as (B, E) arrays.  For a complex ``p``
    (the complex step of mdl/sim/compile/closures.py ``jvp``) the imaginary part carries the exact
    directional derivative, the gradient of the distance to the nearest boundary point.
    """
    x1, y1, x2, y2, dx, dy, seg, dy_safe, starts, owner = _edges(polygons)
    pr = _real(p)
    x, y = pr[:, :1], pr[:, 1:2]
    t = np.clip(((x - x1) * dx + (y - y1) * dy) / seg, 0.0, 1.0)
    qx, qy = x1 + t * dx, y1 + t * dy
    d = np.hypot(x - qx, y - qy)
    crosses = ((y1 > y) != (y2 > y)) & (x < (x2 - x1) * (y - y1) / dy_safe + x1)
    inside_k = (np.add.reduceat(crosses.astype(np.int8), starts, axis=1) & 1).astype(bool)
    dist_k = np.minimum.reduceat(d, starts, axis=1)
    signed_k = np.where(inside_k, -dist_k, dist_k)
    rows = np.arange(pr.shape[0])
    k = np.argmin(np.where(np.isnan(signed_k), np.inf, signed_k), axis=1)
    out = signed_k[rows, k]
    if not np.iscomplexobj(p):
        return out
    e = np.argmin(np.where(owner[None, :] == k[:, None], d, np.inf), axis=1)
    gx, gy = pr[:, 0] - qx[rows, e], pr[:, 1] - qy[rows, e]
    norm = np.maximum(np.hypot(gx, gy), 1e-300)
    sign = np.where(inside_k[rows, k], -1.0, 1.0)
    slope = sign * (gx * np.imag(p[:, 0]) + gy * np.imag(p[:, 1])) / norm
    return out + 1j * slope


def inside(polygons, p):
    return _real(signed_distance(polygons, p)) < 0


def clearance(polygons, p):
    d = signed_distance(polygons, p)
    return np.where(_real(d) < 0, 0.0, d)


def apply(op: str, values: list, data=None):
    """Evaluate one model operation (see mdl/model/ir.py ``Apply``) on batched values."""
    return OPS[op](values, data)


# Every operation of the expression language (``Apply.op``), with the static operand
# ``data`` of its node: the comparison, the positions of an index, the function of a
# call (one of FUNCTIONS), the cells of a grid, the polygons of an obstacle.  The
# compiled form of each is in mdl/sim/compile/tape.py, and tests/test_tape.py checks the two
# agree for every entry of this table.
OPS = {
    "add": lambda v, d: add(v[0], v[1]),
    "sub": lambda v, d: sub(v[0], v[1]),
    "div": lambda v, d: div(v[0], v[1]),
    "pow": lambda v, d: power(v[0], v[1]),
    "scale": lambda v, d: scale(v[0], v[1]),
    "matvec": lambda v, d: matvec(v[0], v[1]),
    "matmat": lambda v, d: matmat(v[0], v[1]),
    "and": lambda v, d: logical_and(v[0], v[1]),
    "or": lambda v, d: logical_or(v[0], v[1]),
    "cmp": lambda v, d: compare(d, v[0], v[1]),
    "neg": lambda v, d: neg(v[0]),
    "not": lambda v, d: logical_not(v[0]),
    "cond": lambda v, d: cond(v[0], v[1], v[2]),
    "stack": lambda v, d: stack(v),
    "index": lambda v, d: index(v[0], d),
    "call": lambda v, d: FUNCTIONS[d](*v),
    "grid": lambda v, d: grid_lookup(d, v[0]),
    "inside": lambda v, d: inside(d, v[0]),
    "clearance": lambda v, d: clearance(d, v[0]),
    "signed_distance": lambda v, d: signed_distance(d, v[0]),  # the margin of inside (model/margins.py)
}
