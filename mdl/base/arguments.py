"""The rules of arguments, each written once: types, whole and positive numbers, states.

A value of the wrong type is a ``TypeError`` that names the parameter and what it takes
(Python's convention), never an AttributeError from deep inside; a value of the right
type out of its range (a negative seed, a NaN start) is a ``UsageError`` (exit 2).  The
public API checks its arguments with these where they come in (mdl/api.py), and the
stages below check theirs with the same rules.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Sequence

import numpy as np

from .errors import UsageError


def kind(value) -> str:
    """What a value is, for a message: ``int``, ``list of str``, ``None``."""
    if value is None:
        return "None"
    name = type(value).__name__
    if isinstance(value, (list, tuple)) and value:
        inner = sorted({type(v).__name__ for v in value})
        return f"{name} of {' and '.join(inner[:3])}"
    return name


def expect(value, name: str, types, takes: str):
    """``value`` when it is one of ``types``; else a TypeError: '<name> must be <takes>'."""
    if not isinstance(value, types) or (isinstance(value, bool) and bool not in _tuple(types)):
        raise TypeError(f"{name} must be {takes}, got {kind(value)}")
    return value


def _tuple(types) -> tuple:
    return types if isinstance(types, tuple) else (types,)


def whole(value, name: str, low: int = 0, high: int | None = None) -> int:
    """A whole number from ``low`` (to ``high``): an int of any size (numpy's too)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a whole number, got {kind(value)}")
    if not isinstance(value, numbers.Integral) or value < low:
        raise UsageError(f"the {name} must be a whole number of at least {low}, got {value!r}")
    if high is not None and value > high:
        raise UsageError(f"the {name} must be at most {high:_}, got {value:_}")
    return int(value)


def positive(value, name: str, takes: str = "a positive finite number") -> float:
    """A finite number above zero (NaN, infinities, zero and below refused)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a number, got {kind(value)}")
    x = float(value)
    if not (math.isfinite(x) and x > 0):
        raise UsageError(f"the {name} must be {takes}, got {value!r}")
    return x


def state(value, n: int, name: str = "x0", what: str = "start state") -> np.ndarray:
    """A state of ``n`` finite components, as floats (``name`` the parameter, ``what``
    the state it is, in the messages)."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise TypeError(f"{name} must be a list of {n} numbers, got {kind(value)}")
    try:
        x = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a list of {n} numbers, got {kind(value)}") from None
    if x.shape != (n,):
        raise UsageError(f"the {what} has {x.size} components, the system has {n}")
    if not np.isfinite(x).all():
        raise UsageError(f"the {what} must be finite, got {x.tolist()}")
    return x


def path_like(value, name: str):
    """A path: a str or an ``os.PathLike``."""
    return expect(value, name, (str, os.PathLike), "a path (str or pathlib.Path)")


__all__ = ["expect", "kind", "path_like", "positive", "state", "whole"]
