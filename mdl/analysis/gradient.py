"""The cost of a mode string as a function of its interrupts' thresholds, with its exact gradient.

Mode k starts at x_{k-1}, which depends on the thresholds a through the modes before it
(X = dx_{k-1}/da, n x p), and runs until its level function g_k(Y, a) reaches 0.  With
Psi the derivative of the evolving part of Y = [x, t, clocks, cost] at the switch with
respect to the start state (the flow Jacobian of mdl robust, here with the row of the
running-cost integral added), the switching time moves by

    dtau_k/da = -(grad_Y g . Psi X + dg/da) / (grad g . F)

(the rate L_F g in the denominator; dg/da = +-1 for a plain comparison, by the complex step
for any ``and``/``or``), and then dx_k/da = Psi_x X + f dtau, and the integral of the
running cost moves by Psi_cost X + l(x_k) dtau.  Where the running cost jumps inside a mode
(an ``if`` over the state: a wall) its integral also moves by (l- - l+) dt_c at every
crossing t_c of the jump's surface h = 0, dt_c = -grad h . Psi_x(t_c) X / (grad h . f): the
crossings are the events of the variational integration.  The per-mode cost, the terminal
cost and a discount per time chain on top.  Everything here is first-order exact; the
switching structure (which modes are no-ops, where the goal is reached, how many jumps each
mode crosses) must be the nominal one, which ``Evaluation.signature`` records.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from ..model.ir import InputRef, Model, ModeModel, StateRef, uses
from ..model.optable import closed_loop_degree
from ..sim.compile.closures import compile_margin
from ..sim.compile.compiled_system import CompiledMode, CompiledSystem
from ..sim.run_program import Trace, simulate
from .derivatives import H_CS, evolving, gradient, static_checks, variational
from .thresholds import Threshold, substitute, with_values

SAMPLES = 32  # points per step of the variational integration where a running cost's jump is looked for


@dataclass(frozen=True, eq=False)
class Evaluation:
    """The program run at one point of threshold space.

    ``gradient`` is NaN when the run is incomplete (chi-infinity); ``signature`` is the
    switching structure; ``tau`` the durations and ``dtau`` their derivatives (K, p).
    """

    values: np.ndarray
    trace: Trace
    cost: float
    gradient: np.ndarray
    tau: np.ndarray
    dtau: np.ndarray
    signature: tuple


def _closures(system: CompiledSystem, cm: CompiledMode, slopes: bool = False):
    """The rows of the variational equation: the rates of x, the integral clocks and the
    running cost (Layout.columns) at a batch of x.

    ``slopes``: for the derivatives only; a running cost whose branches do not read the
    state (the maze's ``if inside(p, walls) then 100 else 1``) is then the constant 0, and
    its walls are not measured at every stage of every step (its jumps are the crossings).
    The running cost's rate at time t of the mode carries the discount per time, gamma^t."""
    lay = cm.layout
    columns = [lay.columns[j] for j in lay.of("state", "distance", "cost")]
    running = "plain"
    if lay.cost_col is not None and slopes:
        locked = system.running_locked_ir if system.running_locked_ir is not None else system.model.cost.running
        running = "plain" if uses(locked, (StateRef, InputRef)) else "zero"
    return lambda X, t=0.0: cm.rates(X, cm.law(X), columns, running, t=t)


def _tests(system: CompiledSystem):
    return [compile_margin(t) for t in system.running_test_irs]


def _cs_grad(fn, x: np.ndarray) -> np.ndarray:
    """d fn / dx at x (fn maps (B, n) -> (B,) or (B, m)), by the complex step."""
    n = x.size
    X = np.repeat(x[None, :].astype(complex), n + 1, axis=0)
    X[1:] += 1j * H_CS * np.eye(n)
    with np.errstate(all="ignore"):
        out = np.asarray(fn(X))
    return out[1:].imag.T / H_CS if out.ndim == 2 else out[1:].imag / H_CS


def mode_jacobian(system: CompiledSystem, cm: CompiledMode, x: np.ndarray, tau: float):
    """Psi (m, n): d[x, integral clocks, running-cost integral](tau) / dx(0), with the jump
    terms of the running cost folded in; the integral clocks at tau; jumps crossed."""
    lay = cm.layout
    n, k = lay.n, len(lay.integral_clocks)
    run = lay.cost_col is not None
    m = n + k + run
    if cm.affine is not None:  # no clocks, no running cost: Phi = e^{A tau}
        return scipy.linalg.expm(cm.affine[:n, :n] * tau), np.zeros(0), 0
    if tau <= 0:
        return np.vstack([np.eye(n), np.zeros((m - n, n))]), np.zeros(k), 0
    rates, slopes = _closures(system, cm), _closures(system, cm, slopes=True)
    tests = _tests(system) if run else []
    if _constant(system, cm) and not np.any(slopes(x[None, :] + 0j)[:, n + k:]):
        sol = _Line(x, np.real(rates(x[None, :]))[0, :n + k], tau, system.model.simulate.max_step)
        Psi = np.vstack([np.eye(n), np.zeros((m - n, n))])
        return _with_jumps(cm, rates, tests, sol, tau, Psi, sol.sol(tau)[n:n + k])
    sol = variational(cm, slopes, x, tau, m, dense_output=bool(tests), max_step=system.model.simulate.max_step)
    z = sol.y[:, -1]
    return _with_jumps(cm, rates, tests, sol, tau, z[n + k:].reshape(m, n), z[n:n + k])


def _with_jumps(cm, rates, tests, sol, tau, Psi, clocks):
    """(Psi with the jump terms of every crossing added, the clocks at tau, crossings)."""
    n = cm.layout.n
    crossed = 0
    for h in tests:
        for tc in _crossings(sol, h, n):
            crossed += 1
            Psi = Psi + _jump(cm, rates, h, sol, tc, tau)
    return Psi, clocks, crossed


def _constant(system: CompiledSystem, cm: CompiledMode) -> bool:
    """Whether the closed loop's field is a constant (a robot at constant velocity)."""
    return closed_loop_degree(system.model.system, cm.mode.law) == 0


class _Line:
    """The variational solution of a constant field, x0 + f t (Psi = I, clocks |f| t, the
    running cost's slope 0), in the form of solve_ivp's result: pieces of ``max_step``
    (the whole mode in 16 when it has none), looked at as solver steps are."""

    def __init__(self, x0: np.ndarray, rate: np.ndarray, tau: float, max_step: float):
        pieces = max(1, math.ceil(tau / max_step)) if math.isfinite(max_step) else 16
        self.t = np.linspace(0.0, tau, pieces + 1)
        self.x0, self.rate = np.concatenate([x0, np.zeros(rate.size - x0.size)]), rate
        self.psi = np.eye(x0.size).ravel()

    def sol(self, t):
        t = np.asarray(t, dtype=float)
        head = self.x0[:, None] + self.rate[:, None] * np.atleast_1d(t)[None, :]
        out = np.vstack([head, np.repeat(self.psi[:, None], head.shape[1], axis=1)])
        return out[:, 0] if t.ndim == 0 else out


def _crossings(sol, h, n: int) -> list[float]:
    """Times where the test h changes sign along the integrated mode: each solver step is
    looked at in SAMPLES points (as the simulator looks at 16), and a change found there
    solved for on the dense output."""
    def at(t):
        with np.errstate(all="ignore"):
            return float(np.real(h(sol.sol(t)[None, :n], None, None))[0])

    out = []
    for t0, t1 in zip(sol.t[:-1], sol.t[1:]):
        ts = np.linspace(t0, t1, SAMPLES + 1)
        with np.errstate(all="ignore"):
            v = np.real(h(sol.sol(ts)[:n].T, None, None))
        for i in np.nonzero(np.sign(v[:-1]) != np.sign(v[1:]))[0]:
            if v[i] == 0 and i > 0:
                continue  # counted at the step that reached it
            out.append(float(scipy.optimize.brentq(at, ts[i], ts[i + 1], xtol=1e-14, rtol=1e-15))
                       if v[i] != 0 and v[i + 1] != 0 else float(ts[i + 1] if v[i + 1] == 0 else ts[i]))
    return out


def _jump(cm, rates, h, sol, tc: float, tau: float) -> np.ndarray:
    """(l- - l+) dt_c/dx0 in the running-cost row at a crossing of a jump's surface.

    The surface's normal is read just off it, on both sides: on it a distance to a wall
    has no gradient (the nearest boundary point is the point itself)."""
    n = cm.layout.n
    k = len(cm.layout.integral_clocks)
    zc = sol.sol(tc)
    xc, Psi_x = zc[:n], zc[n + k:n + k + n * n].reshape(n, n)
    dt = 1e-7 * (1.0 + tau)
    x_before, x_after = sol.sol(max(tc - dt, 0.0))[:n], sol.sol(min(tc + dt, tau))[:n]
    with np.errstate(all="ignore"):
        before = float(np.real(rates(x_before[None, :], tc))[0, -1])
        after = float(np.real(rates(x_after[None, :], tc))[0, -1])
        grad_h = 0.5 * (_cs_grad(lambda X: h(X, None, None), x_before) + _cs_grad(lambda X: h(X, None, None), x_after))
        f = np.real(rates(xc[None, :]))[0, :n]
    out = np.zeros((n + k + 1, n))
    with np.errstate(all="ignore"):  # a crossing along the surface: no derivative (NaN, a boundary)
        out[-1] = (before - after) * (-(grad_h @ Psi_x) / float(grad_h @ f))
    return out


def _threshold_slopes(cm: CompiledMode, Y: np.ndarray, subs) -> np.ndarray:
    """dg/da for each threshold of the mode at its switch state (complex step on the constant)."""
    out = []
    cond = cm.mode.interrupt.cond
    X = Y[None, :cm.layout.n]
    U = cm.law(X) if cm.uses_input else None
    C = cm.clocks(Y[None, :])
    for path, (side, v) in subs.items():
        m = compile_margin(substitute(cond, {path: (side, complex(v) + 1j * H_CS)}))
        with np.errstate(all="ignore"):
            out.append(float(np.imag(m(X.astype(complex), U, C.astype(complex)))[0]) / H_CS)
    return np.array(out)


class Objective:
    """The cost J(a) of a mode string over its thresholds, evaluated with its gradient.

    ``values`` are in the order of ``found``; each point is run once (cached by value).
    """

    def __init__(self, model: Model, modes: tuple[ModeModel, ...], found: tuple[Threshold, ...],
                 system: CompiledSystem):
        self.model, self.modes, self.found, self.system = model, modes, found, system
        self.cache: dict[tuple, Evaluation] = {}
        self.evaluations = 0
        self._checked: set[int] = set()

    def __call__(self, values) -> Evaluation:
        key = tuple(float(v) for v in values)
        hit = self.cache.get(key)
        if hit is None:
            hit = self.cache[key] = self._evaluate(np.array(key))
            self.evaluations += 1
        return hit

    def _evaluate(self, a: np.ndarray) -> Evaluation:
        modes = with_values(self.modes, self.found, a)
        trace = simulate(self.model, modes, None, self.system)
        causes = tuple(s.cause for s in trace.segments)
        grazing = tuple(s.grazing for s in trace.segments)
        p, K = a.size, len(trace.segments)
        if trace.status == "incomplete" or not self.model.system.continuous:
            sig = (trace.status, trace.cause, causes, grazing, ())
            return Evaluation(a, trace, trace.cost, np.full(p, np.nan), np.array([s.duration for s in trace.segments]),
                              np.full((K, p), np.nan), sig)
        grad, tau, dtau, crossed = self._chain(a, trace, modes)
        sig = (trace.status, trace.cause, causes, grazing, crossed)
        return Evaluation(a, trace, trace.cost, grad, tau, dtau, sig)

    def _chain(self, a, trace: Trace, modes):
        """Forward sensitivities through the string: dJ/da, durations, dtau/da, jumps crossed."""
        model, system = self.model, self.system
        n, p = model.system.n, a.size
        cost = model.cost
        gamma, by_time = cost.discount, cost.discount_by == "time"
        X = np.zeros((n, p))
        T, dT = 0.0, np.zeros(p)
        dJ = np.zeros(p)
        taus, dtaus, crossed = [], [], []
        index = {}
        for j, th in enumerate(self.found):
            index.setdefault(th.position, []).append(j)
        for k, (mode, seg) in enumerate(zip(trace.modes, trace.segments)):
            w = cost.weight(k, T)
            dw = w * math.log(gamma) * dT if (by_time and gamma != 1.0) else np.zeros(p)
            cm = system.mode(mode)
            if seg.cause == "noop":
                c = seg.cost
                dc = self._per_mode_grad(np.array(seg.state)) @ X
                taus.append(0.0), dtaus.append(np.zeros(p)), crossed.append(0)
            else:
                if k not in self._checked:
                    static_checks(model, mode, k + 1, seg.mode)
                    self._checked.add(k)
                dtau, X, dC, cr = self._mode(cm, seg, X, a, index.get(k + 1, []))
                c = seg.cost
                dc = dC + self._paid_at_end(np.array(seg.state), X, seg.duration, dtau)
                taus.append(seg.duration), dtaus.append(dtau), crossed.append(cr)
                T, dT = T + seg.duration, dT + dtau
            dJ += w * dc + c * dw
        w = cost.weight(len(trace.segments), T)
        dw = w * math.log(gamma) * dT if (by_time and gamma != 1.0) else np.zeros(p)
        xf = np.array(trace.final_state)
        dJ += w * (self._terminal_grad(xf) @ X) + trace.terminal_cost * dw
        return dJ, np.array(taus), np.array(dtaus).reshape(len(taus), p), tuple(crossed)

    def _mode(self, cm: CompiledMode, seg, X, a, params):
        """One mode's step of the chain: (dtau/da, dx_end/da, d running cost/da, jumps)."""
        n = cm.layout.n
        lay = cm.layout
        x0, xh = np.array(seg.start_state), np.array(seg.state)
        Psi, clocks_h, cr = mode_jacobian(self.system, cm, x0, seg.duration)
        kc = len(lay.integral_clocks)
        Y = np.zeros(lay.width)
        Y[:n], Y[n] = xh, seg.duration
        Y[n + 1:n + 1 + kc] = clocks_h
        cols = list(range(n + 1 + kc))
        g = gradient(cm, Y, cols)
        rates = _closures(self.system, cm)
        with np.errstate(all="ignore"):
            R = np.real(rates(xh[None, :], seg.duration))[0]
        F = np.concatenate([R[:n], [1.0], R[n:n + kc]])
        rate = float(g @ F)
        ga = np.zeros(a.size)
        if params:
            subs = {self.found[j].path: (self.found[j].side, a[j]) for j in params}
            ga[params] = _threshold_slopes(cm, Y, subs)
        ev = evolving(cm)
        dY = Psi @ X  # (m, p)
        dtau = -(g[[cols.index(c) for c in ev]] @ dY[:n + kc] + ga) / rate
        Xh = dY[:n] + np.outer(R[:n], dtau)
        dC = dY[n + kc] + R[n + kc] * dtau if lay.cost_col is not None else np.zeros(a.size)
        return dtau, Xh, dC, cr

    def _paid_at_end(self, x, X, tau: float, dtau: np.ndarray) -> np.ndarray:
        """d/da of the per-mode cost c(x_end) paid at the mode's end, gamma^tau c under a
        discount per time: gamma^tau (grad c . X + ln gamma c dtau)."""
        cost = self.model.cost
        d = self._per_mode_grad(x) @ X
        if cost.log_rate is None or self.system.per_mode is None:
            return d
        c = float(self.system.mode_cost(x[None, :])[0])
        return float(cost.in_mode(tau)) * (d + cost.log_rate * c * dtau)

    def _per_mode_grad(self, x):
        sysm = self.system
        if sysm.per_mode is None:
            return np.zeros(x.size)
        return _cs_grad(lambda X: np.asarray(sysm.per_mode(X, None, None)).reshape(X.shape[0]), x)

    def _terminal_grad(self, x):
        sysm = self.system
        if sysm.terminal is None:
            return np.zeros(x.size)
        return _cs_grad(lambda X: np.asarray(sysm.terminal(X, None, None)).reshape(X.shape[0]), x)


__all__ = ["Evaluation", "Objective", "mode_jacobian"]
