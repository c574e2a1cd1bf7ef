"""Tests of mdl/sim/compile/closures.py: compiled expressions against values worked out by hand.

Every expression is taken from a model that ``mdl.check`` built from a small MDL text, then
compiled and evaluated on a batch of states ``X`` (B, n), inputs ``U`` (B, m) and clocks
``C`` (B, k).  Each expected value is written out with its arithmetic.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import mdl
from mdl.model.ir import ClockRef, Const
from mdl.model.optable import affine_degree
from mdl.sim.compile.closures import compile_expr, compile_margin, jvp

E = math.e
PI = math.pi


# ---- helpers --------------------------------------------------------------------------------
def model(text: str):
    return mdl.check(text, file="t.mdl")


def system(state: str = "x = [0, 0]", size: int = 2, kind: str = "continuous", clocks: str = "") -> str:
    """A system block with input ``u`` of ``size`` entries (0: a scalar input)."""
    decl = f"input u[{size}]" if size else "input u"
    eq = "flow x' = 0" if kind == "continuous" else "next x = x"
    return f"system {kind} {{\n  state {state}\n  {decl}\n  {clocks}\n  {eq}\n}}\n"


def law(expr: str, size: int = 2, state: str = "x = [0, 0]", pre: str = ""):
    """The model expression of ``law k: u = expr`` for an input of ``size`` entries."""
    return model(pre + system(state, size) + f"law k: u = {expr}\n").laws["k"].assigns[0]


def cond(expr: str, state: str = "x = [0, 0]", pre: str = "", kind: str = "continuous", clocks: str = ""):
    """The model expression of ``interrupt i: expr``."""
    return model(pre + system(state, 2, kind, clocks) + f"interrupt i: {expr}\n").interrupts["i"].cond


def rows(*r) -> np.ndarray:
    return np.array(r, dtype=float)


def ev(ir, X, U=None, C=None) -> np.ndarray:
    return compile_expr(ir)(np.asarray(X, dtype=float), U, C)


def close(got, want, tol: float = 1e-12) -> None:
    np.testing.assert_allclose(np.asarray(got, dtype=float), np.asarray(want, dtype=float), rtol=tol, atol=tol)


def same(got, want) -> None:
    got = np.asarray(got)
    assert got.dtype == bool
    np.testing.assert_array_equal(got, np.asarray(want, dtype=bool))


# ---- arithmetic -----------------------------------------------------------------------------
SCALAR_X = rows([2, 3], [-1, 4])
SCALAR_CASES = [
    ("x[1] + x[2]", [2 + 3, -1 + 4]),
    ("x[1] - x[2]", [2 - 3, -1 - 4]),
    ("x[1] * x[2]", [2 * 3, -1 * 4]),
    ("x[1] / x[2]", [2 / 3, -1 / 4]),
    ("x[1] ^ x[2]", [2**3, (-1) ** 4]),  # 8, 1
    ("-x[1]", [-2, 1]),
    ("x[1] - x[2] - 1", [2 - 3 - 1, -1 - 4 - 1]),  # left associative: -2, -6
    ("x[2] / x[1] / 2", [3 / 2 / 2, 4 / -1 / 2]),  # 0.75, -2
    ("1 + x[1] * x[2]", [1 + 6, 1 - 4]),  # '*' before '+'
    ("(1 + x[1]) * x[2]", [3 * 3, 0 * 4]),
    ("x[1] * x[2] ^ 2", [2 * 9, -1 * 16]),  # '^' before '*'
    ("-x[1] ^ 2", [-(2**2), -((-1) ** 2)]),  # -(x1^2): -4, -1
    ("2 ^ -x[1]", [2**-2, 2**1]),  # a signed exponent: 0.25, 2
    ("x[1] ^ 2 - x[2] / 2 + 1", [4 - 1.5 + 1, 1 - 2 + 1]),  # 3.5, 0
]


@pytest.mark.parametrize("expr,want", SCALAR_CASES, ids=[c[0] for c in SCALAR_CASES])
def test_scalar_arithmetic(expr, want):
    got = ev(law(expr, size=0), SCALAR_X)
    assert got.shape == (2,)
    close(got, want)


def test_power_is_right_associative():
    # x1 ^ x2 ^ 2 = x1 ^ (x2 ^ 2): at [2, 3] 2^9 = 512 (left: (2^3)^2 = 64); at [3, 1] 3^1 = 3 (left: 9).
    close(ev(law("x[1] ^ x[2] ^ 2", size=0), rows([2, 3], [3, 1])), [512, 3])
    # Folded constants agree: 2^3^2 = 2^9 = 512.
    ir = law("2 ^ 3 ^ 2", size=0)
    assert isinstance(ir, Const) and float(ir.value) == 512


def test_unary_minus_binds_looser_than_power():
    ir = law("-2^2", size=0)  # -(2^2), not (-2)^2
    assert isinstance(ir, Const) and float(ir.value) == -4
    close(ev(ir, SCALAR_X), [-4, -4])
    assert float(model(system() + "const a = -2^2\nlaw k: u = x\n").consts["a"]) == -4


# ---- products and broadcasting ---------------------------------------------------------------
VEC_X = rows([2, 3], [1, -1])
VECTOR_CASES = [
    # [[1, 0.1], [0, -1]] @ [2, 3] = [2 + 0.3, -3]; @ [1, -1] = [1 - 0.1, 1]
    ("[[1, 0.1], [0, -1]] * x", [[2.3, -3], [0.9, 1]]),
    # [[-1, 0], [-0.2, 2]] @ [2, 3] = [-2, -0.4 + 6]; @ [1, -1] = [-1, -0.2 - 2]
    ("[[-1, 0], [-0.2, 2]] * x", [[-2, 5.6], [-1, -2.2]]),
    # a matrix of the state: [[x1, 1], [0, x2]] @ x = [x1^2 + x2, x2^2]
    ("[[x[1], 1], [0, x[2]]] * x", [[4 + 3, 9], [1 - 1, 1]]),
    # [[1, 2], [3, 4]] @ diag(x1, x2) = [[x1, 2 x2], [3 x1, 4 x2]]; @ [1, 1] = [x1 + 2 x2, 3 x1 + 4 x2]
    ("([[1, 2], [3, 4]] * [[x[1], 0], [0, x[2]]]) * [1, 1]", [[8, 18], [-1, -1]]),
    # a folded product: [[1, 2], [3, 4]] @ [[0, 1], [1, 0]] = [[2, 1], [4, 3]]; @ x = [2 x1 + x2, 4 x1 + 3 x2]
    ("[[1, 2], [3, 4]] * [[0, 1], [1, 0]] * x", [[7, 17], [1, 1]]),
    ("x[1] * [1, 2]", [[2, 4], [1, 2]]),  # scalar * vector
    ("[1, 2] * x[2]", [[3, 6], [-1, -2]]),  # vector * scalar
    ("2 * x", [[4, 6], [2, -2]]),
    ("x * 2", [[4, 6], [2, -2]]),
    ("x + 1", [[3, 4], [2, 0]]),  # vector + scalar
    ("1 + x", [[3, 4], [2, 0]]),
    ("10 - x", [[8, 7], [9, 11]]),
    ("x - x[1]", [[0, 1], [0, -2]]),  # vector - batched scalar
    ("x[1] + [10, 20]", [[12, 22], [11, 21]]),  # batched scalar + constant vector
    ("[10, 20] - x[2]", [[7, 17], [11, 21]]),
    ("x / x[1]", [[1, 1.5], [1, -1]]),
    ("[6, 3] / x[2]", [[2, 1], [-6, -3]]),
    ("x ^ 2", [[4, 9], [1, 1]]),
    ("[2, 3] ^ x[1]", [[4, 9], [2, 3]]),
    ("2 * x + [1, 0]", [[5, 6], [3, -2]]),
    ("x + x[1]", [[4, 5], [2, 0]]),  # neither side constant
    ("(x[1] * [[1, 2], [3, 4]]) * [1, 0]", [[2, 6], [1, 3]]),  # scalar * matrix, first column
    ("([[1, 2], [3, 4]] + x[2]) * [1, 1]", [[3 + 6, 7 + 6], [3 - 2, 7 - 2]]),  # matrix + scalar, row sums
    ("[x[2], x[1]]", [[3, 2], [-1, 1]]),
    ("[x[1], 0]", [[2, 0], [1, 0]]),  # a constant entry broadcast along the batch
]


@pytest.mark.parametrize("expr,want", VECTOR_CASES, ids=[c[0] for c in VECTOR_CASES])
def test_vector_arithmetic(expr, want):
    got = ev(law(expr), VEC_X)
    assert got.shape == (2, 2)
    close(got, want)


def test_matrix_valued_subexpressions():
    # The matrix operand of a product is itself a compiled expression of shape (B, 2, 2).
    ir = law("([[1, 2], [3, 4]] * [[x[1], 0], [0, x[2]]]) * [1, 1]")
    assert ir.op == "matvec" and ir.args[0].op == "matmat"
    close(ev(ir.args[0], VEC_X), [[[2, 6], [6, 12]], [[1, -2], [3, -4]]])
    ir = law("([[x[1], x[2]], [0, 1]] * [[1, 2], [3, 4]]) * [1, 0]")
    # [[x1, x2], [0, 1]] @ [[1, 2], [3, 4]] = [[x1 + 3 x2, 2 x1 + 4 x2], [3, 4]]
    close(ev(ir.args[0], VEC_X), [[[11, 16], [3, 4]], [[-2, -2], [3, 4]]])
    ir = law("(x[1] * [[1, 2], [3, 4]]) * [1, 0]")
    close(ev(ir.args[0], VEC_X), [[[2, 4], [6, 8]], [[1, 2], [3, 4]]])


# ---- constants broadcast to the batch ---------------------------------------------------------
@pytest.mark.parametrize("B", [1, 7])
def test_constants_broadcast_to_the_batch(B):
    X = np.zeros((B, 2))
    got = ev(law("[1, 2]"), X)
    assert got.shape == (B, 2) and np.all(got == [1, 2])
    got = ev(law("3 * 2", size=0), X)
    assert got.shape == (B,) and np.all(got == 6)
    got = ev(law("0"), X)  # a scalar law for a 2-vector input is that 2-vector
    assert got.shape == (B, 2) and np.all(got == 0)
    got = ev(law("x[1]"), rows(*[[k, 0] for k in range(B)]))
    assert got.shape == (B, 2) and np.all(got == np.arange(B)[:, None])
    got = ev(cond("true"), X)
    assert got.shape == (B,) and got.dtype == bool and got.all()
    got = ev(cond("1 > 2"), X)
    assert got.shape == (B,) and not got.any()
    terminal = model(system() + "law k: u = x\ncost { terminal: 2 ^ 3 }\n").cost.terminal
    got = ev(terminal, X)
    assert got.shape == (B,) and np.all(got == 8)
    matrix = law("[[1, 0.1], [0, -1]] * x").args[0]
    assert isinstance(matrix, Const)
    got = ev(matrix, X)
    assert got.shape == (B, 2, 2) and np.all(got == [[1, 0.1], [0, -1]])


# ---- indexing -----------------------------------------------------------------------------------
X3 = rows([10, 20, 30], [-1, -2, -3])


def test_indexing_is_one_based():
    s3 = "x = [0, 0, 0]"
    close(ev(law("x[1]", 0, s3), X3), [10, -1])
    close(ev(law("x[3]", 0, s3), X3), [30, -3])
    close(ev(law("x[1..2]", 2, s3), X3), [[10, 20], [-1, -2]])
    close(ev(law("x[2..3]", 2, s3), X3), [[20, 30], [-2, -3]])
    got = ev(law("x[2..2]", 1, s3), X3)
    assert got.shape == (2, 1)
    close(got, [[20], [-2]])
    close(ev(law("x[1..3]", 3, s3), X3), X3)
    close(ev(law("(x + 1)[3]", 0, s3), X3), [31, -2])


def test_indexing_matrices():
    s3 = "x = [0, 0, 0]"
    m = "[[x[1], x[2]], [x[3], 0]]"
    close(ev(law(f"{m}[2]", 2, s3), X3), [[30, 0], [-3, 0]])  # a row
    close(ev(law(f"{m}[1..2, 2]", 2, s3), X3), [[20, 0], [-2, 0]])  # a column
    close(ev(law(f"{m}[1, 2]", 0, s3), X3), [20, -2])
    ir = law("[[1, 2], [3, 4]][2, 1]", 0)
    assert isinstance(ir, Const) and float(ir.value) == 3


def test_family_index_in_an_index():
    laws = model(system("x = [0, 0, 0]", 0) + "law k[j in 1..3]: u = x[j] * j\n").laws
    assert list(laws) == ["k[1]", "k[2]", "k[3]"]
    for j in (1, 2, 3):
        close(ev(laws[f"k[{j}]"].assigns[0], X3), X3[:, j - 1] * j)


# ---- functions ----------------------------------------------------------------------------------
LN2 = math.log(2)
TANH1 = (E - 1 / E) / (E + 1 / E)
FUNCTION_CASES = [
    ("sin(x)", [[0, PI / 2, PI], [-PI / 2, PI / 6, 0]], [[0, 1, 0], [-1, 0.5, 0]]),
    ("cos(x)", [[0, PI / 2, PI], [PI / 3, 0, 0]], [[1, 0, -1], [0.5, 1, 1]]),
    ("tan(x)", [[0, PI / 4, -PI / 4], [0, 0, 0]], [[0, 1, -1], [0, 0, 0]]),
    ("exp(x)", [[0, 1, -1], [LN2, 2 * LN2, 0]], [[1, E, 1 / E], [2, 4, 1]]),
    ("log(x)", [[1, E, 0.5], [4, 1, E**2]], [[0, 1, -LN2], [2 * LN2, 0, 2]]),
    ("sqrt(x)", [[0, 4, 2.25], [9, 1, 0.01]], [[0, 2, 1.5], [3, 1, 0.1]]),
    ("abs(x)", [[-3, 0, 2.5], [1, -0.5, -7]], [[3, 0, 2.5], [1, 0.5, 7]]),
    ("tanh(x)", [[0, 1, -1], [0, 0, 0]], [[0, TANH1, -TANH1], [0, 0, 0]]),
    ("floor(x)", [[-1.5, 0.5, 2], [-0.1, 3.9, -2]], [[-2, 0, 2], [-1, 3, -2]]),
    ("ceil(x)", [[-1.5, 0.5, 2], [-0.1, 3.1, -2]], [[-1, 1, 2], [0, 4, -2]]),
    ("sign(x)", [[-3, 0, 0.1], [2, -0.5, 0]], [[-1, 0, 1], [1, -1, 0]]),
]


@pytest.mark.parametrize("expr,X,want", FUNCTION_CASES, ids=[c[0] for c in FUNCTION_CASES])
def test_elementwise_functions(expr, X, want):
    got = ev(law(expr, 3, "x = [0, 0, 0]"), rows(*X))
    assert got.shape == (2, 3)
    close(got, want, tol=1e-15 * 8)


def test_elementwise_function_of_a_scalar():
    # sqrt(x1^2 + x2^2) at [3, 4] = sqrt(25) = 5; at [-5, 12] = 13
    close(ev(law("sqrt(x[1]^2 + x[2]^2)", 0), rows([3, 4], [-5, 12])), [5, 13])


def test_atan2_takes_y_first():
    ir = law("atan2(x[2], x[1])", 0)  # the angle of the point (x1, x2)
    X = rows([1, 1], [-1, 1], [-1, -1], [-1, 0], [0, 1], [1, 0], [0, -2])
    close(ev(ir, X), [PI / 4, 3 * PI / 4, -3 * PI / 4, PI, PI / 2, 0, -PI / 2])
    # Broadcast: atan2(x, 1) = [atan(x1), atan(x2)] at [1, -1] = [pi/4, -pi/4]
    close(ev(law("atan2(x, 1)"), rows([1, -1])), [[PI / 4, -PI / 4]])


def test_min_and_max():
    s3 = "x = [0, 0, 0]"
    X = rows([3, 1, 2], [-1, 5, 0], [-1, -2, -3])
    close(ev(law("min(x[1], x[2], x[3])", 0, s3), X), [1, -1, -3])
    close(ev(law("max(x[1], x[2], x[3], 0)", 0, s3), X), [3, 5, 0])
    close(ev(law("min(x)", 0, s3), X), [1, -1, -3])  # one vector: its smallest entry
    close(ev(law("max(x)", 0, s3), X), [3, 5, -1])
    close(ev(law("max(x, 0)", 3, s3), X), [[3, 1, 2], [0, 5, 0], [0, 0, 0]])  # entrywise
    close(ev(law("min(2, x)", 3, s3), X), [[2, 1, 2], [-1, 2, 0], [-1, -2, -3]])
    close(ev(law("min(x, [1, 1, 1])", 3, s3), X), [[1, 1, 1], [-1, 1, 0], [-1, -2, -3]])


def test_norm_dot_clamp_sum():
    X = rows([3, 4], [-5, 12])
    close(ev(law("norm(x)", 0), X), [5, 13])  # sqrt(9 + 16), sqrt(25 + 144)
    close(ev(law("norm(x[1])", 0), X), [3, 5])  # of a number: its absolute value
    close(ev(law("norm([[x[1], 0], [0, x[2]]])", 0), X), [5, 13])  # of a matrix: Frobenius
    close(ev(law("dot(x, [1, 2])", 0), X), [3 + 8, -5 + 24])
    close(ev(law("dot(x, x)", 0), X), [25, 169])
    close(ev(law("clamp(x, 0, 4)"), X), [[3, 4], [0, 4]])
    close(ev(law("clamp(x[1], -1, 1)", 0), X), [1, -1])
    close(ev(law("clamp(x, [0, 5], [1, 10])"), X), [[1, 5], [0, 10]])
    close(ev(law("sum(x)", 0), X), [7, 7])
    close(ev(law("sum([[x[1], 1], [2, x[2]]])", 0), X), [3 + 4 + 3, -5 + 12 + 3])
    close(ev(law("sum(x[1])", 0), X), [3, -5])


# ---- conditions -----------------------------------------------------------------------------------
CMP_X = rows([1, 2], [2, 2], [3, 2])
COMPARISON_CASES = [
    ("x[1] < x[2]", [1, 0, 0]),
    ("x[1] <= x[2]", [1, 1, 0]),
    ("x[1] > x[2]", [0, 0, 1]),
    ("x[1] >= x[2]", [0, 1, 1]),
    ("x[1] == x[2]", [0, 1, 0]),
    ("x[1] != x[2]", [1, 0, 1]),
    ("x == [2, 2]", [0, 1, 0]),  # vectors: equal in every entry
    ("x != [2, 2]", [1, 0, 1]),  # different in some entry
    ("x == 2", [0, 1, 0]),
    ("x[1] + 1 > 2 * x[2] - 1", [1 + 1 > 3, 3 > 3, 4 > 3]),
]


@pytest.mark.parametrize("expr,want", COMPARISON_CASES, ids=[c[0] for c in COMPARISON_CASES])
def test_comparisons(expr, want):
    got = ev(cond(expr), CMP_X)
    assert got.shape == (3,)
    same(got, want)


LOGIC_X = rows([1, 1], [1, -1], [-1, 1], [-1, -1])
LOGIC_CASES = [
    ("x[1] > 0 and x[2] > 0", [1, 0, 0, 0]),
    ("x[1] > 0 or x[2] > 0", [1, 1, 1, 0]),
    ("not x[1] > 0", [0, 0, 1, 1]),
    ("not x[1] > 0 and x[2] > 0", [0, 0, 1, 0]),  # (not a) and b
    ("not (x[1] > 0 and x[2] > 0)", [0, 1, 1, 1]),
    ("x[1] > 0 or x[2] > 0 and false", [1, 1, 0, 0]),  # a or (b and false)
    ("(x[1] > 0) == (x[2] > 0)", [1, 0, 0, 1]),
    ("(x[1] > 0) != (x[2] > 0)", [0, 1, 1, 0]),
    ("true and x[1] > 0", [1, 1, 0, 0]),
]


@pytest.mark.parametrize("expr,want", LOGIC_CASES, ids=[c[0] for c in LOGIC_CASES])
def test_and_or_not(expr, want):
    same(ev(cond(expr), LOGIC_X), want)


def test_if_then_else_is_batched():
    X = rows([2, 3], [-1, 4])  # row 1 takes 'then', row 2 takes 'else'
    close(ev(law("if x[1] > 0 then x else -x"), X), [[2, 3], [1, -4]])
    close(ev(law("if x[1] > 0 then x else 0"), X), [[2, 3], [0, 0]])  # a scalar branch broadcast
    close(ev(law("if x[1] > 0 then [1, 2] else [3, 4]"), X), [[1, 2], [3, 4]])  # constant branches
    close(ev(law("if x[1] > x[2] then x[1] else x[2]", 0), X), [3, 4])
    nested = law("if x[1] < 0 then -1 else if x[1] == 0 then 0 else 1", 0)
    close(ev(nested, rows([-2, 0], [0, 0], [5, 0])), [-1, 0, 1])
    same(ev(cond("if x[1] > 0 then x[2] > 3.5 else x[2] > 3.5"), X), [False, True])
    same(ev(cond("if x[1] > 0 then x[2] > 1 else x[2] < -1"), rows([1, 2], [1, 0], [-1, -2], [-1, 0])),
         [True, False, True, False])


# ---- grids ---------------------------------------------------------------------------------------
GRID = """grid g = [
  "#..G",
  "S.#.",
]
"""  # width 4, height 2: the top row is x2 = 1, the bottom row x2 = 0


def grid_model():
    return model(GRID + system("x = g.start", 2, "discrete") + "law k: u = x\n")


def test_grid_lookup_uses_map_coordinates():
    m = grid_model()
    ir = cond("g[x]", "x = g.start", GRID, "discrete")
    P = rows(
        [0, 1],  # top-left '#'
        [0, 0],  # bottom-left 'S'
        [2, 0],  # bottom row, third cell '#'
        [3, 1],  # top-right 'G'
        [2, 1],  # top row, third cell '.'
        [-1, 0], [4, 0], [0, 2], [0, -1],  # off the map: walls
        [2.2, -0.3],  # nearest cell (2, 0): '#'
        [1.4, 0.4],  # nearest cell (1, 0): '.'
    )
    same(ev(ir, P), [1, 0, 1, 0, 0, 1, 1, 1, 1, 1, 0])
    assert m.grids["g"].cells.shape == (4, 2)


def test_grid_fields():
    m = grid_model()
    close(m.system.x0, [0, 0])  # state x = g.start
    X = np.zeros((3, 2))
    for expr, want in [("g.start", [0, 0]), ("g.goal", [3, 1])]:
        got = ev(law(expr, 2, "x = [0, 0]", GRID), X)
        assert got.shape == (3, 2)
        close(got, [want] * 3)
    close(ev(law("g.width", 0, "x = [0, 0]", GRID), X), [4, 4, 4])
    close(ev(law("g.height", 0, "x = [0, 0]", GRID), X), [2, 2, 2])
    same(ev(cond("x == g.goal", "x = [0, 0]", GRID), rows([3, 1], [1, 3])), [True, False])
    same(ev(cond("g[g.start + [0, 1]]", "x = [0, 0]", GRID), X), [True] * 3)  # folded: cell (0, 1) is '#'


# ---- obstacles -------------------------------------------------------------------------------------
OBSTACLES = """
obstacle R = rect([2, 1], [0, 0])
obstacle T = polygon([0, 0], [4, 0], [0, 3])
obstacle Ci = circle([0, 0], 1)
obstacle Two = rect([0, 0], [1, 1]), rect([3, 0], [4, 1])
"""


def inside_and_clearance(name: str):
    m = model(OBSTACLES + system() + f"law k: u = [clearance(x, {name}), 0]\ninterrupt i: inside(x, {name})\n")
    return m.interrupts["i"].cond, m.laws["k"].assigns[0]


def test_rect():
    ins, clr = inside_and_clearance("R")  # [0, 2] x [0, 1], corners given in any order
    P = rows([1, 0.5], [1.9, 0.5], [3, 0.5], [-1, -1], [1, 3], [2.5, 1.5])
    same(ev(ins, P), [1, 1, 0, 0, 0, 0])
    # outside: to the edge x1 = 2: 1; to corner (0, 0): sqrt(2); to the edge x2 = 1: 2;
    # to corner (2, 1): sqrt(0.25 + 0.25)
    close(ev(clr, P)[:, 0], [0, 0, 1, math.sqrt(2), 2, math.sqrt(0.5)])
    # margin: depth inside (to the nearest edge), minus the distance outside
    close(compile_margin(ins)(P, None, None), [0.5, 0.1, -1, -math.sqrt(2), -2, -math.sqrt(0.5)])


def test_polygon():
    ins, clr = inside_and_clearance("T")  # the triangle under the line 3 x1 + 4 x2 = 12
    P = rows([1, 1], [3, 0.5], [4, 3], [5, 0], [-1, -1], [2, 2])
    same(ev(ins, P), [1, 1, 0, 0, 0, 0])  # 3 + 4 < 12, 9 + 2 < 12, ..., 6 + 8 > 12
    # (4, 3): (12 + 12 - 12) / 5 = 2.4 to the hypotenuse; (5, 0): 1 to vertex (4, 0);
    # (-1, -1): sqrt(2) to vertex (0, 0); (2, 2): (6 + 8 - 12) / 5 = 0.4
    close(ev(clr, P)[:, 0], [0, 0, 2.4, 1, math.sqrt(2), 0.4])
    # inside: (1, 1) is 1 from both legs and (12 - 7) / 5 = 1 from the hypotenuse;
    # (3, 0.5) is (12 - 11) / 5 = 0.2 from the hypotenuse
    close(compile_margin(ins)(P, None, None)[:2], [1, 0.2])


def test_circle_at_its_vertices():
    # The circle is stored as a polygon with a vertex every 2 pi / 64, so on the axes
    # and the diagonals it is exact.
    ins, clr = inside_and_clearance("Ci")
    P = rows([3, 0], [0, -2], [2, 2], [0.5, 0], [0, 0], [-0.7, 0.7])
    same(ev(ins, P), [0, 0, 0, 1, 1, 1])
    close(ev(clr, P)[:, 0], [2, 1, 2 * math.sqrt(2) - 1, 0, 0, 0])


@pytest.mark.xfail(strict=True,
                   reason="circle() is a 64-gon: points within r (1 - cos(pi/64)) of the circle are misjudged")
def test_circle_is_exact_between_vertices():
    ins, clr = inside_and_clearance("Ci")
    a = PI / 64  # halfway between two vertices
    P = rows([0.9999 * math.cos(a), 0.9999 * math.sin(a)], [1.0001 * math.cos(a), 1.0001 * math.sin(a)])
    same(ev(ins, P), [True, False])
    close(ev(clr, P)[:, 0], [0, 1e-4], tol=1e-9)


def test_union_of_shapes():
    ins, clr = inside_and_clearance("Two")
    P = rows([0.5, 0.5], [3.5, 0.5], [2, 0.5], [2.5, 0.5])
    same(ev(ins, P), [1, 1, 0, 0])
    close(ev(clr, P)[:, 0], [0, 0, 1, 0.5])  # the nearer of the two squares


# ---- clocks -------------------------------------------------------------------------------------------
def test_clocks_in_interrupts():
    clocks = "clock odo = distance(x[1])"
    m = model(system(clocks=clocks) + "law k: u = x\n"
              "interrupt a: t >= 2\ninterrupt b: dist > 1.5\ninterrupt c: odo > 0.5\n"
              "interrupt d: t >= 1 and dist < 3 or x[1] < 0\n")
    assert [(c.name, c.kind, c.coords) for c in m.system.clocks] == [
        ("t", "time", ()), ("dist", "distance", (0, 1)), ("odo", "distance", (0,))]
    X = rows([1, 1], [1, 1], [1, 1], [-1, 1])
    C = rows([0, 0, 0], [2, 1, 1], [3, 2, 0.25], [0, 5, 0])  # columns t, dist, odo
    same(ev(m.interrupts["a"].cond, X, C=C), [0, 1, 1, 0])
    same(ev(m.interrupts["b"].cond, X, C=C), [0, 0, 1, 1])
    same(ev(m.interrupts["c"].cond, X, C=C), [0, 1, 0, 0])
    same(ev(m.interrupts["d"].cond, X, C=C), [0, 1, 1, 1])
    assert isinstance(m.interrupts["c"].cond.args[0], ClockRef) and m.interrupts["c"].cond.args[0].index == 2


def test_steps_clock_of_a_discrete_system():
    m = model(system("x = [0, 0]", 2, "discrete", "clock odo = distance(x)") + "law k: u = x\n"
              "interrupt s: steps >= 3\ninterrupt o: odo >= 2\n")
    assert [(c.name, c.coords) for c in m.system.clocks] == [("steps", ()), ("dist", (0, 1)), ("odo", (0, 1))]
    C = rows([2, 0, 2], [3, 0, 1.5])
    same(ev(m.interrupts["s"].cond, np.zeros((2, 2)), C=C), [0, 1])
    same(ev(m.interrupts["o"].cond, np.zeros((2, 2)), C=C), [1, 0])


def test_distance_clock_of_a_slice():
    m = model(system("x = [0, 0, 0]", 3, clocks="clock c = distance(x[2..3])\n  clock d = distance(x[3], x[1])")
              + "law k: u = x\n")
    assert m.system.clocks[2].coords == (1, 2)
    assert m.system.clocks[3].coords == (2, 0)


# ---- families -------------------------------------------------------------------------------------------
def test_interrupt_family_expands_with_index_substituted():
    m = model(system() + "law k: u = x\ninterrupt xi[j in 1..5]: x[2]^2 < 0.75^j\n")
    assert list(m.interrupts) == [f"xi[{j}]" for j in range(1, 6)]
    for j in range(1, 6):
        bound = m.interrupts[f"xi[{j}]"].cond.args[1]
        assert isinstance(bound, Const) and float(bound.value) == 0.75**j  # folded
    # x2^2 = 0.64 and 0.36 against 0.75, 0.5625, 0.421875, 0.31640625, 0.2373046875
    X = rows([0, 0.8], [0, -0.6])
    got = np.stack([ev(m.interrupts[f"xi[{j}]"].cond, X) for j in range(1, 6)], axis=1)
    same(got, [[1, 0, 0, 0, 0], [1, 1, 1, 0, 0]])
    close(compile_margin(m.interrupts["xi[1]"].cond)(X, None, None), [0.75 - 0.64, 0.75 - 0.36])


def test_two_index_family():
    m = model(system() + "law k: u = x\ninterrupt w[i in 1..2, j in 1..3]: x[i] > j\n")
    assert list(m.interrupts) == ["w[1, 1]", "w[1, 2]", "w[1, 3]", "w[2, 1]", "w[2, 2]", "w[2, 3]"]
    X = rows([2.5, 0.5])
    same([ev(m.interrupts[k].cond, X)[0] for k in m.interrupts], [1, 1, 0, 0, 0, 0])


def test_law_family():
    laws = model(system() + "law push[j in 1..3]: u = j * x + [j, 0]\n").laws
    for j in (1, 2, 3):
        close(ev(laws[f"push[{j}]"].assigns[0], rows([1, 2])), [[j + j, 2 * j]])


# ---- margins -------------------------------------------------------------------------------------------
MARGIN_X = rows([0.5, 1], [0.5, -1], [3, 1])
MARGIN_CASES = [
    ("x[1] < 2", [1.5, 1.5, -1]),  # 2 - x1
    ("x[1] <= 2", [1.5, 1.5, -1]),
    ("x[1] > 2", [-1.5, -1.5, 1]),  # x1 - 2
    ("x[1] >= 2", [-1.5, -1.5, 1]),
    ("x[1] < 2 and x[2] > 0", [1, -1, -1]),  # min(2 - x1, x2)
    ("x[1] < 2 or x[2] > 0", [1.5, 1.5, 1]),  # max(2 - x1, x2)
    ("not x[1] < 2", [-1.5, -1.5, 1]),
    ("not (x[1] < 2 and x[2] > 0)", [-1, 1, 1]),
    ("x[2]^2 < 0.75", [0.75 - 1, 0.75 - 1, 0.75 - 1]),
    ("true", [1, 1, 1]),
    ("false", [-1, -1, -1]),
]


@pytest.mark.parametrize("expr,want", MARGIN_CASES, ids=[c[0] for c in MARGIN_CASES])
def test_margin_values(expr, want):
    got = compile_margin(cond(expr))(MARGIN_X, None, None)
    assert got.shape == (3,)
    close(got, want)


def test_margin_sign_agrees_with_the_condition():
    text = (OBSTACLES + system() + "law k: u = x\n"
            "interrupt i: (inside(x, R) or x[2] > 2.5) and not inside(x, T) or (x[1] + x[2] < -3 and x[1] != -1)\n")
    ir = model(text).interrupts["i"].cond
    # points on a grid offset from every boundary
    g = np.linspace(-4.13, 4.29, 23)
    X = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    holds = ev(ir, X)
    margin = compile_margin(ir)(X, None, None)
    assert holds.any() and not holds.all()
    np.testing.assert_array_equal(margin > 0, holds)
    np.testing.assert_array_equal(margin < 0, ~holds)


def test_margin_of_a_grid_lookup_is_its_sign():
    ir = cond("g[x]", "x = g.start", GRID, "discrete")
    close(compile_margin(ir)(rows([0, 1], [1, 0]), None, None), [1, -1])


def test_margin_accepts_the_state_alone():
    # compile_expr's callables take f(X) with U and C optional; a level function of an
    # interrupt of the state only should too.
    close(compile_margin(cond("x[1] < 2"))(rows([0.5, 0])), [1.5])


# ---- complex-step derivatives ----------------------------------------------------------------------------
JVP_CASES = [
    # (expression, size of u, X, V, hand derivative)
    ("x[1]^2 * x[2]", 0, [2, 3], [1, 0], 2 * 2 * 3),  # d/dx1 = 2 x1 x2
    ("x[1]^2 * x[2]", 0, [2, 3], [0, 1], 4),  # d/dx2 = x1^2
    ("x[1]^2 * x[2]", 0, [2, 3], [1, 1], 16),
    ("sin(x[1]) * exp(x[2])", 0, [0, 0], [1, 0], 1),  # cos(0) e^0
    ("sin(x[1]) * exp(x[2])", 0, [PI / 2, LN2], [0, 1], 2),  # sin(pi/2) e^ln2
    ("norm(x)", 0, [3, 4], [1, 0], 3 / 5),  # x1 / |x|
    ("norm(x)", 0, [3, 4], [0, 1], 4 / 5),
    ("atan2(x[2], x[1])", 0, [1, 1], [1, 0], -0.5),  # -x2 / (x1^2 + x2^2)
    ("atan2(x[2], x[1])", 0, [1, 1], [0, 1], 0.5),  # x1 / (x1^2 + x2^2)
    ("abs(x[1])", 0, [-2, 0], [1, 0], -1),
    ("max(x[1], x[2])", 0, [1, 2], [1, 0], 0),
    ("max(x[1], x[2])", 0, [1, 2], [0, 1], 1),
    ("min(x)", 0, [1, 2], [3, 5], 3),
    ("if x[1] > 0 then x[1]^2 else -x[1]", 0, [3, 0], [1, 0], 6),
    ("if x[1] > 0 then x[1]^2 else -x[1]", 0, [-3, 0], [1, 0], -1),
    ("clamp(x[1], 0, 1)", 0, [0.5, 0], [1, 0], 1),
    ("clamp(x[1], 0, 1)", 0, [2, 0], [1, 0], 0),
    ("sqrt(x[1])", 0, [4, 0], [1, 0], 1 / (2 * 2)),
    ("log(x[1])", 0, [2, 0], [1, 0], 0.5),
    ("tanh(x[1])", 0, [0, 0], [1, 0], 1),
    ("x[1] / x[2]", 0, [1, 2], [0, 1], -1 / 4),  # -x1 / x2^2
    ("dot(x, x)", 0, [1, 2], [1, 1], 2 * (1 + 2)),
    ("2^x[1]", 0, [3, 0], [1, 0], 8 * LN2),
    ("floor(x[1]) + sign(x[2])", 0, [1.5, 2], [1, 1], 0),
    ("[[1, 0.1], [0, -1]] * x", 2, [2, 3], [1, 1], [1.1, -1]),  # A V
    ("x[1] * x", 2, [2, 3], [1, 0], [1 * 2 + 2 * 1, 1 * 3 + 2 * 0]),  # d(x1 x) = dx1 x + x1 dx = [4, 3]
]


@pytest.mark.parametrize("expr,size,X,V,want", JVP_CASES, ids=[f"{c[0]} @ {c[2]} along {c[3]}" for c in JVP_CASES])
def test_jvp_matches_hand_derivatives(expr, size, X, V, want):
    f = compile_expr(law(expr, size))
    got = jvp(f, rows(X), rows(V))
    close(got, [want], tol=1e-12)


def test_jvp_of_obstacle_distances():
    ins, clr = inside_and_clearance("R")
    f = compile_expr(clr)
    close(jvp(f, rows([3, 0.5]), rows([1, 0]))[:, 0], [1])  # moving away from the edge x1 = 2
    # from (-1, -1) the nearest point is corner (0, 0): gradient (-1, -1) / sqrt(2); along (1, 1): -sqrt(2)
    close(jvp(f, rows([-1, -1]), rows([1, 1]))[:, 0], [-math.sqrt(2)])
    g = compile_margin(ins)
    close(jvp(g, rows([3, 0.5]), rows([1, 0])), [-1])  # margin = -distance outside
    close(jvp(g, rows([1, 0.3]), rows([0, 1])), [1])  # margin = depth = distance to x2 = 0
    _, clr_t = inside_and_clearance("T")
    close(jvp(compile_expr(clr_t), rows([4, 3]), rows([1, 0]))[:, 0], [3 / 5])  # (3 x1 + 4 x2 - 12) / 5


def test_jvp_through_inputs_and_clocks():
    m = model(system() + "law k: u = x\ninterrupt a: t >= 2 and dist < 5\ncost { running: norm(u) }\n")
    X, V = rows([0, 0]), rows([0, 0])
    # running cost norm(u) at u = [3, 4] along du = [1, 0]: 3 / 5
    close(jvp(compile_expr(m.cost.running), X, V, U=rows([3, 4]), dU=rows([1, 0])), [0.6])
    close(jvp(compile_expr(m.cost.running), X, V, U=rows([3, 4])), [0])  # no du: no change
    # margin min(t - 2, 5 - dist) at t = 2.5, dist = 4: min(0.5, 1) = t - 2, so along
    # dC = [1, 1] the derivative is +1; at t = 3, dist = 4.5: min(1, 0.5) = 5 - dist, so -1
    g = compile_margin(m.interrupts["a"].cond)
    C = rows([2.5, 4])
    close(g(X, None, C), [0.5])
    close(jvp(g, X, V, C=C, dC=rows([1, 1])), [1])
    close(jvp(g, X, V, C=rows([3, 4.5]), dC=rows([1, 1])), [-1])


def test_jvp_of_the_planar_flow_under_a_law():
    m = mdl.check(path="programs/planar.mdl")
    f, k1 = compile_expr(m.system.flow[0]), compile_expr(m.laws["k1"].assigns[0])
    X, V = rows([2, 3]), rows([1, 1])
    U, dU = k1(X), jvp(k1, X, V)
    close(U, [[2.3, -3]])
    close(jvp(f, X, V, U=U, dU=dU), [[1.1, -1]])  # x' = u = A x: d = A V


# ---- affine degree -------------------------------------------------------------------------------------
DEGREE_CASES = [
    ("[1, 2]", 2, 0),
    ("3 * [1, 2] - 1", 2, 0),
    ("0", 2, 0),
    ("[[1, 0.1], [0, -1]] * x", 2, 1),
    ("2*x + [1, 0]", 2, 1),
    ("-x", 2, 1),
    ("x / 2", 2, 1),
    ("x - [1, 1]", 2, 1),
    ("[x[2], x[1]]", 2, 1),
    ("x[1] * [1, 2]", 2, 1),
    ("x[1]", 2, 1),  # a scalar law broadcast to the input vector
    ("sum(x)", 0, 1),
    ("x[1]^2", 0, 2),
    ("sin(x[1])", 0, 2),
    ("if x[1] > 0 then x else -x", 2, 2),
    ("x[1] * x", 2, 2),
    ("1 / x[1]", 0, 2),
    ("norm(x)", 0, 2),
    ("[[x[1], 0], [0, 1]] * x", 2, 2),
]


@pytest.mark.parametrize("expr,size,want", DEGREE_CASES, ids=[c[0] for c in DEGREE_CASES])
def test_affine_degree(expr, size, want):
    assert affine_degree(law(expr, size)) == want


def test_affine_degree_of_a_flow():
    m = model("system continuous {\n state x = [1, 1]\n input u[2]\n flow x' = [[0, 1], [-1, 0]] * x + u\n}\n"
              "law k: u = x\n")
    assert affine_degree(m.system.flow[0]) == 2  # the input is unknown: not affine
    assert affine_degree(m.system.flow[0].args[0]) == 1


def test_affine_degree_of_a_flow_under_an_affine_law():
    # input_degree is ((start offset of an input var, degree of its law), ...), as
    # mdl/sim/compile/compiled_system.py passes it: planar's x' = u under k1 (degree 1) is affine as a whole,
    # under a nonlinear law it is not, and an input left out counts as unknown.
    m = mdl.check(path="programs/planar.mdl")
    flow = m.system.flow[0]
    k1 = m.laws["k1"].assigns[0]
    assert affine_degree(flow, ((0, affine_degree(k1)),)) == 1
    assert affine_degree(flow, ((0, 0),)) == 0  # a constant law: x' constant
    assert affine_degree(flow, ((0, 2),)) == 2
    assert affine_degree(flow, ((5, 1),)) == 2


# ---- shapes ----------------------------------------------------------------------------------------------
SHAPE_CASES = [
    # (law expression, size of u or None for a sub-expression, row-shape of the result)
    ("x[1] * x[2]", 0, ()),
    ("7", 0, ()),
    ("[[1, 0.1], [0, -1]] * x", 2, (2,)),
    ("[1, 2]", 2, (2,)),
    ("x[2]", 2, (2,)),
]


@pytest.mark.parametrize("B", [1, 7])
@pytest.mark.parametrize("expr,size,shape", SHAPE_CASES, ids=[c[0] for c in SHAPE_CASES])
def test_result_shapes(B, expr, size, shape):
    X = np.tile([2.0, 3.0], (B, 1))
    got = ev(law(expr, size), X)
    assert got.shape == (B,) + shape


@pytest.mark.parametrize("B", [1, 7])
def test_matrix_and_condition_shapes(B):
    X = np.tile([2.0, 3.0], (B, 1))
    X[:, 0] = np.arange(B)  # rows differ
    ir = law("([[x[1], 1], [2, x[2]]] * [[1, 0], [0, 2]]) * [1, 1]")
    assert ir.args[0].op == "matmat"
    mat = ev(ir.args[0], X)  # [[x1, 1], [2, x2]] @ diag(1, 2) = [[x1, 2], [2, 2 x2]]
    assert mat.shape == (B, 2, 2)
    close(mat[:, 0, 0], np.arange(B))
    close(mat[:, 1, 1], [6] * B)
    const_mat = ev(law("[[1, 0.1], [0, -1]] * x").args[0], X)
    assert const_mat.shape == (B, 2, 2)
    got = ev(cond("x[1] > 2"), X)
    assert got.shape == (B,) and got.dtype == bool
    same(got, np.arange(B) > 2)
    got = compile_margin(cond("x[1] > 2"))(X, None, None)
    assert got.shape == (B,)
    close(got, np.arange(B) - 2.0)
    g = jvp(compile_expr(law("x[1] * x")), X, np.ones_like(X))
    assert g.shape == (B, 2)
    close(g, X + X[:, :1])  # d(x1 x) along (1, 1) = x + x1
