"""Named expressions (``let E = ...``): each lowered once, where it is written, and what
it reads kept, so that each use can be checked against what its place may read."""

from __future__ import annotations

from dataclasses import dataclass

from ..lang import ast
from .ir import ClockRef, InputRef, Ir, StateRef, walk

# What a let may read: its uses are checked against their own places.
LET_READS = frozenset(("state", "input", "clock"))


@dataclass(eq=False)
class LetSlot:
    """A ``let``: its statement, the scope it is lowered in (the file's names, never a
    family index of where it is used: a typecheck.Scope with ``LET_READS``), and its
    expression lowered on first use (``busy`` meanwhile: a let that reaches itself is a
    cycle), with the kinds of value it reads."""

    stmt: ast.Let
    scope: object
    ir: Ir | None = None
    busy: bool = False
    reads: frozenset = frozenset()


def lower_let(slot: LetSlot, lower) -> Ir:
    """A let's expression, lowered once by ``lower`` (typecheck's), where it is written:
    its errors point there."""
    if slot.ir is None:  # (a cycle is found at the use that closes it: typecheck._let)
        slot.busy = True
        try:
            ir = lower(slot.stmt.expr, slot.scope)
        finally:
            slot.busy = False
        slot.ir = ir
        slot.reads = frozenset(k for k in map(_reads, walk(ir)) if k is not None)
    return slot.ir


def _reads(node) -> str | None:
    return "state" if isinstance(node, StateRef) else "input" if isinstance(node, InputRef) else (
        "clock" if isinstance(node, ClockRef) else None)


__all__ = ["LET_READS", "LetSlot", "lower_let"]
