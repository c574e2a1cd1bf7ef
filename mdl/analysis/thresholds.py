"""The thresholds of a program's interrupts: found, bounded, substituted, and written back.

A threshold is the constant side of a comparison ``lhs < c`` (or ``c > lhs``, any of
``< <= > >=``) reached from the root of an interrupt's condition through ``and``, ``or``
and ``not``; clocks are no exception (``dist >= 3``, ``t >= 1``, ``steps >= 4``).  Each
mode of the string gets its own copy of its interrupt's thresholds, so two uses of
``xi2[3]`` may end at different levels.  The model side (``Ir``) is what runs; the syntax
side (``ast``) is what ``mdl refine`` prints: the same traversal finds the same
comparisons in both, since the checker lowers ``and``/``or``/``not``/comparisons one for
one (and folds a constant side into one ``Const``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..lang import ast
from ..lang.parser import parse
from ..model.ir import NUM, Apply, ClockRef, Const, InterruptModel, Ir, Model, ModeModel, walk

ORDERS = ("<", "<=", ">", ">=")


@dataclass(frozen=True)
class Threshold:
    """One tunable number: the constant side of one comparison of one mode's interrupt.

    Attributes
    ----------
    position : int
        1-based position of the mode in the string.
    mode, interrupt : str
        The mode's name and its interrupt's key (``xi2[3]``).
    path : tuple of int
        Argument indices from the condition's root to the comparison.
    side : int
        Which operand of the comparison is the constant (0 left, 1 right).
    value : float
        The value in the program as given.
    lower, upper : float
        Bounds: the range the interrupt's family spans (a point for an interrupt that is
        not a family), or with ``free`` anything that keeps a clock's threshold >= 0.
    integer : bool
        A threshold over ``steps`` of a discrete system: whole numbers only.
    clock : str or None
        The clock compared (``t``, ``steps``, ``dist`` or a declared one), if any.
    """

    position: int
    mode: str
    interrupt: str
    path: tuple[int, ...]
    side: int
    value: float
    lower: float
    upper: float
    integer: bool
    clock: str | None

    @property
    def fixed(self) -> bool:
        return not self.lower < self.upper

    @property
    def label(self) -> str:
        return f"{self.position}:{self.interrupt}" + (f"#{'.'.join(map(str, self.path))}" if self.path else "")


def comparisons(ir: Ir, path: tuple[int, ...] = ()) -> list[tuple[tuple[int, ...], int, Apply]]:
    """(path, constant side, comparison) of every ordered comparison with one constant side."""
    if not isinstance(ir, Apply):
        return []
    if ir.op in ("and", "or", "not"):
        return [c for k, a in enumerate(ir.args) for c in comparisons(a, path + (k,))]
    if ir.op == "cmp" and ir.data in ORDERS:
        consts = [isinstance(a, Const) and a.type == NUM for a in ir.args]
        if consts.count(True) == 1:
            return [(path, consts.index(True), ir)]
    return []


def substitute(ir: Ir, values: dict[tuple[int, ...], tuple[int, complex]]) -> Ir:
    """``ir`` with the constant side of the comparison at each path set to a new value."""
    def go(node, path):
        if path in values:
            side, v = values[path]
            args = list(node.args)
            args[side] = Const(np.asarray(v), NUM)
            return Apply(node.op, tuple(args), node.type, node.data)
        if isinstance(node, Apply) and node.op in ("and", "or", "not"):
            return Apply(node.op, tuple(go(a, path + (k,)) for k, a in enumerate(node.args)), node.type, node.data)
        return node

    return go(ir, ())


def _clock_name(model: Model, cmp: Apply, side: int) -> str | None:
    other = cmp.args[1 - side]
    refs = [n for n in walk(other) if isinstance(n, ClockRef)]
    return model.system.clocks[refs[0].index].name if refs else None


def _family_values(model: Model, key: str, path: tuple[int, ...], side: int) -> list[float]:
    """The threshold at ``path`` in every member of ``key``'s family (itself if none)."""
    base = key.split("[", 1)[0]
    members = [xi for k, xi in model.interrupts.items() if k == key or k.startswith(base + "[")]
    out = []
    for xi in members:
        for p, s, c in comparisons(xi.cond):
            if p == path and s == side:
                out.append(float(c.args[s].value))
    return out


