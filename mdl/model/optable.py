"""What each operation of the expression language is, as a table: arity, affine degree,
sign, smoothness.  One row per operation, read by every analysis of expressions.

* ``arity``: (least, most) arguments (most None: any number); the checker's rule for calls.
* ``degree``: how the affine degree of the operation follows from its arguments' (0
  constant, 1 affine in the state, 2 anything else), for the exact flow of affine modes:
  ``linear`` (sums, slices: the largest), ``product`` (the sum of the two), ``quotient``
  (the numerator's, over a constant), ``nonlinear``.
* ``sign``: what proves the value non-negative, for bound pruning: ``always``
  (norm, sqrt, ...), ``if_args`` (sums, products, min, ... of non-negative values),
  ``if_branches`` (an if-then-else), ``power`` (an even constant exponent, or a
  non-negative base), ``unknown``.
* ``smooth``: ``smooth``, ``kink`` (continuous, not differentiable everywhere: abs, min,
  max, the margin of and/or), ``switch`` (a choice between smooth branches: a jump where
  the test changes), ``step`` (piecewise constant: sign, floor, grid cells, the margin of
  an equality), for the robustness analysis of Appendix A.

The numpy implementation of each is ``mdl.model.ops.OPS`` / ``FUNCTIONS`` and the compiled
one ``mdl.sim.compile.tape``; tests/test_tape.py checks that all three tables name the same set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ir import Apply, ClockRef, Const, InputRef, Ir, StateRef


@dataclass(frozen=True)
class Op:
    arity: tuple[int, int | None]
    degree: str = "nonlinear"
    sign: str = "unknown"
    smooth: str = "smooth"


# The operations of the model's expressions (``Apply.op``).
OPERATIONS = {
    "add": Op((2, 2), "linear", "if_args"),
    "sub": Op((2, 2), "linear"),
    "neg": Op((1, 1), "linear"),
    "scale": Op((2, 2), "product", "if_args"),
    "div": Op((2, 2), "quotient", "if_args"),
    "pow": Op((2, 2), "nonlinear", "power"),
    "matvec": Op((2, 2), "product", "if_args"),
    "matmat": Op((2, 2), "product"),
    "index": Op((1, 1), "linear", "if_args"),
    "stack": Op((1, None), "linear", "if_args"),
    "cmp": Op((2, 2), smooth="step"),  # a condition; the margin of == and != has a cusp
    "and": Op((2, 2), smooth="kink"),
    "or": Op((2, 2), smooth="kink"),
    "not": Op((1, 1)),
    "cond": Op((3, 3), sign="if_branches", smooth="switch"),
    "call": Op((1, None)),  # the function's own row in FUNCTIONS
    "grid": Op((1, 1), smooth="step"),
    "inside": Op((1, 1), smooth="switch"),
    "clearance": Op((1, 1), sign="always", smooth="kink"),
    "signed_distance": Op((1, 1), smooth="kink"),  # no function of the language: the margin of inside
}

# The functions of the language (``Apply("call", ..., data=name)``, and the two obstacle
# functions, which become operations of their own).
FUNCTIONS = {
    **{f: Op((1, 1)) for f in ("sin", "cos", "tan", "log", "tanh")},
    "exp": Op((1, 1), sign="always"),
    "sqrt": Op((1, 1), sign="always"),
    "abs": Op((1, 1), sign="always", smooth="kink"),
    "sign": Op((1, 1), smooth="step"),
    "floor": Op((1, 1), smooth="step"),
    "ceil": Op((1, 1), smooth="step"),
    "atan2": Op((2, 2)),
    "min": Op((1, None), sign="if_args", smooth="kink"),
    "max": Op((1, None), sign="if_args", smooth="kink"),
    "norm": Op((1, 1), sign="always", smooth="kink"),
    "dot": Op((2, 2)),
    "clamp": Op((3, 3), sign="if_args", smooth="kink"),
    "sum": Op((1, 1), "linear", "if_args"),
    "inside": Op((2, 2)),
    "clearance": Op((2, 2)),
}


def row(op: str, data=None) -> Op:
    """The row of an ``Apply`` node: its function's for a call."""
    return FUNCTIONS[data] if op == "call" else OPERATIONS[op]


def nonnegative(ir) -> bool:
    """A sufficient syntactic check that an expression is never negative (the sign rule);
    None (no expression) counts as 0."""
    if ir is None:
        return True
    if isinstance(ir, Const):
        return bool(np.all(ir.value >= 0))
    if not isinstance(ir, Apply):
        return False
    rule = row(ir.op, ir.data).sign
    if rule == "always":
        return True
    if rule == "if_args":
        return all(nonnegative(a) for a in ir.args)
    if rule == "if_branches":
        return nonnegative(ir.args[1]) and nonnegative(ir.args[2])
    if rule == "power":
        e = ir.args[1]
        return (isinstance(e, Const) and e.value.size == 1 and float(e.value) % 2 == 0) or nonnegative(ir.args[0])
    return False


def bound_pruning_valid(cost) -> bool:
    """Whether ``prune: bound`` may drop nodes: every cost provably non-negative (the cost
    so far is then a lower bound on any completion, under a discount per time too)."""
    return all(nonnegative(p) for p in (cost.running, cost.per_mode, cost.terminal))


def affine_degree(ir: Ir, input_degree: tuple[tuple[int, int], ...] = ()) -> int:
    """0 if constant, 1 if affine in the state, 2 if anything else (optable's degree rule).

    ``input_degree`` holds (start offset, degree) pairs, one per input var, when the input
    is itself a law of the state, so f(x, kappa(x)) can be classified as a whole.
    """
    if isinstance(ir, Const):
        return 0
    if isinstance(ir, StateRef):
        return 1
    if isinstance(ir, InputRef):
        return dict(input_degree).get(ir.start, 2)
    if isinstance(ir, ClockRef):
        return 2
    degs = [affine_degree(a, input_degree) for a in ir.args]
    top = max(degs)
    if top == 0:
        return 0
    rule = row(ir.op, ir.data).degree
    if rule == "linear":
        return top if top <= 1 else 2
    if rule == "product":
        return degs[0] + degs[1] if degs[0] + degs[1] <= 1 else 2
    if rule == "quotient":
        return degs[0] if degs[1] == 0 and degs[0] <= 1 else 2
    return 2


def input_degrees(system, law) -> tuple[tuple[int, int], ...]:
    """(start offset, affine_degree) of each input of ``system`` under ``law``: the
    ``input_degree`` that classifies a closed loop f(x, kappa(x))."""
    return tuple((v.start, affine_degree(law.assigns[i])) for i, v in enumerate(system.inputs))


def closed_loop_degree(system, law) -> int:
    """affine_degree of the closed loop f(x, kappa(x)) of ``system`` (a SystemModel) under
    ``law``: 0 a constant velocity, 1 affine, 2 anything else."""
    degrees = input_degrees(system, law)
    return max((affine_degree(f, degrees) for f in system.flow), default=0)


__all__ = ["FUNCTIONS", "OPERATIONS", "Op", "affine_degree", "bound_pruning_valid", "closed_loop_degree",
           "input_degrees", "nonnegative", "row"]
