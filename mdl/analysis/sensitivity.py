"""First-order sensitivity of a program's final state to its start state (Appendix A).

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
(d|f_c|/dx integrated along the mode).  The analysis composes these per-mode maps,
S = J_N ... J_1 with J_i = dxi_i / dxi_{i-1}; a no-op mode is the identity.

Why this form and not the general saltation matrix
S_gen = I + (f_{i+1} - f_i) grad g^T / (grad g . f_i): S_gen relates the two trajectories
at equal absolute *time* just before and after a switch.  Composed along the string it
gives the same matrix only when the chain is closed by the projection of the final event
P_N = I - f_N grad g_N^T / L_f g_N (equivalently f_{N+1} = 0: the state stops when the
program ends), because P_{i+1} Phi_{i+1} f_{i+1}(xi_i) = P_{i+1} f_{i+1}(xi_{i+1}) = 0
annihilates the extra term f_{i+1} grad g_i^T / L at every switch.  Without it one gets
the sensitivity of the state at the nominal final time, which finite differences of the
final state reject (tests/test_robust.py checks both).  The general form would also need
the clock resets spelled out, which the per-mode form gets for free: hence the paper's
form, mode by mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..base.errors import MdlRuntimeError
from ..base.numbers import short
from ..model.ir import Model, ModeModel, ProgramModel
from ..sim.compile.compiled_system import CompiledMode, CompiledSystem
from ..sim.run_program import Trace, simulate
from .arguments import mode_string
from .derivatives import (
    coord_names,
    evolving,
    flip_radius,
    flow_jacobian,
    gradient,
    kink,
    kink_uses,
    seen_columns,
    static_checks,
)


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

    def cells(self) -> tuple[str, ...]:
        """The switch as a row of SWITCH_COLUMNS (``mdl robust``'s table, a notebook's)."""
        if self.cause == "noop":  # no switch: no rate, no margin (NaN would say nothing)
            return (str(self.index), self.mode, short(self.tau), "-", "-", short(self.flip_radius, 3) + "  (no-op)")
        return (str(self.index), self.mode, short(self.tau), short(self.rate, 3), short(self.transversality, 3),
                short(self.flip_radius, 3))


SWITCH_COLUMNS = ("switch", "mode", "tau", "L_f g", "margin", "flip radius")


@dataclass(frozen=True, eq=False)
class Sensitivity:
    """dx_f/dx0 of one program run; ``status`` is "ok" or "grazing"."""

    COLUMNS: ClassVar[tuple[str, ...]] = SWITCH_COLUMNS  # of a switch's row (Switch.cells)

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


def _switch(model: Model, cm: CompiledMode, index: int, seg, prefix: np.ndarray) -> Switch:
    lay = cm.layout
    n = lay.n
    x_start, x_h = np.array(seg.start_state), np.array(seg.state)
    name = model.mode_name(cm.mode)
    flip = flip_radius(cm, x_start, prefix)
    if seg.cause == "noop":
        eye = np.eye(n)
        return Switch(index, name, "noop", 0.0, x_start, x_h, eye, np.zeros(n), eye, eye,
                      np.full(n, np.nan), np.full(n + 1, np.nan), math.nan, math.nan, flip)
    Psi, clocks_h = flow_jacobian(cm, x_start, seg.duration)
    Y = np.zeros(lay.width)
    Y[:n], Y[n] = x_h, seg.duration
    Y[n + 1:n + 1 + clocks_h.size] = clocks_h
    cols = list(range(n + 1 + clocks_h.size))  # x, t, integral clocks: what a guard can see
    grad = gradient(cm, Y, cols)
    where = f"switch {index} ({name})"
    if not np.all(np.isfinite(grad)):
        raise MdlRuntimeError(f"{where}: the level function of interrupt '{cm.mode.interrupt.key}' has no "
                              "gradient at the switch state (a domain error or a singular point)")
    kinked = kink(cm, Y, cols, grad)
    if kinked is not None:
        j, fwd, bwd = kinked
        coord = coord_names(model, cm)[j]
        uses = kink_uses(cm.mode.interrupt.cond)
        why = f"; it uses {', '.join(uses)}" if uses else ""
        raise MdlRuntimeError(f"{where}: the interrupt '{cm.mode.interrupt.key}' is not differentiable at the "
                              f"switch state: the one-sided slopes of its level function along {coord} are "
                              f"{fwd:.6g} and {bwd:.6g}{why}")
    with np.errstate(all="ignore"):
        F = np.real(cm.field(Y[None, :]))[0, cols]
        rate = float(grad @ F)
        ev = evolving(cm)
        dtau = -(grad[[cols.index(c) for c in ev]] @ Psi) / rate
        phi = Psi[:n]
        jac = phi + np.outer(F[:n], dtau)
        saltation = np.linalg.solve(phi.T, jac.T).T
        # The cosine in the coordinates the guard depends on: a guard over the state alone
        # is not made to look grazing by the t component of the augmented flow.
        seen = seen_columns(cm)
        transversality = abs(rate) / (np.linalg.norm(grad[seen]) * np.linalg.norm(F[seen]))
    return Switch(index, name, "interrupt", float(seg.duration), x_start, x_h, phi, dtau, jac, saltation,
                  F[:n].copy(), grad, rate, float(transversality), flip)


# ---- 1. sensitivity -------------------------------------------------------------------------
def differentiate(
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
    modes = mode_string(modes, model.simulate.max_switches + 1)
    if not modes:
        raise MdlRuntimeError("the program is empty: there is no final state to analyse")
    if not model.system.continuous:
        raise MdlRuntimeError("the robustness analysis of Appendix A is for continuous systems; "
                              f"'{model.name}' is discrete")
    tol = model.simulate.graze_tol if graze_tol is None else float(graze_tol)
    system = CompiledSystem.of(model, system)
    trace = simulate(model, modes, x0, system)
    if trace.status == "incomplete":
        raise MdlRuntimeError(f"the program does not complete, so its final state has no sensitivity: {trace.message}")
    # The simulator flags |L_f g| < graze_tol unnormalised; the transversality below replaces it.
    warnings = [w for w in trace.warnings if not w.startswith("grazing")]
    switches, S = [], np.eye(model.system.n)
    for k, (mode, seg) in enumerate(zip(trace.modes, trace.segments), start=1):
        if seg.cause != "noop":
            warnings.extend(static_checks(model, mode, k, seg.mode))
        sw = _switch(model, system.mode(mode), k, seg, S)
        if sw.cause == "interrupt" and not sw.transversality >= tol:
            warnings.append(f"grazing switch {k} ({seg.mode}): |L_f g| / (|grad g| |f|) = {sw.transversality:.3g} "
                            f"< {tol:.3g}; the first-order analysis does not hold near it")
        switches.append(sw)
        with np.errstate(all="ignore"):
            S = sw.jacobian @ S
    grazing = any(w.startswith("grazing") for w in warnings)
    noops = sum(s.cause == "noop" for s in switches)
    count = f"{len(switches)} switch{'es' * (len(switches) != 1)}" + (f" ({noops} no-op)" if noops else "")
    status = "grazing" if grazing else "ok"
    message = (f"{count}: a switch grazes its interrupt surface, the linear model is not valid there" if grazing
               else f"{count}, all transversal")
    return Sensitivity(status, message, S, np.array(trace.x0), np.array(trace.final_state), tuple(switches),
                       tuple(warnings), tol, trace)
