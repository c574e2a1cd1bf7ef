"""The ``learn { }`` and ``simulate { }`` blocks: a schema per key, checked with spans."""

from __future__ import annotations

import dataclasses

from ..base.errors import CheckError
from ..lang import ast
from .ir import NUM, Const, LearnSettings, SimSettings
from .start_set import check_starts
from .typecheck import Scope, lower, suggest

MIN_MERGE_TOL = 1e-15
# key -> (kind, lower bound, upper bound or choices)
LEARN_SCHEMA = {
    "horizon": ("int", 1, 10_000),
    "exactly": ("bool", None, None),
    "method": ("choice", None, ("q", "dp")),
    "alpha": ("alpha", None, None),
    "init": ("init", None, None),
    "interval": ("int", 0, 10**12),
    "epsilon": ("nonneg", None, None),
    "updates": ("int", 0, 10**12),
    "exploration": ("choice", None, ("uniform", "biased")),
    "confidence": ("unit", None, None),
    "prune": ("choice", None, ("none", "bound", "heuristic")),
    "beam": ("int", 1, 10**9),
    # Cells of sign(x) log(1 + |x|) <= 710 must fit an int64: 710 / 1e-15 < 2^63.
    "merge_tol": ("pos", MIN_MERGE_TOL, None),
    "max_states": ("int", 1, 10**10),
    "workers": ("int", 0, 1024),
    "seed": ("int", 0, 2**53),  # exact in the float a number literal is read as
    "starts": ("starts", None, None),
    "objective": ("choice", None, ("mean", "max")),
}
SIM_SCHEMA = {
    "time_limit": ("pos", None, None),
    "divergence": ("pos", None, None),
    "max_switches": ("int", 1, 10**9),
    "max_zero_length": ("int", 1, 10**9),
    "rtol": ("pos", None, 1.0),
    "atol": ("pos", None, None),
    "event_tol": ("pos", None, None),
    "graze_tol": ("pos", None, None),
    "semantics": ("choice", None, ("level", "edge")),
    "backend": ("choice", None, ("auto", "numpy", "numba")),
    "max_step": ("pos", None, None),
}
ALPHA_SCHEDULES = ("1/k", "1/sqrt(k)")
# key -> what it means, for people (the editor's hover; docs/settings.md's tables say the same)
MEANINGS = {
    "horizon": "at most N modes",
    "exactly": "exactly N modes (no early stop)",
    "method": "q (the paper's Q-learning) or dp (exact dynamic programming)",
    "alpha": 'learning rate: a number in (0, 1], or "1/k", "1/sqrt(k)" per pair',
    "init": "initial Q: pessimistic (above any cost), optimistic (0) or a number",
    "interval": "stationarity interval L (0, auto: 4 x the number of pairs)",
    "epsilon": "stationarity threshold epsilon",
    "updates": "update budget (0, auto: 200 per pair)",
    "exploration": "uniform, or biased (section 4) with confidence c in [0, 1)",
    "confidence": "the confidence c of biased exploration, in [0, 1)",
    "prune": "none, bound (provably safe) or heuristic (keep the best beam per depth)",
    "beam": "nodes kept per depth by heuristic pruning",
    "merge_tol": "merge tolerance (relative, absolute near 0)",
    "max_states": "stop past this many distinct states (best program so far kept)",
    "workers": "processes for large frontiers (0: one per core)",
    "seed": "the one random generator's seed",
    "starts": "learn over a set of starts: [[1, 1], [1.05, 0.95]] or box([0.9, 0.9], [1.1, 1.1], 64)",
    "objective": "over the starts: mean (the default) or max (worst case)",
    "time_limit": "per mode (model time, or steps); past it the mode ends in chi-infinity",
    "divergence": "a state beyond it ends in chi-infinity",
    "max_switches": "cap on the switches of repeat loops",
    "max_zero_length": "cap on zero-length modes in a row",
    "rtol": "Runge-Kutta relative tolerance",
    "atol": "Runge-Kutta absolute tolerance",
    "event_tol": "event times, relative to 1 + t",
    "graze_tol": "|L_f g| below this is a grazing switch",
    "semantics": "level or edge for every interrupt",
    "backend": "accepted for files written for mdl 0.1 and ignored",
    "max_step": "largest Runge-Kutta step",
}


def _err(message, node):
    return CheckError(message, node.span)


def _symbol(value) -> str | None:
    if isinstance(value, ast.String):
        return value.value
    if isinstance(value, ast.Name):
        return value.id
    if isinstance(value, ast.Bool):
        return "true" if value.value else "false"
    return None


