"""Model expressions to batched numpy callables ``f(X, U, C)``.

``X`` is (B, n) states, ``U`` (B, m) inputs, ``C`` (B, k) per-mode clocks; a compiled
expression returns (B,), (B, n) or (B, n, m).  Closures are built from the model tree, so
nothing from a file ever reaches ``eval``.  Every callable accepts complex arrays too, which
gives exact directional derivatives by the complex step (``jvp``): the operations of
mdl/model/ops.py take branch decisions on the real part only.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ...model import ops
from ...model.ir import Apply, ClockRef, Const, InputRef, Ir, StateRef
from ...model.margins import margin

Fn = Callable[..., np.ndarray]
_ELEMENTWISE_BINARY = {"add": np.add, "sub": np.subtract, "div": np.divide, "pow": np.power, "scale": np.multiply}


def compile_expr(ir: Ir) -> Fn:
    """Compile one model expression into ``f(X, U=None, C=None) -> (B, ...)``."""
    inner = _compile(ir)
    if isinstance(ir, Const):
        value, shape = ir.value, ir.type.shape

        def const_fn(X, U=None, C=None):
            return np.broadcast_to(value, (X.shape[0],) + shape)

        return const_fn

    def fn(X, U=None, C=None):
        return inner(X, U, C)

    return fn


def _compile(ir: Ir) -> Fn:
    if isinstance(ir, Const):
        value, shape = ir.value, ir.type.shape
        return lambda X, U, C: np.broadcast_to(value, (X.shape[0],) + shape)
    if isinstance(ir, StateRef):
        return _slicer(ir.start, ir.type.shape, 0)
    if isinstance(ir, InputRef):
        return _slicer(ir.start, ir.type.shape, 1)
    if isinstance(ir, ClockRef):
        k = ir.index
        return lambda X, U, C: C[:, k]
    assert isinstance(ir, Apply)
    fast = _with_constant(ir)
    if fast is not None:
        return fast
    args = [_compile(a) for a in ir.args]
    op, data = ir.op, ir.data
    if len(args) == 1:
        (a,) = args
        return lambda X, U, C: ops.apply(op, [a(X, U, C)], data)
    if len(args) == 2:
        a, b = args
        return lambda X, U, C: ops.apply(op, [a(X, U, C), b(X, U, C)], data)
    return lambda X, U, C: ops.apply(op, [f(X, U, C) for f in args], data)


def _slicer(start: int, shape: tuple[int, ...], which: int) -> Fn:
    if shape:
        stop = start + shape[0]
        if which == 0:
            return lambda X, U, C: X[:, start:stop]
        return lambda X, U, C: U[:, start:stop]
    if which == 0:
        return lambda X, U, C: X[:, start]
    return lambda X, U, C: U[:, start]


def _with_constant(ir: Apply) -> Fn | None:
    """Fast paths for an operation with one constant operand: no broadcast copies."""
    if len(ir.args) != 2:
        return None
    a_ir, b_ir = ir.args
    if ir.op == "matvec" and isinstance(a_ir, Const):
        at = np.ascontiguousarray(a_ir.value.T)
        v = _compile(b_ir)
        return lambda X, U, C: v(X, U, C) @ at
    if ir.op not in _ELEMENTWISE_BINARY:
        return None
    ufunc = _ELEMENTWISE_BINARY[ir.op]
    rank = len(ir.type.shape)
    if isinstance(b_ir, Const) and not isinstance(a_ir, Const):
        a, c = _lifted(_compile(a_ir), len(a_ir.type.shape), rank), b_ir.value
        return lambda X, U, C: ufunc(a(X, U, C), c)
    if isinstance(a_ir, Const) and not isinstance(b_ir, Const):
        b, c = _lifted(_compile(b_ir), len(b_ir.type.shape), rank), a_ir.value
        return lambda X, U, C: ufunc(c, b(X, U, C))
    return None


def _lifted(f: Fn, rank: int, target: int) -> Fn:
    if rank >= target:
        return f
    extra = (slice(None),) + (None,) * (target - rank)
    return lambda X, U, C: f(X, U, C)[extra]


def compile_margin(ir: Ir) -> Fn:
    """The level function of a condition (mdl/model/margins.py): positive where it holds,
    negative where it fails.

    Its zero set is the interrupt surface; the simulator refines event times on it and
    reads the transversality |L_f g| off its derivative along the flow.
    """
    return compile_expr(margin(ir))


def jvp(f: Fn, X: np.ndarray, V: np.ndarray, U=None, dU=None, C=None, dC=None) -> np.ndarray:
    """Directional derivative of ``f`` at X along V, exact to rounding (complex step)."""
    h = 1e-30
    Xc = X + 1j * h * V
    Uc = None if U is None else (U + 1j * h * dU if dU is not None else U.astype(complex))
    Cc = None if C is None else (C + 1j * h * dC if dC is not None else C.astype(complex))
    return np.imag(f(Xc, Uc, Cc)) / h
