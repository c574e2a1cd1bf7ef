"""Appendix A: how the final state of a mode string, and its optimality, depend on x0.

Three analyses of one program (a mode string) run from x0:

``sensitivity``
    The first-order map dx_f/dx0 through every switch, with a transversality margin per
    switch and a warning where a switch grazes its interrupt surface.
``monte_carlo``
    Perturbed starts run through the same string in one batch per mode: the spread of the
    final states against the linear prediction S dx0.
``optimality``
    Exact re-solves (explore + DP) from perturbed starts: is the string still optimal, and
    within what radius.

The saltation form, and why
---------------------------
Mode i starts at its switch state xi_{i-1} with all of its clocks at zero (Lebesgue
sampling: every mode has its own clock) and runs on the augmented state
Y = [x, t, clocks..., cost] until its level function g_i(Y) reaches 0.  Perturb the start
by dx.  With Psi_i = dY(tau_i)/dx the solution of the variational equation
Psi' = (dF_i/dY) Psi, Psi(0) = [I; 0] (for an affine mode, Phi_i = expm(A_i tau_i)),

    g_i(Y(tau_i + dtau)) = 0  =>  grad g_i . (Psi_i dx + F_i dtau) = 0
                           =>  dtau_i = -grad g_i . Psi_i dx / L_F g_i,
    dxi_i = [Psi_i dx + F_i dtau_i]_x.

For a guard over the state only this is exactly the paper's formula,
dxi_i = (I - f_i grad g_i^T / L_f g_i) Phi_i dx.  A guard over the time in mode t costs
nothing extra: t does not depend on x0 (its row of Psi is 0) and L_F g contains the dg/dt
term through F_t = 1; a guard over a distance clock adds the clock's own row of Psi
(d|f_c|/dx integrated along the mode).  The analysis composes these per-mode maps:
S = J_N ... J_1 with J_i = dxi_i / dxi_{i-1}; a no-op mode is the identity.

The general saltation matrix S_gen = I + (f_{i+1} - f_i) grad g^T / (grad g . f_i)
compares the two trajectories at equal absolute time just before and after a switch.  It
gives the same answer only when the chain is closed by the projection of the final
event, P_N = I - f_N grad g_N^T / L_f g_N (equivalently: f_{N+1} = 0, the state stops when
the program ends), because P_{i+1} Phi_{i+1} f_{i+1} = P_{i+1} f_{i+1}(xi_{i+1}) = 0
annihilates the extra term; without it one gets the sensitivity at the nominal final
*time*, which the finite-difference test rejects (tests/test_robust.py).  The general form
also needs the clock resets spelled out, which the per-mode form gets for free: hence the
paper's form, mode by mode.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.integrate
import scipy.linalg

from .dp import solve
from .errors import MdlRuntimeError
from .explorer import Explorer, explore
from .interpreter import Trace, simulate
from .model import Apply, ClockRef, InputRef, Model, ModeModel, ProgramModel, StateRef
from .simulator import CAUSES, NOOP, run_mode
from .system import CompiledMode, CompiledSystem

H_CS = 1e-30  # complex step: exact first derivatives, no cancellation
VAR_RTOL, VAR_ATOL = 1e-12, 1e-13  # the variational equation: an analysis, not the hot path
DEFAULT_MC_SAMPLES = 200
DEFAULT_OPT_SAMPLES = 8
STEP_CALLS = ("sign", "floor", "ceil")
JUMP_OPS = ("cond", "grid", "inside")  # may make a closed loop discontinuous


# ---- records --------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Switch:
    """The first-order analysis of one mode of the string.

    Attributes
    ----------
    index : int
        1-based position in the string.
    mode, cause : str
        The mode's name; "interrupt", or "noop" (the identity).
    tau : float
        Duration of the mode.
    start, state : ndarray, shape (n,)
        State where the mode starts and where it switches (x_h).
    phi : ndarray, shape (n, n)
        Flow Jacobian of the state over the mode (the paper's Phi_i).
    dtau : ndarray, shape (n,)
        Gradient of the switching time with respect to the mode's start state.
    jacobian : ndarray, shape (n, n)
        d state / d start = phi + outer(field, dtau).
    saltation : ndarray, shape (n, n)
        jacobian @ inv(phi); I - f grad g^T / L_f g for a guard over the state only.
    field : ndarray, shape (n,)
        f_i at the switch.
    grad : ndarray, shape (w,)
        Gradient of the level function over [x, t, integral clocks] at the switch.
    rate : float
        L_F g = grad . F, the rate of the level function along the flow.
    transversality : float
        |L_F g| / (|grad g| |F|) in [0, 1] over the coordinates the guard reads: the
        cosine between the flow and the surface normal; NaN for a no-op.
    flip_radius : float
        First-order size of the perturbation of x0 that would flip whether the interrupt
        holds at the mode's entry, |g| / |grad_x g . S_prefix|: beyond it a no-op appears
        or disappears and the string's switching structure changes (inf if it cannot).
    """

    index: int
    mode: str
    cause: str
    tau: float
    start: np.ndarray
    state: np.ndarray
    phi: np.ndarray
    dtau: np.ndarray
    jacobian: np.ndarray
    saltation: np.ndarray
    field: np.ndarray
    grad: np.ndarray
    rate: float
    transversality: float
    flip_radius: float


@dataclass(frozen=True, eq=False)
class Sensitivity:
    """dx_f/dx0 of one program run; ``status`` is "ok" or "grazing"."""

    status: str
    message: str
    matrix: np.ndarray  # (n, n)
    x0: np.ndarray
    final_state: np.ndarray
    switches: tuple[Switch, ...]
    warnings: tuple[str, ...]
    graze_tol: float
    trace: Trace

    @property
    def margins(self) -> tuple[float, ...]:
        """Transversality of every switch (NaN for a no-op)."""
        return tuple(s.transversality for s in self.switches)

    @property
    def flip_radius(self) -> float:
        """The smallest first-order perturbation of x0 that changes the switching structure."""
        return min((s.flip_radius for s in self.switches), default=math.inf)

    @property
    def singular_values(self) -> np.ndarray:
        with np.errstate(all="ignore"):
            if not np.all(np.isfinite(self.matrix)):
                return np.full(self.matrix.shape[0], np.nan)
            return np.linalg.svd(self.matrix, compute_uv=False)


@dataclass(frozen=True, eq=False)
class MonteCarlo:
    """Perturbed runs of one program against the linear prediction.

    ``deltas`` (samples, n) are the perturbations of x0, ``final_states`` (samples, n) where
    each run ended (NaN rows for chi-infinity), ``causes`` the cause of the mode that ended
    each run.  Spreads are |x_f - x_f0|, errors |x_f - x_f0 - S dx0| over finite runs;
    ``relative_error`` = error_mean / spread_mean; ``linear_max`` = sigma_max(S) radius,
    the largest spread the linear model allows on the ball (for normal perturbations
    sigma_max(S) radius sqrt(n)).  ``changed`` counts finite runs whose pattern of no-ops
    differs from the nominal one: the switching structure changed, which no linear model
    follows.
    """

    radius: float
    samples: int
    distribution: str
    finite: int
    chi: int
    chi_causes: tuple[tuple[str, int], ...]
    changed: int
    spread_mean: float
    spread_max: float
    error_mean: float
    error_max: float
    relative_error: float
    linear_max: float
    spread_per_radius: float
    nominal: np.ndarray
    deltas: np.ndarray
    final_states: np.ndarray
    causes: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class Optimality:
    """Is the string still optimal from perturbed starts (exact re-solves)?

    ``fraction`` of the ``samples`` starts for which the string's cost is within ``tol``
    of the re-solved optimum; ``radius_estimate`` the smallest of the per-direction
    bisection estimates and the norms of failing samples (``censored`` when nothing
    failed: the string stayed optimal everywhere looked, the estimate is then ``radius``).
    """

    status: str  # "ok", or "not_optimal" when the string is not optimal at x0 itself
    message: str
    radius: float
    horizon: int
    samples: int
    fraction: float
    radius_estimate: float
    censored: bool
    nominal_cost: float
    nominal_best: float
    gaps: tuple[float, ...]  # cost of the string minus the re-solved optimum, per sample
    direction_radii: tuple[float, ...]
    solves: int
    seconds: float


@dataclass(frozen=True, eq=False)
class RobustReport:
    """Everything ``mdl robust`` reports about one program."""

    status: str  # "ok" or "grazing"
    message: str
    problem: str
    program: tuple[str, ...]
    radius: float
    sensitivity: Sensitivity
    monte_carlo: MonteCarlo | None
    optimality: Optimality | None
    warnings: tuple[str, ...]


# ---- checks ---------------------------------------------------------------------------------
def _modes_of(program) -> tuple[ModeModel, ...]:
    if isinstance(program, ProgramModel):
        return program.flat()
    return tuple(program)


def _check_radius(radius: float) -> float:
    r = float(radius)
    if not math.isfinite(r) or r <= 0:
        raise MdlRuntimeError(f"the perturbation radius must be a positive number, got {radius}")
    return r


def _check_samples(samples: int, what: str = "samples") -> int:
    if int(samples) != samples or samples < 1:
        raise MdlRuntimeError(f"the number of {what} must be a positive whole number, got {samples}")
    return int(samples)


def _with_x0(model: Model, x0) -> Model:
    if x0 is None:
        return model
    x = np.array(x0, dtype=float)
    if x.shape != (model.system.n,):
        raise MdlRuntimeError(f"the start state has {x.size} components, the system has {model.system.n}")
    return dataclasses.replace(model, system=dataclasses.replace(model.system, x0=x))


def _ops(ir):
    """(op, data) of every operation in an expression tree."""
    if isinstance(ir, Apply):
        yield ir.op, ir.data
        for a in ir.args:
            yield from _ops(a)


def _step_uses(ir) -> list[str]:
    """Parts of a guard that make its level function a step function of the state."""
    found = []
    for op, data in _ops(ir):
        if op == "grid":
            found.append("a grid lookup")
        elif op == "call" and data in STEP_CALLS:
            found.append(f"{data}()")
        elif op == "cmp" and data in ("==", "!="):
            found.append(f"'{data}'")  # its margin is -|a - b|: a cusp on the surface itself
    return sorted(set(found))


def _kink_uses(ir) -> list[str]:
    return sorted({f"{d}()" for op, d in _ops(ir) if op == "call" and d in ("abs", "min", "max", "clamp", "norm")}
                  | {op for op, _ in _ops(ir) if op in ("and", "or", "inside", "cond")})


def _jump_uses(model: Model, mode: ModeModel) -> list[str]:
    irs = list(mode.law.assigns) + list(model.system.flow)
    return sorted({op if op != "call" else f"{d}()" for ir in irs for op, d in _ops(ir)
                   if op in JUMP_OPS or (op == "call" and d in STEP_CALLS)})


def _coord_names(model: Model, cm: CompiledMode) -> list[str]:
    names = []
    for v in model.system.states:
        names.extend([f"{v.name}[{i + 1}]" for i in range(v.size)] if v.shape else [v.name])
    clocks = model.system.clocks
    names.append(clocks[0].name)
    names.extend(clocks[k].name for k in cm.layout.integral_clocks)
    return names


# ---- derivatives ----------------------------------------------------------------------------
def _refs(ir):
    if isinstance(ir, Apply):
        for a in ir.args:
            yield from _refs(a)
    else:
        yield ir


def _seen_columns(cm: CompiledMode) -> list[int]:
    """Columns of Y a guard reads: x (also through the law's inputs) and its clocks."""
    lay = cm.layout
    refs = list(_refs(cm.mode.interrupt.cond))
    cols = list(range(lay.n)) if any(isinstance(r, (StateRef, InputRef)) for r in refs) else []
    cols += sorted({lay.clock_cols[r.index] for r in refs if isinstance(r, ClockRef)})
    return cols or list(range(lay.n + 1 + len(lay.integral_clocks)))


def _evolving(cm: CompiledMode) -> list[int]:
    """Columns of Y that depend on the start state: x and the integral clocks (not t, cost)."""
    lay = cm.layout
    return list(range(lay.n)) + list(range(lay.n + 1, lay.n + 1 + len(lay.integral_clocks)))


def _flow_jacobian(cm: CompiledMode, x: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Psi = dY_evolving(tau)/dx (m, n) and the integral clocks at tau (k,)."""
    lay = cm.layout
    n, k = lay.n, len(lay.integral_clocks)
    if cm.affine is not None:  # Y' = M [Y; 1] with no integral clocks: Phi = e^{A tau}
        return scipy.linalg.expm(cm.affine[:n, :n] * tau), np.zeros(0)
    m = n + k
    if tau <= 0:
        return np.vstack([np.eye(n), np.zeros((k, n))]), np.zeros(k)
    rows = _evolving(cm)
    probe = np.zeros((n + 1, lay.width), dtype=complex)
    probe[1:, :n] += 1j * H_CS * np.eye(n)

    def rhs(s, z):
        Y = probe.copy()
        Y[:, :n] += z[:n]
        Y[:, n] = s
        Y[:, n + 1:n + 1 + k] += z[n:m]
        with np.errstate(all="ignore"):
            F = cm.field(Y)[:, rows]
        J = (F[1:].imag / H_CS).T  # (m, n): the evolving rows of dF/dx
        Psi = z[m:].reshape(m, n)
        return np.concatenate([F[0].real, (J @ Psi[:n]).ravel()])

    z0 = np.concatenate([x, np.zeros(k), np.vstack([np.eye(n), np.zeros((k, n))]).ravel()])
    sol = scipy.integrate.solve_ivp(rhs, (0.0, tau), z0, method="DOP853", rtol=VAR_RTOL, atol=VAR_ATOL)
    if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
        raise MdlRuntimeError(f"mode {cm.mode.key}: the variational equation could not be integrated "
                              f"over its {tau:.6g} time units ({sol.message})")
    z = sol.y[:, -1]
    return z[m:].reshape(m, n), z[n:m]


def _gradient(cm: CompiledMode, Y: np.ndarray, cols: list[int]) -> np.ndarray:
    """d level / d Y[cols] at one augmented state, by the complex step."""
    Yc = np.repeat(Y[None, :], len(cols), axis=0).astype(complex)
    Yc[np.arange(len(cols)), cols] += 1j * H_CS
    with np.errstate(all="ignore"):
        return np.imag(cm.level(Yc)) / H_CS


def _kink(cm: CompiledMode, Y: np.ndarray, cols: list[int], grad: np.ndarray):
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


def _flip_radius(cm: CompiledMode, x_start: np.ndarray, prefix: np.ndarray) -> float:
    """|g| / |grad_x g . prefix| at the mode's entry (clocks at zero); inf if flat."""
    n = cm.layout.n
    Y = np.zeros(cm.layout.width)
    Y[:n] = x_start
    with np.errstate(all="ignore"):
        g = float(np.real(cm.level(Y[None, :]))[0])
        w = np.linalg.norm(_gradient(cm, Y, list(range(n))) @ prefix)
        return float(abs(g) / w) if w > 0 else math.inf


def _switch(model: Model, cm: CompiledMode, index: int, seg, prefix: np.ndarray) -> Switch:
    lay = cm.layout
    n = lay.n
    x_start, x_h = np.array(seg.start_state), np.array(seg.state)
    name = model.mode_name(cm.mode)
    flip = _flip_radius(cm, x_start, prefix)
    if seg.cause == "noop":
        eye = np.eye(n)
        return Switch(index, name, "noop", 0.0, x_start, x_h, eye, np.zeros(n), eye, eye,
                      np.full(n, np.nan), np.full(n + 1, np.nan), math.nan, math.nan, flip)
    Psi, clocks_h = _flow_jacobian(cm, x_start, seg.duration)
    Y = np.zeros(lay.width)
    Y[:n], Y[n] = x_h, seg.duration
    Y[n + 1:n + 1 + clocks_h.size] = clocks_h
    cols = list(range(n + 1 + clocks_h.size))  # x, t, integral clocks: what a guard can see
    grad = _gradient(cm, Y, cols)
    where = f"switch {index} ({name})"
    if not np.all(np.isfinite(grad)):
        raise MdlRuntimeError(f"{where}: the level function of interrupt '{cm.mode.interrupt.key}' has no "
                              "gradient at the switch state (a domain error or a singular point)")
    kink = _kink(cm, Y, cols, grad)
    if kink is not None:
        j, fwd, bwd = kink
        coord = _coord_names(model, cm)[j]
        uses = _kink_uses(cm.mode.interrupt.cond)
        why = f"; it uses {', '.join(uses)}" if uses else ""
        raise MdlRuntimeError(f"{where}: the interrupt '{cm.mode.interrupt.key}' is not differentiable at the "
                              f"switch state: the one-sided slopes of its level function along {coord} are "
                              f"{fwd:.6g} and {bwd:.6g}{why}")
    with np.errstate(all="ignore"):
        F = np.real(cm.field(Y[None, :]))[0, cols]
        rate = float(grad @ F)
        ev = _evolving(cm)
        dtau = -(grad[[cols.index(c) for c in ev]] @ Psi) / rate
        phi = Psi[:n]
        jac = phi + np.outer(F[:n], dtau)
        saltation = np.linalg.solve(phi.T, jac.T).T
        # The cosine in the coordinates the guard depends on: a guard over the state alone
        # is not made to look grazing by the t component of the augmented flow.
        seen = _seen_columns(cm)
        transversality = abs(rate) / (np.linalg.norm(grad[seen]) * np.linalg.norm(F[seen]))
    return Switch(index, name, "interrupt", float(seg.duration), x_start, x_h, phi, dtau, jac, saltation,
                  F[:n].copy(), grad, rate, float(transversality), flip)


# ---- 1. sensitivity -------------------------------------------------------------------------
def sensitivity(
    model: Model,
    modes: ProgramModel | tuple[ModeModel, ...],
    x0: np.ndarray | None = None,
    system: CompiledSystem | None = None,
    graze_tol: float | None = None,
) -> Sensitivity:
    """First-order sensitivity dx_f/dx0 of a program's final state, through every switch.

    Parameters
    ----------
    model : Model
        A checked continuous problem.
    modes : ProgramModel or tuple of ModeModel
        The mode string.
    x0 : ndarray, shape (n,), optional
        Start state (default: the model's).
    system : CompiledSystem, optional
        Reuse compiled callables.
    graze_tol : float, optional
        Switches with transversality below this are flagged (default: simulate.graze_tol).

    Returns
    -------
    Sensitivity
        ``matrix`` (n, n), per-switch records and margins, warnings.

    Raises
    ------
    MdlRuntimeError
        An empty program, a discrete system, a run ending in chi-infinity, or a guard
        that is not differentiable at its switch.
    """
    modes = _modes_of(modes)
    if not modes:
        raise MdlRuntimeError("the program is empty: there is no final state to analyse")
    if not model.system.continuous:
        raise MdlRuntimeError("the robustness analysis of Appendix A is for continuous systems; "
                              f"'{model.name}' is discrete")
    tol = model.simulate.graze_tol if graze_tol is None else float(graze_tol)
    system = system or CompiledSystem(model)
    trace = simulate(model, modes, x0, system)
    if trace.status == "incomplete":
        raise MdlRuntimeError(f"the program does not complete, so its final state has no sensitivity: {trace.message}")
    warnings = [w for w in trace.warnings if not w.startswith("grazing")]
    switches, S = [], np.eye(model.system.n)
    for k, (mode, seg) in enumerate(zip(trace.modes, trace.segments), start=1):
        steps = _step_uses(mode.interrupt.cond)
        if steps and seg.cause != "noop":
            raise MdlRuntimeError(f"switch {k} ({seg.mode}): the interrupt '{mode.interrupt.key}' is a step "
                                  f"function of the state (it uses {', '.join(steps)}), so its switching time "
                                  "has no derivative")
        jumps = _jump_uses(model, mode)
        if jumps and seg.cause != "noop":
            warnings.append(f"switch {k} ({seg.mode}): the closed loop uses {', '.join(jumps)}; a discontinuity "
                            "of the vector field crossed inside the mode is not accounted for")
        sw = _switch(model, system.mode(mode), k, seg, S)
        if sw.cause == "interrupt" and not sw.transversality >= tol:
            warnings.append(f"grazing switch {k} ({seg.mode}): |L_f g| / (|grad g| |f|) = {sw.transversality:.3g} "
                            f"< {tol:.3g}; the first-order analysis does not hold near it")
        switches.append(sw)
        with np.errstate(all="ignore"):
            S = sw.jacobian @ S
    grazing = any(w.startswith("grazing") for w in warnings)
    status = "grazing" if grazing else "ok"
    message = ("a switch grazes its interrupt surface: the linear model is not valid there" if grazing
               else f"{len(switches)} switches, all transversal")
    return Sensitivity(status, message, S, np.array(trace.x0), np.array(trace.final_state), tuple(switches),
                       tuple(warnings), tol, trace)


# ---- 2. Monte Carlo -------------------------------------------------------------------------
def _draw(rng: np.random.Generator, samples: int, n: int, radius: float, distribution: str) -> np.ndarray:
    if distribution == "normal":  # N(0, radius^2 I)
        return radius * rng.standard_normal((samples, n))
    if distribution != "ball":
        raise MdlRuntimeError(f"unknown perturbation distribution '{distribution}' (ball or normal)")
    d = rng.standard_normal((samples, n))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return radius * d * rng.random((samples, 1)) ** (1.0 / n)  # uniform in the ball


def monte_carlo(
    model: Model,
    modes: ProgramModel | tuple[ModeModel, ...],
    radius: float,
    samples: int,
    rng: np.random.Generator,
    x0: np.ndarray | None = None,
    *,
    distribution: str = "ball",
    system: CompiledSystem | None = None,
    sens: Sensitivity | None = None,
) -> MonteCarlo:
    """Run the string from ``samples`` perturbed starts and compare with S dx0.

    Parameters
    ----------
    radius : float
        Perturbations are uniform in the ball of this radius (``distribution="ball"``) or
        normal with this standard deviation per coordinate (``"normal"``).
    samples : int
        Number of perturbed starts; all run in one batched ``run_mode`` call per mode.
    rng : numpy.random.Generator
        The only source of randomness.
    sens : Sensitivity, optional
        A sensitivity already computed for the same model, string and x0.

    Returns
    -------
    MonteCarlo
        Spread and prediction-error statistics; chi-infinity runs are counted apart.
    """
    radius = _check_radius(radius)
    samples = _check_samples(samples)
    system = system or CompiledSystem(model)
    sens = sens or sensitivity(model, modes, x0, system)
    n = model.system.n
    D = _draw(rng, samples, n, radius, distribution)
    # Row 0 is the nominal start, so the reference x_f0 comes from the same batched runs.
    X = np.vstack([sens.x0, sens.x0 + D])
    cause = np.full(X.shape[0], NOOP, dtype=np.int8)
    alive = np.ones(X.shape[0], dtype=bool)
    changed = np.zeros(X.shape[0], dtype=bool)
    for mode, seg in zip(sens.trace.modes, sens.trace.segments):
        idx = np.nonzero(alive)[0]
        if idx.size == 0:
            break
        out = run_mode(system.mode(mode), X[idx], model.simulate)
        X[idx], cause[idx] = out.x, out.cause
        alive[idx] = out.finite
        changed[idx] |= (out.cause == NOOP) != (seg.cause == "noop")
    if not alive[0]:
        raise MdlRuntimeError("the nominal run did not complete in the batched rerun")
    x_f0 = X[0]
    Xf = np.where(alive[1:, None], X[1:], np.nan)
    ok = alive[1:]
    with np.errstate(all="ignore"):
        spread = np.linalg.norm(Xf[ok] - x_f0, axis=1)
        error = np.linalg.norm(Xf[ok] - x_f0 - D[ok] @ sens.matrix.T, axis=1)
        sigma = sens.singular_values
        linear_max = float(sigma[0] * radius) if distribution == "ball" else float(sigma[0] * radius * math.sqrt(n))
    causes = tuple(CAUSES[c] if not a else "end" for c, a in zip(cause[1:], ok))
    chi = {c: causes.count(c) for c in sorted(set(causes)) if c != "end"}

    def stat(f, a):
        return float(f(a)) if a.size else math.nan

    s_mean, s_max, e_mean, e_max = stat(np.mean, spread), stat(np.max, spread), stat(np.mean, error), stat(np.max, error)
    rel = e_mean / s_mean if s_mean > 0 else math.nan
    return MonteCarlo(radius, samples, distribution, int(ok.sum()), int((~ok).sum()), tuple(chi.items()),
                      int((changed[1:] & ok).sum()), s_mean, s_max, e_mean, e_max, rel, linear_max, s_max / radius, x_f0.copy(), D, Xf, causes)


# ---- 3. optimality --------------------------------------------------------------------------
def _gap(model: Model, system: CompiledSystem, modes, x0, horizon: int, exactly: bool) -> tuple[float, float, float]:
    """(cost of the string, re-solved optimum, gap) from start x0, costs by exact simulation.

    The DP optimum lives on a graph whose states were merged within merge_tol; its program
    is re-simulated, so both costs compared are exact runs, and merging cannot make the
    string look suboptimal.
    """
    m2 = _with_x0(model, x0)
    ex = Explorer(m2, system)
    sol = solve(ex, explore(ex, horizon), exactly)
    best = simulate(m2, tuple(m2.modes[a] for a in sol.program), system=system).cost
    own = simulate(m2, modes, system=system).cost
    best = min(best, own)
    return own, best, (own - best if math.isfinite(own) else math.inf)


def optimality(
    model: Model,
    modes: ProgramModel | tuple[ModeModel, ...],
    radius: float,
    samples: int,
    rng: np.random.Generator,
    horizon: int | None = None,
    *,
    x0: np.ndarray | None = None,
    directions: int = 2,
    steps: int = 4,
    tol: float = 1e-9,
    system: CompiledSystem | None = None,
) -> Optimality:
    """Re-solve exactly from perturbed starts: is the string still optimal?

    Every check explores the whole layered graph from the perturbed start and solves it by
    DP (``samples + 1 + directions * (steps + 1)`` solves at most): keep the counts small.

    Parameters
    ----------
    radius : float
        Starts are drawn uniformly in the ball of this radius around x0.
    samples : int
        Number of random starts (the fraction is over these).
    rng : numpy.random.Generator
        The only source of randomness (starts and bisection directions).
    horizon : int, optional
        N of the re-solves (default: learn.horizon).
    directions, steps : int
        Bisect the distance to the first loss of optimality along this many random
        directions, with this many halvings each (0 directions: samples only).
    tol : float
        The string is optimal when its cost is within tol (1 + |optimum|) of the optimum.
    """
    radius = _check_radius(radius)
    samples = _check_samples(samples)
    model = _with_x0(model, x0)
    modes = _modes_of(modes)
    if not modes:
        raise MdlRuntimeError("the program is empty: there is no string whose optimality to test")
    N = model.learn.horizon if horizon is None else int(horizon)
    if N < len(modes):
        raise MdlRuntimeError(f"the program has {len(modes)} modes, more than the horizon {N}; give a horizon of "
                              f"at least {len(modes)}")
    system = system or CompiledSystem(model)
    exactly = model.learn.exactly
    t0 = time.perf_counter()
    x0 = model.system.x0
    n = x0.size
    solves = 0

    def gap_at(x):
        nonlocal solves
        solves += 1
        return _gap(model, system, modes, x, N, exactly)

    def still(g, best):
        return g <= tol * (1.0 + abs(best))

    def optimal_at(x) -> bool:
        _, best, g = gap_at(x)
        return still(g, best)

    own0, best0, g0 = gap_at(x0)
    if not math.isfinite(own0):
        raise MdlRuntimeError("the program does not complete from x0, so it cannot be optimal there")
    D = _draw(rng, samples, n, radius, "ball")
    gaps, fails = [], []
    for d in D:
        _, best, g = gap_at(x0 + d)
        gaps.append(g)
        if not still(g, best):
            fails.append(float(np.linalg.norm(d)))
    fraction = 1.0 - len(fails) / samples
    radii = []
    for u in (_draw(rng, directions, n, 1.0, "normal") if directions > 0 else ()):
        u = u / np.linalg.norm(u)
        if optimal_at(x0 + radius * u):
            radii.append(radius)  # censored along u: optimal as far as we looked
            continue
        lo, hi = 0.0, radius
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if optimal_at(x0 + mid * u) else (lo, mid)
        radii.append(0.5 * (lo + hi))
    estimate = min([radius] + fails + radii)
    censored = not fails and all(r == radius for r in radii)
    status, message = "ok", f"still optimal for {fraction:.0%} of {samples} starts within {radius:.3g}"
    if not still(g0, best0):
        status = "not_optimal"
        message = f"the string is not optimal at x0 itself: its cost exceeds the optimum by {g0:.6g}"
        estimate = 0.0
    return Optimality(status, message, radius, N, samples, fraction, estimate, censored, own0, best0, tuple(gaps),
                      tuple(radii), solves, time.perf_counter() - t0)


# ---- 4. the report --------------------------------------------------------------------------
def analyse(
    model: Model,
    modes: ProgramModel | tuple[ModeModel, ...],
    radius: float,
    samples: int,
    rng: np.random.Generator,
    x0: np.ndarray | None = None,
    *,
    optimality_samples: int = 0,
    horizon: int | None = None,
    graze_tol: float | None = None,
    distribution: str = "ball",
) -> RobustReport:
    """Sensitivity, Monte Carlo (``samples`` > 0) and optionally optimality, in one report.

    ``optimality_samples`` > 0 adds the exact re-solves (expensive); ``samples`` = 0 skips
    the Monte Carlo runs.  See ``sensitivity``, ``monte_carlo`` and ``optimality``.
    """
    radius = _check_radius(radius)
    model = _with_x0(model, x0)
    system = CompiledSystem(model)
    sens = sensitivity(model, modes, None, system, graze_tol)
    mc = monte_carlo(model, modes, radius, samples, rng, distribution=distribution, system=system, sens=sens) \
        if samples else None
    opt = optimality(model, sens.trace.modes, radius, optimality_samples, rng, horizon, system=system) \
        if optimality_samples else None
    warnings = list(sens.warnings)
    for sw in sens.switches:
        if sw.flip_radius < radius:
            warnings.append(f"switch {sw.index} ({sw.mode}): a perturbation of x0 of about {sw.flip_radius:.3g} "
                            f"(< radius {radius:.3g}) flips whether its interrupt holds at entry, so a no-op "
                            "appears or disappears; the linear model holds only well inside that")
    if mc is not None and mc.changed:
        warnings.append(f"{mc.changed} of {mc.samples} perturbed runs switched with another pattern of no-ops "
                        "than the nominal run")
    if mc is not None and mc.chi:
        warnings.append(f"{mc.chi} of {mc.samples} perturbed runs ended in chi-infinity "
                        f"({', '.join(f'{c}: {k}' for c, k in mc.chi_causes)})")
    names = tuple(model.mode_name(m) for m in sens.trace.modes)
    return RobustReport(sens.status, sens.message, model.name, names, radius, sens, mc, opt, tuple(warnings))


def _clean(v):
    """JSON-ready values: arrays to lists, non-finite numbers to null."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_clean(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v


def robust_json(report: RobustReport) -> str:
    """One JSON object: sensitivity matrix, margins per switch, Monte Carlo, optimality."""
    s = report.sensitivity
    record = {
        "status": report.status,
        "message": report.message,
        "problem": report.problem,
        "program": list(report.program),
        "radius": report.radius,
        "x0": s.x0,
        "final_state": s.final_state,
        "sensitivity": s.matrix,
        "singular_values": s.singular_values,
        "flip_radius": s.flip_radius,
        "graze_tol": s.graze_tol,
        "margins": [
            {"switch": w.index, "mode": w.mode, "cause": w.cause, "tau": w.tau, "state": w.state,
             "rate": w.rate, "margin": w.transversality, "flip_radius": w.flip_radius, "dtau": w.dtau,
             "grazing": w.cause == "interrupt" and not w.transversality >= s.graze_tol}
            for w in s.switches
        ],
        "monte_carlo": None,
        "optimality": None,
        "warnings": list(report.warnings),
    }
    mc = report.monte_carlo
    if mc is not None:
        record["monte_carlo"] = {
            "radius": mc.radius, "samples": mc.samples, "distribution": mc.distribution, "finite": mc.finite,
            "chi_infinity": mc.chi, "chi_causes": dict(mc.chi_causes), "changed": mc.changed,
            "spread_mean": mc.spread_mean,
            "spread_max": mc.spread_max, "error_mean": mc.error_mean, "error_max": mc.error_max,
            "relative_error": mc.relative_error, "linear_max": mc.linear_max,
            "spread_per_radius": mc.spread_per_radius,
        }
    op = report.optimality
    if op is not None:
        record["optimality"] = {
            "status": op.status, "message": op.message, "radius": op.radius, "horizon": op.horizon,
            "samples": op.samples, "fraction": op.fraction, "radius_estimate": op.radius_estimate,
            "censored": op.censored, "nominal_cost": op.nominal_cost, "nominal_best": op.nominal_best,
            "direction_radii": op.direction_radii, "solves": op.solves, "seconds": op.seconds,
        }
    return json.dumps(_clean(record), indent=2, allow_nan=False)


def plot_robust(model: Model, report: RobustReport, path) -> None:
    """Draw the report to PNG or SVG: see mdl/robust_plot.py."""
    from .robust_plot import plot_robust as draw

    draw(model, report, path)