def _number(value, scope: Scope, key: str) -> float:
    if isinstance(value, ast.String):
        raise _err(f"'{key}' takes a number, got a string", value)
    ir = lower(value, scope)
    if not isinstance(ir, Const) or ir.type != NUM:
        raise _err(f"'{key}' takes a number, got {ir.type}", value)
    return float(ir.value)


def _value(key: str, spec, value, scope: Scope, n: int):
    kind, lo, hi = spec
    if kind == "starts":
        return check_starts(value, scope, n)
    if kind == "choice":
        sym = _symbol(value)
        if sym not in hi:
            raise _err(f"'{key}' is one of {', '.join(hi)}", value)
        return sym
    if kind == "bool":
        sym = _symbol(value)
        if sym not in ("true", "false"):
            raise _err(f"'{key}' is true or false", value)
        return sym == "true"
    if kind == "alpha":
        sym = _symbol(value) if isinstance(value, ast.String) else None
        if sym is not None:
            if sym not in ALPHA_SCHEDULES:
                raise _err(f"'alpha' is a number in (0, 1] or one of {', '.join(ALPHA_SCHEDULES)}", value)
            return sym
        x = _number(value, scope, key)
        if not 0 < x <= 1:
            raise _err(f"'alpha' must be in (0, 1], got {x:g}", value)
        return repr(x)
    if kind == "init":
        sym = _symbol(value) if isinstance(value, (ast.String, ast.Name)) else None
        if sym in ("pessimistic", "optimistic"):
            return sym
        return repr(_number(value, scope, key))
    x = _number(value, scope, key)
    if kind == "int":
        if x != int(x):
            raise _err(f"'{key}' takes a whole number, got {x:g}", value)
        x = int(x)
        if x < lo:
            raise _err(f"'{key}' must be at least {lo}, got {x}", value)
    elif kind == "pos" and not x > 0:
        raise _err(f"'{key}' must be positive, got {x:g}", value)
    elif kind == "pos" and lo is not None and x < lo:
        raise _err(f"'{key}' must be at least {lo:g}, got {x:g}: finer than that, the merge cells of large states "
                   "are not whole numbers a machine integer can hold", value)
    elif kind == "nonneg" and not x >= 0:
        raise _err(f"'{key}' must not be negative, got {x:g}", value)
    elif kind == "unit" and not 0 <= x < 1:
        raise _err(f"'{key}' must be in [0, 1) (the paper: c never equals 1), got {x:g}", value)
    if hi is not None and x > hi:
        raise _err(f"'{key}' must be at most {hi:g}, got {x:g}", value)
    return x


def check_settings(blocks: list[ast.Settings], scope: Scope, system_kind: str, n: int):
    """Merge every ``learn`` and ``simulate`` block (later files override earlier ones);
    ``n`` is the size of the state (a start set's points have n components)."""
    found = {"learn": {}, "simulate": {}}
    where: dict[str, ast.Setting] = {}
    first: dict[tuple[str, str], ast.Settings] = {}
    for block in blocks:
        other = first.setdefault((block.span.file, block.kind), block)
        if other is not block:  # across files a later block overrides; in one file it is a slip
            raise _err(f"a second '{block.kind}' block in this file (the first is at {other.span}); "
                       f"put its settings in one", block)
        schema = LEARN_SCHEMA if block.kind == "learn" else SIM_SCHEMA
        here = set()
        for item in block.items:
            if item.key not in schema:
                other = SIM_SCHEMA if block.kind == "learn" else LEARN_SCHEMA
                if item.key in other:
                    where = "simulate" if block.kind == "learn" else "learn"
                    raise _err(f"'{item.key}' belongs in the '{where}' block", item)
                hint = suggest(item.key, schema)
                extra = f"; did you mean '{hint}'?" if hint else ""
                raise _err(f"unknown {block.kind} setting '{item.key}'{extra}", item)
            if item.key in here:
                raise _err(f"a second '{item.key}' in this block", item)
            here.add(item.key)
            found[block.kind][item.key] = _value(item.key, schema[item.key], item.value, scope, n)
            where[item.key] = item
    if "objective" in found["learn"] and found["learn"].get("starts") is None:
        raise _err("'objective' aggregates the costs over a start set: give 'starts' too "
                   "(e.g. starts: box([0.9, 0.9], [1.1, 1.1], 64))", where["objective"])
    learn = dataclasses.replace(LearnSettings(), **found["learn"])
    sim = SimSettings()
    if system_kind == "discrete" and "time_limit" not in found["simulate"]:
        found["simulate"]["time_limit"] = 10_000.0
    sim = dataclasses.replace(sim, **found["simulate"])
    return learn, sim
