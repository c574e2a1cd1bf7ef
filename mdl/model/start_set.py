"""``learn.starts``: a set of starts, checked against the state it starts.

Two forms, both expressions of constants::

    starts: [[1, 1], [1.05, 0.95]]            // explicit points, each a full state
    starts: box([0.9, 0.9], [1.1, 1.1], 64)   // 64 points uniform in the box (learn.seed)

The same checks serve the file and the command line (``--starts``), with positions.
"""

from __future__ import annotations

import numpy as np

from ..base.errors import CheckError, MdlError, Span, UsageError
from ..base.limits import limit, limit_hint
from ..lang import ast
from .ir import Const, StartSet
from .typecheck import Scope, lower

EXAMPLE = "e.g. [[1, 1], [1.05, 0.95]] or box([0.9, 0.9], [1.1, 1.1], 64)"


def _err(message: str, node) -> CheckError:
    return CheckError(message, node.span)


def _constant(e, scope: Scope, what: str) -> np.ndarray:
    if isinstance(e, ast.String):
        raise _err(f"{what} is a list of numbers, not a string ({EXAMPLE})", e)
    ir = lower(e, scope)
    if not isinstance(ir, Const) or ir.type.kind != "num":
        raise _err(f"{what} must be numbers, got {ir.type}", e)
    return np.asarray(ir.value, dtype=float)


def _point(e, scope: Scope, n: int, what: str) -> np.ndarray:
    """A state of n components: an n-vector (a number when n = 1)."""
    v = _constant(e, scope, what)
    if n == 1 and v.ndim == 0:
        v = v.reshape(1)
    if v.shape != (n,):
        k = v.shape[0] if v.ndim == 1 else 0
        got = ("a number" if v.ndim == 0 else f"{k} component{'s' * (k != 1)}" if v.ndim == 1
               else f"a {v.shape[0]}x{v.shape[1]} matrix")
        raise _err(f"{what} must be a state of {n} component{'s' * (n != 1)}, got {got}", e)
    return v


def _count_limit(k: int, node) -> None:
    if k > limit("starts"):
        raise _err(f"a start set of {k} starts is past the limit ({limit_hint('starts')})", node)


def _box(e: ast.Call, scope: Scope, n: int) -> StartSet:
    if len(e.args) != 3:
        raise _err(f"box takes three arguments, box(low, high, count), got {len(e.args)}", e)
    low = _point(e.args[0], scope, n, "the box's low corner")
    high = _point(e.args[1], scope, n, "the box's high corner")
    with np.errstate(over="ignore"):
        wide = np.flatnonzero(~np.isfinite(high - low))
    if wide.size:
        i = int(wide[0])
        raise _err(f"the box is too wide to draw from: its width in component {i + 1} "
                   f"({high[i]:.12g} - {low[i]:.12g}) is past the float range", e)
    empty = np.flatnonzero(low > high)
    if empty.size:
        i = int(empty[0])
        raise _err(f"the box is empty: its low corner is above its high one in component {i + 1} "
                   f"({low[i]:.12g} > {high[i]:.12g})", e)
    count = _constant(e.args[2], scope, "the box's count")
    if count.ndim or count != int(count) or count < 1:
        raise _err(f"the box's count is a whole number of at least 1, got {count:.12g}"
                   if count.ndim == 0 else "the box's count is a whole number, not a vector", e.args[2])
    _count_limit(int(count), e.args[2])
    return StartSet(low=low, high=high, count=int(count), span=e.span)


def check_starts(value, scope: Scope, n: int) -> StartSet:
    """The start set a ``starts:`` value gives, for a state of ``n`` components.

    Raises
    ------
    CheckError
        At the offending point or argument: a point of the wrong size, a value that is not
        a constant, an empty box, a count below 1 or past ``MDL_MAX_STARTS``.
    """
    if isinstance(value, ast.Call) and value.func == "box":
        return _box(value, scope, n)
    if not isinstance(value, ast.Vector):
        raise _err(f"'starts' is a list of points or a box ({EXAMPLE})", value)
    if not value.items:
        raise _err(f"'starts' needs at least one point ({EXAMPLE})", value)
    _count_limit(len(value.items), value)
    points = [_point(item, scope, n, f"start {i + 1}") for i, item in enumerate(value.items)]
    return StartSet(points=np.array(points, dtype=float).reshape(len(points), n), span=value.span)


def checked(starts: StartSet, n: int) -> StartSet:
    """A start set made in code (an array of points, or a StartSet) checked by the rules
    the file's is: points of n finite components, a box that is not empty or too wide, K
    within MDL_MAX_STARTS. UsageError (no position: there is no text)."""
    if starts.points is not None:
        p = np.asarray(starts.points, dtype=float)
        if p.ndim != 2 or p.shape[1] != n or p.shape[0] == 0:
            raise UsageError(f"starts must be points of {n} component{'s' * (n != 1)}, an array (K, {n}); got "
                             f"shape {p.shape}")
        if not np.isfinite(p).all():
            raise UsageError("starts must be finite (a start is NaN or infinite)")
        values = (p,)
    else:
        low, high = (np.asarray(v, dtype=float).reshape(-1) for v in (starts.low, starts.high))
        if low.shape != (n,) or high.shape != (n,) or not (np.isfinite(low).all() and np.isfinite(high).all()):
            raise UsageError(f"a box's corners are finite states of {n} component{'s' * (n != 1)}")
        with np.errstate(over="ignore"):
            if not np.isfinite(high - low).all() or (low > high).any():
                raise UsageError("the box is empty or too wide to draw from")
        if isinstance(starts.count, bool) or not isinstance(starts.count, (int, np.integer)) or starts.count < 1:
            raise UsageError(f"the box's count is a whole number of at least 1, got {starts.count!r}")
        values = ()
    if starts.size > limit("starts"):
        raise UsageError(f"a start set of {starts.size} starts is past the limit ({limit_hint('starts')})")
    return StartSet(points=values[0].copy(), span=starts.span) if values else starts


def starts_from_text(text: str, n: int, label: str = "--starts") -> StartSet:
    """A start set written on the command line (numbers only, no names of the file).

    The text is parsed as the value of a ``starts:`` setting and nothing else: a text
    that would close the block and add statements is an error, never a statement.

    Raises
    ------
    UsageError
        Positioned in the text (``--starts:1:5: error: ...`` with its caret), exit 2.
    """
    from ..lang.parser import parse

    source = "learn { starts: " + text + " }"
    shift = len("learn { starts: ")
    try:
        module = parse(source, file=label)
        items = module.items
        if len(items) != 1 or not isinstance(items[0], ast.Settings) or len(items[0].items) != 1:
            raise CheckError(f"{label} takes a start set only ({EXAMPLE})", Span(label, 1, 1, 1, 1 + len(text)))
        return check_starts(items[0].items[0].value, Scope({}, frozenset(), "in --starts", None), n)
    except MdlError as err:  # a syntax or check error: pointed into the text itself, a usage error
        sp = err.span
        if sp is not None and sp.file == label and sp.line == 1:
            sp = Span(label, 1, max(1, sp.column - shift), 1, max(2, min(sp.end_column - shift, len(text) + 1)))
        raise UsageError(err.message, sp, text) from None


__all__ = ["check_starts", "checked", "starts_from_text"]
