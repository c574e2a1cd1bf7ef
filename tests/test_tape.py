"""The two forms of a model's expressions agree, operation by operation.

A model's expressions are compiled twice, for genuinely different work: to machine code
from tapes (mdl/sim/compile/tape.py), which the compiled core runs, and to batched numpy closures
(mdl/sim/compile/closures.py), which evaluate costs at sampled states and
give the complex-step derivatives of the sensitivity analysis.  Here generated
expressions, covering every operation of the language's table (``ops.OPS``, every
function of ``ops.FUNCTIONS``), are compiled both ways into a mode, and at random states
both must give the same field, the same level function g, the same rate L_f g along the
field and the same truth of the interrupt.  A new operation that this generator does not
make fails ``test_the_generator_covers_every_operation``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import mdl
from mdl.base.errors import MdlError
from mdl.model import ops
from mdl.model.ir import Apply
from mdl.model.margins import margin
from mdl.sim.compile.compiled_system import CompiledSystem
from mdl.sim.run_mode import evaluate

PRELUDE = """
grid maze = ["..#.", "#...", "..#.", "...."]
obstacle walls = rect([0, 0], [1, 1]), polygon([2, 0], [3, 0.5], [3, 2])
system continuous {
  state x = [0.3, -0.2, 0.1]
  input u[2]
  flow x' = [u[1], u[2], 1]
  clock odo = distance(x)
}
"""
# Numbers away from 0 and from each other, so that generated comparisons are rarely ties.
NUMBERS = st.sampled_from(["0.37", "1.5", "-0.8", "2.25", "0.5", "3", "-1.75", "0.125"])
SCALARS = st.sampled_from(["x[1]", "x[2]", "x[3]", "u[1]", "u[2]"])


def _num(depth: int) -> st.SearchStrategy[str]:
    """A numeric (scalar) expression, as MDL text."""
    if depth == 0:
        return st.one_of(SCALARS, NUMBERS)
    sub = _num(depth - 1)
    vec = _vec(depth - 1)
    cond = _cond(depth - 1)
    return st.one_of(
        SCALARS,
        st.tuples(sub, st.sampled_from(["+", "-", "*", "/"]), sub).map(lambda t: f"({t[0]} {t[1]} {t[2]})"),
        st.tuples(sub, st.sampled_from(["2", "3", "0.5", "-1", "1.5"])).map(lambda t: f"(({t[0]}) ^ {t[1]})"),
        st.tuples(sub, sub).map(lambda t: f"(abs({t[0]}) ^ (0.5 + abs({t[1]}) / 4))"),
        sub.map(lambda a: f"(-{a})"),
        st.tuples(st.sampled_from(["sin", "cos", "tan", "exp", "tanh", "abs", "sign", "floor", "ceil"]), sub)
        .map(lambda t: f"{t[0]}({t[1]})"),
        sub.map(lambda a: f"log(1 + abs({a}))"),
        sub.map(lambda a: f"sqrt(1 + {a} * {a})"),
        st.tuples(sub, sub).map(lambda t: f"atan2({t[0]}, {t[1]})"),
        st.tuples(st.sampled_from(["min", "max"]), sub, sub).map(lambda t: f"{t[0]}({t[1]}, {t[2]})"),
        st.tuples(st.sampled_from(["min", "max", "norm", "sum"]), vec).map(lambda t: f"{t[0]}({t[1]})"),
        st.tuples(vec, vec).map(lambda t: f"dot({t[0]}, {t[1]})"),
        st.tuples(sub, sub, sub).map(lambda t: f"clamp({t[0]}, -abs({t[1]}), abs({t[2]}))"),
        st.tuples(cond, sub, sub).map(lambda t: f"(if {t[0]} then {t[1]} else {t[2]})"),
        st.tuples(vec, st.sampled_from(["1", "2"])).map(lambda t: f"({t[0]})[{t[1]}]"),
        st.tuples(NUMBERS, NUMBERS, NUMBERS, NUMBERS, vec).map(
            lambda t: f"([[{t[0]}, {t[1]}], [{t[2]}, {t[3]}]] * {t[4]})[2]"),
        st.tuples(NUMBERS, NUMBERS, vec, vec).map(
            lambda t: f"sum([[{t[0]}, 1], [0, {t[1]}]] * [{t[2]}, {t[3]}])"),
        st.sampled_from(["clearance([x[1], x[2]], walls)", "odo", "t"]),
    )


def _vec(depth: int) -> st.SearchStrategy[str]:
    """A 2-vector expression."""
    if depth == 0:
        return st.sampled_from(["[x[1], x[2]]", "x[2..3]", "[u[1], 0.5]", "[1, -2]"])
    sub = _num(depth - 1)
    return st.one_of(
        st.tuples(sub, sub).map(lambda t: f"[{t[0]}, {t[1]}]"),
        st.tuples(_vec(depth - 1), NUMBERS).map(lambda t: f"({t[0]} * {t[1]})"),
        st.tuples(_vec(depth - 1), _vec(depth - 1)).map(lambda t: f"({t[0]} - {t[1]})"),
        st.sampled_from(["[x[1], x[2]]", "x[1..2]"]),
    )


def _cond(depth: int) -> st.SearchStrategy[str]:
    """A condition."""
    if depth == 0:
        return st.tuples(SCALARS, st.sampled_from(["<", "<=", ">", ">="]), NUMBERS).map(
            lambda t: f"({t[0]} {t[1]} {t[2]})")
    sub, vec, c = _num(depth - 1), _vec(depth - 1), _cond(depth - 1)
    return st.one_of(
        st.tuples(sub, st.sampled_from(["<", "<=", ">", ">=", "==", "!="]), sub).map(
            lambda t: f"({t[0]} {t[1]} {t[2]})"),
        st.tuples(vec, st.sampled_from(["==", "!="]), vec).map(lambda t: f"({t[0]} {t[1]} {t[2]})"),
        st.tuples(c, st.sampled_from(["==", "!="]), c).map(lambda t: f"(({t[0]}) {t[1]} ({t[2]}))"),
        st.tuples(c, st.sampled_from(["and", "or"]), c).map(lambda t: f"({t[0]} {t[1]} {t[2]})"),
        c.map(lambda a: f"(not {a})"),
        st.tuples(c, c, c).map(lambda t: f"(if {t[0]} then {t[1]} else {t[2]})"),
        st.sampled_from(["maze[[x[1] + 2, x[2] + 2]]", "inside([x[1], x[2]], walls)", "(odo >= 0.7)", "(t > 0.4)",
                         "true", "false"]),
    )


def problem(law1: str, law2: str, cond: str) -> str:
    return PRELUDE + f"law k: u = [{law1}, {law2}]\ninterrupt i: {cond}\nmodes (k, i)\n"


def states(rng, cm, count: int = 24) -> np.ndarray:
    Y = np.zeros((count, cm.layout.width))
    Y[:, :3] = rng.uniform(-3, 3, size=(count, 3))
    Y[:, 3:] = rng.uniform(0, 2, size=(count, cm.layout.width - 3))  # t, odo: clocks are >= 0
    return Y


def assert_agree(text: str, seed: int = 0) -> None:
    try:
        model = mdl.check(text, file="gen.mdl")
    except MdlError:
        return  # e.g. an expression the checker folds to a non-finite constant
    cm = CompiledSystem(model).modes[0]
    Y = states(np.random.default_rng(seed), cm)
    with np.errstate(all="ignore"):
        F_np, g_np, holds_np = np.real(cm.field(Y)), np.real(cm.level(Y)), cm.holds(Y)
        rate_np = cm.level_rate(Y)
    F, g, rate, holds, _bits = evaluate(cm, Y)
    where = f"\n{text}"
    np.testing.assert_allclose(F, F_np, rtol=1e-12, atol=1e-12, equal_nan=True, err_msg="field" + where)
    # Rows where some value sits at a rounding distance from a branch point of the
    # expression can take the other branch in one form: compare away from them (the
    # margin itself is exact there, and its sign decides).
    clear = np.isfinite(g_np) & (np.abs(g_np) > 1e-9)
    np.testing.assert_array_equal(holds[clear], holds_np[clear], err_msg="holds" + where)
    np.testing.assert_allclose(g, g_np, rtol=1e-11, atol=1e-11, equal_nan=True, err_msg="level" + where)
    # The rate where the level function and the field have values: where either is NaN
    # (a domain error, such as a negative base to a fractional power), the complex step
    # continues into the complex plane and the forward mode may give NaN or 0; neither is
    # a rate (the core ends such a run in ``nan`` before it needs one).
    valued = np.isfinite(g_np) & np.all(np.isfinite(F_np), axis=1)
    np.testing.assert_array_equal(np.isfinite(rate[valued]), np.isfinite(rate_np[valued]),
                                  err_msg="rate finite" + where)
    both = valued & np.isfinite(rate) & np.isfinite(rate_np)
    scale = 1 + np.abs(rate_np[both])
    assert np.all(np.abs(rate[both] - rate_np[both]) <= 1e-8 * scale), f"rate{where}\n{rate[both]}\n{rate_np[both]}"


SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow],
                    derandomize=True)


@pytest.mark.slow
@SETTINGS
@given(_num(2), _num(2), _cond(2))
def test_generated_expressions_agree(law1, law2, cond):
    assert_agree(problem(law1, law2, cond))


# One case per operation, on its own, so that a failure names the operation.
CASES = {
    "add": ("x[1] + x[2]", "1", "x[1] + x[2] > 0.5"),
    "sub": ("x[1] - x[2]", "1", "x[1] - x[2] < 0.5"),
    "div": ("x[1] / (2 + x[2])", "1", "x[1] / (4 + x[2]) > 0.1"),
    "pow": ("x[1] ^ 2", "abs(x[2]) ^ 1.5", "x[1] ^ 3 + abs(x[2]) ^ x[1] > 1"),
    "scale": ("2 * x[1]", "x[2] * x[3]", "x[1] * x[2] > 0.3"),
    "matvec": ("([[1, 2], [3, 4]] * [x[1], x[2]])[1]", "1", "([[1, 2], [3, 4]] * x[1..2])[2] > 1"),
    "matmat": ("sum([[1, 2], [3, 4]] * [[x[1], 0], [1, x[2]]])", "1", "x[1] > 0"),
    "and": ("1", "1", "x[1] > 0 and x[2] < 0.5"),
    "or": ("1", "1", "x[1] > 0 or x[2] < 0.5"),
    "cmp": ("1", "1", "x[1] <= 0.2 and x[2] >= -0.1 and x[1..2] != [0, 0]"),
    "neg": ("-x[1]", "1", "-x[1] > 0.2"),
    "not": ("1", "1", "not x[1] > 0.2"),
    "cond": ("if x[1] > 0 then x[2] else 2 * x[2]", "1", "if x[1] > 0 then x[2] > 0 else x[2] < -1"),
    "stack": ("dot([x[1], x[2]], [1, 2])", "1", "norm([x[1], x[2] + 1]) < 2"),
    "index": ("x[1..2][2]", "1", "x[2..3][1] > 0"),
    "call": ("atan2(x[1], x[2]) + max(x[1], x[2])", "clamp(x[3], -1, 1)", "min([x[1], x[2]]) + sin(x[3]) > 0"),
    "grid": ("1", "1", "maze[[x[1] + 2, x[2] + 2]]"),
    "inside": ("1", "1", "inside([x[1], x[2]], walls)"),
    "clearance": ("clearance([x[1], x[2]], walls)", "1", "clearance([x[1], x[2]], walls) > 0.5"),
    "bool ==": ("1", "1", "(x[1] > 1) == (x[2] > 1)"),
    "bool !=": ("1", "1", "(x[1] > 1) != (x[2] > 1 or x[3] < 0)"),
}


# And one per function of the language, in a law and in an interrupt.
CALLS = {
    "sin": "sin(x[1])", "cos": "cos(x[1])", "tan": "tan(x[1] / 4)", "exp": "exp(x[1] / 2)",
    "log": "log(1 + x[1] * x[1])", "sqrt": "sqrt(1 + x[1] * x[1])", "tanh": "tanh(x[1])", "abs": "abs(x[1])",
    "sign": "sign(x[1]) + x[2]", "floor": "floor(2 * x[1]) + x[2]", "ceil": "ceil(2 * x[1]) + x[2]",
    "atan2": "atan2(x[1], x[2])", "min": "min(x[1], x[2], 0.5)", "max": "max([x[1], x[2]])",
    "norm": "norm([x[1], x[2]])", "dot": "dot([x[1], x[2]], [x[2], 2])", "clamp": "clamp(x[1], -1, x[2])",
    "sum": "sum([x[1], x[2], 0.25])",
}
CASES.update({f"call:{f}": (e, "1", f"{e} > 0.3") for f, e in CALLS.items()})


@pytest.mark.parametrize("op", list(CASES))
def test_each_operation_agrees(op):
    for seed in range(4):
        assert_agree(problem(*CASES[op]), seed)


def _ops_of(text: str) -> set[str]:
    model = mdl.check(text, file="gen.mdl")
    found: set[str] = set()

    def walk(ir):
        if isinstance(ir, Apply):
            found.add(ir.op)
            if ir.op == "call":
                found.add(f"call:{ir.data}")
            for a in ir.args:
                walk(a)

    for law in model.laws.values():
        for a in law.assigns:
            walk(a)
    for i in model.interrupts.values():
        walk(i.cond)
        walk(margin(i.cond))  # its level function, compiled both ways too
    return found


@pytest.mark.slow
def test_the_generator_covers_every_operation():
    want = set(ops.OPS) | {f"call:{f}" for f in ops.FUNCTIONS}
    seen: set[str] = set()
    for case in CASES.values():
        seen |= _ops_of(problem(*case))

    @settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(_num(2), _num(2), _cond(2))
    def collect(a, b, c):
        try:
            seen.update(_ops_of(problem(a, b, c)))
        except MdlError:
            pass

    collect()
    assert want <= seen, f"never generated: {sorted(want - seen)}"


def test_equality_of_conditions_is_transversal_not_grazing():
    # (x1 > 1) == (x2 > 1) along x' = [1, 0] from x = [0, 2]: false until x1 = 1, where
    # the margin is min(|x1 - 1|, |x2 - 1|) signed: its rate is L_f g = 1, not the 0 that
    # made every such switch "grazing" before.
    text = ("system continuous {\n  state x = [0, 2]\n  input u[2]\n  flow x' = u\n}\n"
            "law k: u = [1, 0]\ninterrupt same: (x[1] > 1) == (x[2] > 1)\nmodes (k, same)\n")
    model = mdl.check(text, file="same.mdl")
    from mdl.sim.run_mode import run_mode

    cm = CompiledSystem(model).modes[0]
    out = run_mode(cm, np.array([[0.0, 2.0]]), model.simulate)
    assert abs(out.tau[0] - 1.0) < 1e-10
    assert abs(out.rate[0] - 1.0) < 1e-9
    Y = np.array([[0.5, 2.0, 0.0]])
    assert math.isclose(float(cm.level_rate(Y)[0]), 1.0)


def test_the_operation_tables_name_the_same_operations():
    # One row per operation in optable, one numpy implementation, one compiled form.
    from mdl.model import optable
    from mdl.sim.compile.tape import Emitter

    assert set(optable.OPERATIONS) == set(ops.OPS)
    assert set(optable.FUNCTIONS) == set(ops.FUNCTIONS) | {"inside", "clearance"}
    for op in optable.OPERATIONS:
        assert op == "call" or hasattr(Emitter, "_" + op), f"no tape form of {op}"
    for row in optable.FUNCTIONS.values():
        assert row.degree in ("linear", "product", "quotient", "nonlinear")
        assert row.sign in ("always", "if_args", "if_branches", "power", "unknown")
        assert row.smooth in ("smooth", "kink", "switch", "step")


EDGES = [0.0, -0.0, 1.0, -1.0, -2.0, 0.5, -0.5, 2.0**63, -(2.0**63), 1e300, -1e300, 5e-324, math.inf, -math.inf,
         math.nan]
EXACT = ("abs", "sign", "floor", "ceil", "sqrt", "min", "max", "clamp", "add", "sub", "scale", "div", "neg", "pow2",
         "cond")


def _edge_rows(width: int, pairs: bool) -> np.ndarray:
    vals = np.array(EDGES)
    if pairs:
        a, b = np.meshgrid(vals, vals, indexing="ij")
        X = np.column_stack([a.ravel(), b.ravel()])
    else:
        X = np.column_stack([vals, np.full(vals.size, 0.75)])
    Y = np.zeros((X.shape[0], width))
    Y[:, :2] = X
    return Y


EDGE_CASES = {
    **{f: (f"{f}(x[1])", False) for f in ("sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "abs", "sign",
                                           "floor", "ceil")},
    "atan2": ("atan2(x[1], x[2])", True), "min": ("min(x[1], x[2])", True), "max": ("max(x[1], x[2])", True),
    "clamp": ("clamp(x[1], -1, x[2])", True), "norm": ("norm([x[1], x[2]])", True),
    "add": ("x[1] + x[2]", True), "sub": ("x[1] - x[2]", True), "scale": ("x[1] * x[2]", True),
    "div": ("x[1] / x[2]", True), "neg": ("-x[1]", False), "pow": ("x[1] ^ x[2]", True),
    "pow2": ("x[1] ^ 2", False), "pow3": ("x[1] ^ 3", False), "powneg": ("x[1] ^ -1", False),
    "cond": ("if x[1] > x[2] then x[1] else x[2]", True), "dot": ("dot([x[1], x[2]], [x[2], x[1]])", True),
}


@pytest.mark.parametrize("name", list(EDGE_CASES))
def test_operations_agree_on_edge_values(name):
    # NaN, infinities, signed zeros, 2^63 (where integer conversions break), 1e300 (where
    # products overflow), subnormals and negative bases: the numpy closures and the
    # compiled tapes give the same floats, bit for bit where the operation is exact.
    expr, pairs = EDGE_CASES[name]
    text = ("system continuous {\n  state x = [0, 0]\n  input u[2]\n  flow x' = u\n}\n"
            f"law k: u = [{expr}, 1]\ninterrupt i: x[1] > 100\nmodes (k, i)\n")
    cm = CompiledSystem(mdl.check(text, file="edge.mdl")).modes[0]
    Y = _edge_rows(cm.layout.width, pairs)
    with np.errstate(all="ignore"):
        want = np.real(cm.field(Y))[:, 0]
    got = evaluate(cm, Y)[0][:, 0]
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want), err_msg=f"{name}: NaN where")
    ok = ~np.isnan(want)
    if name in EXACT:
        np.testing.assert_array_equal(got[ok], want[ok], err_msg=name)
        np.testing.assert_array_equal(np.signbit(got[ok]), np.signbit(want[ok]), err_msg=f"{name}: sign of zero")
    else:
        np.testing.assert_allclose(got[ok], want[ok], rtol=1e-13, atol=0, err_msg=name)
