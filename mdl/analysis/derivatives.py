"""Derivatives of a mode for the analysis of Appendix A: flow Jacobians, gradients, kinks.

By the complex step on the numpy closures of the mode (mdl/sim/compile/closures.py): exact first
derivatives without cancellation; the variational equation is integrated by solve_ivp at
tight tolerance (an analysis, not the hot path).  Also the static checks of a guard and a
closed loop that would make the first-order analysis meaningless.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.integrate
import scipy.linalg

from ..base.errors import MdlRuntimeError
from ..model.ir import Apply, ClockRef, InputRef, Model, ModeModel, StateRef, walk
from ..model.optable import row
from ..sim.compile.compiled_system import CompiledMode

H_CS = 1e-30  # complex step: exact first derivatives, no cancellation
VAR_RTOL, VAR_ATOL = 1e-12, 1e-13  # the variational equation: an analysis, not the hot path


def _applied(ir):
    """(op, data, its row of the operation table) for every operation of an expression."""
    for node in walk(ir):
        if isinstance(node, Apply):
            yield node.op, node.data, row(node.op, node.data)


def _name(op: str, data) -> str:
    return f"{data}()" if op == "call" else op


def step_uses(ir) -> list[str]:
    """Parts of a guard that make its level function a step function of the state."""
    found = []
    for op, data, r in _applied(ir):
        if op == "grid":
            found.append("a grid lookup")
        elif op == "cmp":
            if data in ("==", "!="):
                found.append(f"'{data}'")  # its margin is -|a - b|: a cusp on the surface itself
        elif r.smooth == "step":
            found.append(_name(op, data))
    return sorted(set(found))


def kink_uses(ir) -> list[str]:
    """Parts of a guard where its level function may have a kink (continuous, no slope)."""
    return sorted({_name(op, d) for op, d, r in _applied(ir) if r.smooth in ("kink", "switch")})


def jump_uses(model: Model, mode: ModeModel) -> list[str]:
    """Parts of a closed loop that may make its field jump inside a mode."""
    irs = list(mode.law.assigns) + list(model.system.flow)
    return sorted({_name(op, d) for ir in irs for op, d, r in _applied(ir)
                   if op != "cmp" and r.smooth in ("switch", "step")})


def static_checks(model: Model, mode: ModeModel, k: int, name: str) -> list[str]:
    """Refuse a step-function guard; warn of a closed loop that may jump inside the mode."""
    steps = step_uses(mode.interrupt.cond)
    if steps:
        raise MdlRuntimeError(f"switch {k} ({name}): the interrupt '{mode.interrupt.key}' is a step function of "
                              f"the state (it uses {', '.join(steps)}), so its switching time has no derivative")
    jumps = jump_uses(model, mode)
    if jumps:
        return [f"switch {k} ({name}): the closed loop uses {', '.join(jumps)}; a discontinuity of the vector "
                "field crossed inside the mode is not accounted for"]
    return []


def coord_names(model: Model, cm: CompiledMode) -> list[str]:
    names = []
    for v in model.system.states:
        names.extend([f"{v.name}[{i + 1}]" for i in range(v.size)] if v.shape else [v.name])
    clocks = model.system.clocks
    names.append(clocks[0].name)
    names.extend(clocks[k].name for k in cm.layout.integral_clocks)
    return names


# ---- derivatives ----------------------------------------------------------------------------
def refs(ir):
    """The leaves of an expression: constants, states, inputs, clocks."""
    return (node for node in walk(ir) if not isinstance(node, Apply))


def seen_columns(cm: CompiledMode) -> list[int]:
    """Columns of Y a guard reads: x (also through the law's inputs) and its clocks."""
    lay = cm.layout
    found = list(refs(cm.mode.interrupt.cond))
    cols = list(range(lay.n)) if any(isinstance(r, (StateRef, InputRef)) for r in found) else []
    cols += sorted({lay.clock_cols[r.index] for r in found if isinstance(r, ClockRef)})
    return cols or lay.of("state", "time", "distance")


def evolving(cm: CompiledMode) -> list[int]:
    """Columns of Y that depend on the start state: x and the integral clocks (not t, cost)."""
    return cm.layout.of("state", "distance")


def variational(cm: CompiledMode, rates, x: np.ndarray, tau: float, rows: int, **options):
    """The mode from x over [0, tau] with its variational equation (solve_ivp's solution).

    ``rates(X, t)`` gives the rates of ``rows`` evolving columns of Y (Layout.columns: x, then
    the integral clocks, then any others) at a batch of states at time t of the mode
    (only a discounted running cost depends on t), complex-safe; the
    solution's vector is z = [x, the integral clocks, Psi], with Psi (rows, n) the
    derivative of those columns with respect to the start state (the identity on x at 0).
    The rates depend on t only through a weight, so Psi' = (d rates / dx) Psi_x,
    with the Jacobian by the complex step.  ``options`` go to solve_ivp.
    """
    lay = cm.layout
    n, k = lay.n, len(lay.integral_clocks)
    probe = 1j * H_CS * np.vstack([np.zeros(n), np.eye(n)])

    def rhs(s, z):
        X = z[None, :n] + probe
        with np.errstate(all="ignore"):
            R = rates(X, s)
        J = (R[1:].imag / H_CS).T  # (rows, n)
        return np.concatenate([R[0, :n + k].real, (J @ z[n + k:n + k + n * n].reshape(n, n)).ravel()])

    z0 = np.concatenate([x, np.zeros(k), np.eye(n).ravel(), np.zeros((rows - n) * n)])
    sol = scipy.integrate.solve_ivp(rhs, (0.0, tau), z0, method="DOP853", rtol=VAR_RTOL, atol=VAR_ATOL, **options)
    if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
        raise MdlRuntimeError(f"mode {cm.mode.key}: the variational equation could not be integrated "
                              f"over its {tau:.6g} time units ({sol.message})")
    return sol


def flow_jacobian(cm: CompiledMode, x: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Psi = dY_evolving(tau)/dx (m, n) and the integral clocks at tau (k,)."""
    lay = cm.layout
    n, k = lay.n, len(lay.integral_clocks)
    if cm.affine is not None:  # Y' = M [Y; 1] with no integral clocks: Phi = e^{A tau}
        return scipy.linalg.expm(cm.affine[:n, :n] * tau), np.zeros(0)
    m = n + k
    if tau <= 0:
        return np.vstack([np.eye(n), np.zeros((k, n))]), np.zeros(k)
    columns = [lay.columns[j] for j in evolving(cm)]
    z = variational(cm, lambda X, t=0.0: cm.rates(X, cm.law(X), columns, t=t), x, tau, m).y[:, -1]
    return z[m:].reshape(m, n), z[n:m]


def gradient(cm: CompiledMode, Y: np.ndarray, cols: list[int]) -> np.ndarray:
    """d level / d Y[cols] at one augmented state, by the complex step."""
    Yc = np.repeat(Y[None, :], len(cols), axis=0).astype(complex)
    Yc[np.arange(len(cols)), cols] += 1j * H_CS
    with np.errstate(all="ignore"):
        return np.imag(cm.level(Yc)) / H_CS


def kink(cm: CompiledMode, Y: np.ndarray, cols: list[int], grad: np.ndarray):
    """The first column along which the level function has a kink at Y, or None.

    One-sided slopes differ by O(h) for a smooth function and by O(1) at a kink, so the
    gap between them shrinks tenfold with the step only when the function is smooth.
    """
    def gap(rel):
        hs = rel * (1.0 + np.abs(Y[cols]))
        P = np.repeat(Y[None, :], len(cols), axis=0)
        M = P.copy()
        P[np.arange(len(cols)), cols] += hs
        M[np.arange(len(cols)), cols] -= hs
        with np.errstate(all="ignore"):
            g0 = float(np.real(cm.level(Y[None, :]))[0])
            fwd = (np.real(cm.level(P)) - g0) / hs
            bwd = (g0 - np.real(cm.level(M))) / hs
        return fwd, bwd

    f1, b1 = gap(1e-5)
    f2, b2 = gap(1e-6)
    scale = max(float(np.max(np.abs(grad))), float(np.max(np.abs(f2))), float(np.max(np.abs(b2))), 1e-300)
    d1, d2 = np.abs(f1 - b1), np.abs(f2 - b2)
    bad = (~np.isfinite(d2)) | ((d2 > 1e-6 * scale) & (d2 > 0.5 * d1))
    if bad.any():
        j = int(np.argmax(bad))
        return j, float(f2[j]), float(b2[j])
    return None


def flip_radius(cm: CompiledMode, x_start: np.ndarray, prefix: np.ndarray) -> float:
    """|g| / |grad_x g . prefix| at the mode's entry (clocks at zero); inf if flat."""
    n = cm.layout.n
    Y = np.zeros(cm.layout.width)
    Y[:n] = x_start
    with np.errstate(all="ignore"):
        g = float(np.real(cm.level(Y[None, :]))[0])
        w = np.linalg.norm(gradient(cm, Y, list(range(n))) @ prefix)
        return float(abs(g) / w) if w > 0 else math.inf