def find(model: Model, modes: tuple[ModeModel, ...], free: bool = False) -> tuple[Threshold, ...]:
    """Every threshold of every mode of the string, in string order."""
    found = []
    discrete = not model.system.continuous
    for pos, mode in enumerate(modes, start=1):
        xi = mode.interrupt
        for path, side, cmp in comparisons(xi.cond):
            value = float(cmp.args[side].value)
            clock = _clock_name(model, cmp, side)
            kinds = {model.system.clocks[n.index].kind for n in walk(cmp.args[1 - side]) if isinstance(n, ClockRef)}
            integer = discrete and kinds == {"steps"}
            if free:
                lo, hi = (0.0 if clock is not None else -math.inf), math.inf
            else:
                span = _family_values(model, xi.key, path, side) or [value]
                lo, hi = min(span), max(span)
            found.append(Threshold(pos, model.mode_name(mode), xi.key, path, side, value, lo, hi, integer, clock))
    return tuple(found)


def with_values(modes: tuple[ModeModel, ...], found: tuple[Threshold, ...], values) -> tuple[ModeModel, ...]:
    """The string with every threshold set to ``values`` (same order as ``found``).

    Each changed interrupt gets a key naming its values, so a compiled system caches the
    mode per point; a mode whose values are its own is the very same mode."""
    by_pos: dict[int, dict] = {}
    for th, v in zip(found, values):
        by_pos.setdefault(th.position, {})[th.path] = (th.side, v)
    out = []
    for pos, mode in enumerate(modes, start=1):
        subs = by_pos.get(pos)
        if not subs:
            out.append(mode)
            continue
        xi = mode.interrupt
        have = {path: float(cmp.args[side].value) for path, side, cmp in comparisons(xi.cond)}
        if all(not np.iscomplexobj(v) and float(v) == have.get(path) for path, (_, v) in subs.items()):
            out.append(mode)  # its own values: the mode itself, by its own name
            continue
        text = ",".join(repr(complex(v) if np.iscomplexobj(v) else float(v)) for _, v in subs.values())
        new = InterruptModel(f"{xi.key}@{text}", substitute(xi.cond, subs), xi.edge, xi.span)
        out.append(ModeModel(mode.law, new))
    return tuple(out)


# ---- the syntax side ------------------------------------------------------------------------
def declarations(model: Model) -> dict[str, ast.Interrupt]:
    """Every interrupt statement of the problem and its includes, by name."""
    found = {}
    for file, text in model.sources.items():
        for item in parse(text, file).items:
            if isinstance(item, ast.Interrupt):
                found[item.name] = item
    return found


def _ast_comparison(e, path: tuple[int, ...]):
    """The comparison node at ``path`` (the traversal of ``comparisons``), or None."""
    for k in path:
        if isinstance(e, ast.Binary) and e.op in ast.LOGICAL:
            e = (e.left, e.right)[k]
        elif isinstance(e, ast.Unary) and e.op == "not" and k == 0:
            e = e.operand
        else:
            return None
    return e if isinstance(e, ast.Binary) and e.op in ORDERS else None


def _replace(e, target, new):
    """``e`` with the node ``target`` (by identity) replaced by ``new``."""
    if e is target:
        return new
    if isinstance(e, ast.Binary):
        return dataclasses.replace(e, left=_replace(e.left, target, new), right=_replace(e.right, target, new))
    if isinstance(e, ast.Unary):
        return dataclasses.replace(e, operand=_replace(e.operand, target, new))
    return e


def _bind(e, names: dict[str, float]):
    """``e`` with the family indices ``names`` written as numbers."""
    if isinstance(e, ast.Name) and e.id in names:
        return ast.Number(names[e.id])
    if not dataclasses.is_dataclass(e) or isinstance(e, (ast.Number, ast.Bool, ast.String)):
        return e
    changes = {}
    for f in dataclasses.fields(e):
        if f.name == "span":
            continue
        v = getattr(e, f.name)
        if isinstance(v, tuple):
            nv = tuple(_bind(x, names) for x in v)
        elif dataclasses.is_dataclass(v):
            nv = _bind(v, names)
        else:
            continue
        changes[f.name] = nv
    return dataclasses.replace(e, **changes)


def condition_text(decl: ast.Interrupt, key: str, found: list[Threshold], values) -> ast.Expr | None:
    """The condition of interrupt ``key`` (a member of ``decl``) with its thresholds set to
    ``values``, as syntax; None where the syntax does not match the model's comparisons."""
    idx = key[len(decl.name) + 1:-1].split(",") if "[" in key else []
    cond = _bind(decl.cond, {f.name: float(v) for f, v in zip(decl.family, idx)})
    for th, v in zip(found, values):
        node = _ast_comparison(cond, th.path)
        if node is None:
            return None
        old = node.left if th.side == 0 else node.right
        cond = _replace(cond, old, ast.Number(float(v)))
    return cond


__all__ = ["Threshold", "comparisons", "condition_text", "declarations", "find", "substitute", "with_values"]
