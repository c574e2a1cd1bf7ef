"""The product machine of a start set: one mode string applied to K starts at once.

A node of the product machine is the tuple of the K states that one mode string reaches
from the K starts (``learn.starts``). Each mode runs on all K components in one batch of
the core, each component by the single-start rules: a component whose interrupt already
holds is a no-op while the others move; a component that ends on the goal has finished its
program and stays where it is; a component in chi-infinity makes the whole pair
chi-infinity (a program that fails from one start of the set fails for the set, whatever
the objective: a mean with an infinite term is infinite too, and dropping failed starts
would reward failing).

The objective aggregates each start's total, computed as ``mdl run`` does from that start:

* ``mean`` is exactly decomposable: with the same weights gamma^k for every component
  (no discount, or ``per mode``), the mean of the totals is the sum over the modes of the
  mean of the modes' costs, plus the mean terminal cost. So a pair's cost is the mean of
  its components' costs (a component that reaches the goal pays its terminal cost there,
  weighted by one more step of the discount), and exact DP and Q-learning run on the
  product machine unchanged.
* ``max`` is not: a maximum of sums is no sum of maxima. Where only the terminal cost
  counts (no running or per-mode cost, and no discount that would weight starts finishing
  at different depths differently) the node's terminal cost is the maximum of its
  components' and nothing else changes. Otherwise, and for a discount ``per time`` (each
  start has its own clock, so its own weights), every component carries its cost so far
  in the node, divided by the discount the DP will multiply the node's value by, and per
  time its clock's lag behind the node's (a pair lasts as long as its longest component);
  all costs move into the terminal cost, and the machine is again one that DP and
  Q-learning solve exactly. Nodes then merge only where those agree too (under
  ``merge_tol``, like the states).

The layout of a node's vector: the K states (K n numbers), then K finished flags (with a
goal), then K costs so far (when carried) and K lags (when carried per time).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..base.errors import MdlRuntimeError, UsageError
from ..model.ir import Model
from ..sim.compile.compiled_system import CompiledSystem
from ..sim.run_mode import INTERRUPT, NOOP
from .expand import Expansion, expand_chunk

OBJECTIVES = ("mean", "max")
# A finished flag is 0 or 1: its merge cell must tell them apart (floor(log 2 / tol)).
MAX_FLAG_TOL = 0.1


def carries(model: Model, objective: str) -> bool:
    """Whether the product's nodes must carry each start's cost so far (see the module)."""
    c = model.cost
    if c.discount != 1.0 and c.discount_by == "time":
        return True
    if objective == "max":
        return c.running is not None or c.per_mode is not None or (c.discount != 1.0 and c.goal is not None)
    return False


class Product:
    """The product machine of K starts: what the explorer needs of a system.

    ``terminal_cost`` and ``at_goal`` of node vectors, ``expand`` of a batch of them by
    modes (an ``Expansion`` as ``expand.expand_chunk`` gives), ``width`` and ``root``.
    """

    def __init__(self, model: Model, system: CompiledSystem, starts: np.ndarray, objective: str):
        if objective not in OBJECTIVES:
            raise ValueError(f"objective is one of {OBJECTIVES}, got {objective!r}")
        self.model, self.system, self.modes = model, system, system.modes
        self.K, self.n = starts.shape
        self.objective = objective
        self.goal = model.cost.goal is not None
        self.carry = carries(model, objective)
        K, n = self.K, self.n
        # Per time, each start's clock runs on its own: carried as its lag behind the node's.
        self.clocked = self.carry and model.cost.discount != 1.0 and model.cost.discount_by == "time"
        self._flags = slice(K * n, K * n + K * self.goal)
        self._cost = slice(self._flags.stop, self._flags.stop + K * self.carry)
        self._clock = slice(self._cost.stop, self._cost.stop + K * self.clocked)
        self.width = self._clock.stop
        self.root = np.concatenate([starts.ravel(), np.zeros(self.width - K * n)])
        # Pay-at-goal weight of the decomposable mean: one more step of the discount.
        self._step = float(model.cost.weight(1, 0.0))

    # ---- the parts of node vectors (F, width) ------------------------------------------
    def _states(self, X: np.ndarray) -> np.ndarray:
        return X[:, : self.K * self.n].reshape(-1, self.n)

    def _done(self, X: np.ndarray) -> np.ndarray:
        if not self.goal:
            return np.zeros((X.shape[0], self.K), dtype=bool)
        return X[:, self._flags] > 0.5

    def _relative(self, X: np.ndarray) -> np.ndarray:
        """(F, K): each component's discount weight relative to the node's (the DP's
        weight of the path so far): gamma^(its time - the node's) per time, else 1."""
        if not self.clocked:
            return np.ones((X.shape[0], self.K))
        with np.errstate(over="ignore"):
            rel = self.model.cost.weight(0, X[:, self._clock])
        self._in_range(rel)
        return rel

    def _in_range(self, values: np.ndarray) -> None:
        """A carried cost or weight past the float range is refused, not read as
        chi-infinity: per time, each start's cost is carried divided by gamma^t (the DP
        multiplies it back), and past t ln(1/gamma) ~ 709 that passes 1e308."""
        if not np.isfinite(values).all():
            g = self.model.cost.discount
            raise MdlRuntimeError(
                f"a start set's costs, discounted per time by {g:g}, pass the float range after about "
                f"{709 / np.log(1 / g):.4g} time units of a program (each start's cost is carried divided by "
                f"{g:g}^t): lower simulate.time_limit or the horizon, or learn from one start at a time")

    def _terminal(self, X: np.ndarray) -> np.ndarray:
        """(F, K): each component's terminal cost at its state."""
        return np.asarray(self.system.terminal_cost(self._states(X)), dtype=float).reshape(X.shape[0], self.K)

    def totals(self, X: np.ndarray) -> np.ndarray:
        """(F, K): each start's total if its program stopped here, divided by the node's
        weight (which the DP multiplies back): carried nodes only."""
        done = self._done(X)
        with np.errstate(all="ignore"):
            stop = np.where(done, 0.0, self._relative(X) * self._terminal(X))
            return X[:, self._cost] + stop

    def terminal_cost(self, X: np.ndarray) -> np.ndarray:
        """The objective of stopping at each node (F,): every cost counted there when
        carried; else the mean of the unfinished components' terminal costs (the finished
        ones paid theirs where they finished), or the maximum of all of them."""
        with np.errstate(all="ignore"):
            if self.carry:
                return aggregate(self.totals(X), self.objective)
            T = self._terminal(X)
            if self.objective == "mean":
                return aggregate(np.where(self._done(X), 0.0, T), "mean")
            return aggregate(T, "max")

    def some_finished(self, X: np.ndarray) -> np.ndarray:
        """Whether some start's program has ended on the goal at each node (F,)."""
        return self._done(X).any(axis=1)

    def at_goal(self, X: np.ndarray) -> np.ndarray:
        """A node is on the goal when every component has finished there."""
        if not self.goal:
            return np.zeros(X.shape[0], dtype=bool)
        return self._done(X).all(axis=1)

    # ---- expansion ---------------------------------------------------------------------
    def expand(self, X: np.ndarray, modes: tuple[int, ...], sim, budget=None) -> Expansion:
        """Every mode of ``modes`` from every node of X (F, width): each component by the
        single-start rules, in one batch of the core; the pairs combined."""
        F, K, A = X.shape[0], self.K, len(modes)
        comps = self._states(X)
        done = self._done(X).reshape(-1)
        live = ~done
        # Per component (F K, A): a finished one is a no-op of no cost.
        x = np.repeat(comps[:, None, :], A, axis=1)
        tau, cost = np.zeros((F * K, A)), np.zeros((F * K, A))
        cause = np.full((F * K, A), NOOP, dtype=np.int8)
        rate = np.full((F * K, A), np.nan)
        reached = np.zeros((F * K, A), dtype=bool)
        if live.any():
            e = expand_chunk(self.system, comps[live], modes, sim, budget)
            x[live], tau[live], cost[live], cause[live], rate[live] = e.x, e.tau, e.cost, e.cause, e.rate
            if self.goal:
                with np.errstate(all="ignore"):
                    hit = self.system.at_goal(e.x.reshape(-1, self.n)).reshape(-1, A)
                reached[live] = (e.cause <= NOOP) & hit
        cost = np.where(cause <= NOOP, cost, np.inf)
        terminal = np.zeros((F * K, A))
        if reached.any():
            with np.errstate(all="ignore"):
                terminal[reached] = self.system.terminal_cost(x[reached])
        shape = (F, K, A)
        out = self._combine(X, x.reshape(F, K, A, self.n), *(a.reshape(shape) for a in (tau, cost, reached, terminal)),
                            live.reshape(F, K))
        return Expansion(out[0], tau.reshape(shape).max(axis=1), out[1], _cause(cause.reshape(shape)),
                         _rate(cause.reshape(shape), rate.reshape(shape)))

    def _combine(self, X, x, tau, cost, reached, terminal, live):
        """The pairs' node vectors (F, A, width) and costs (F, A) from their components'
        states x (F, K, A, n), durations, costs, goal arrivals and terminal costs there."""
        F, K, A, n = x.shape
        out = np.empty((F, A, self.width))
        out[:, :, : K * n] = x.transpose(0, 2, 1, 3).reshape(F, A, K * n)
        if self.goal:
            out[:, :, self._flags] = (self._done(X)[:, :, None] | reached).transpose(0, 2, 1)
        with np.errstate(all="ignore"):
            if not self.carry:
                if self.objective == "mean":
                    pay = cost + np.where(reached, self._step * terminal, 0.0)
                    return out, aggregate(pay, "mean", axis=1)
                return out, aggregate(cost, "max", axis=1)
            # Each start's total so far, divided by the weight the DP gives the node (the
            # costs move into the terminal cost, which the DP weights by the path's
            # discount): the mode's cost at its start's own weight, then (at the goal) the
            # terminal cost at the weight after the mode, all over this pair's step.
            c = self.model.cost
            rel = self._relative(X)[:, :, None]
            node_tau = tau.max(axis=1, keepdims=True)
            own = c.weight(1, tau)
            total = X[:, self._cost][:, :, None] + rel * cost
            paid = np.where(reached, total + rel * own * terminal, total)
            total = paid / c.weight(1, node_tau)
            self._in_range(np.where(np.isfinite(paid), total, 0.0))
            out[:, :, self._cost] = total.transpose(0, 2, 1)
            if self.clocked:  # each start's time less the node's
                out[:, :, self._clock] = (X[:, self._clock][:, :, None] + tau - node_tau).transpose(0, 2, 1)
            bad = ~np.isfinite(total).all(axis=1)
        return out, np.where(bad, np.inf, 0.0)

    def coordinate_names(self, names: tuple[str, ...]) -> tuple[str, ...]:
        """The names of a node's coordinates, from the state's (``x[1]`` -> ``x[1]@2``
        for the second start): for graphs of the product machine."""
        out = [f"{c}@{k + 1}" for k in range(self.K) for c in names]
        out += [f"finished@{k + 1}" for k in range(self.K)] * self.goal
        out += [f"cost@{k + 1}" for k in range(self.K)] * self.carry
        out += [f"lag@{k + 1}" for k in range(self.K)] * self.clocked
        return tuple(out)


def aggregate(costs: np.ndarray, objective: str, axis: int = -1) -> np.ndarray:
    """The objective of per-start costs: their mean or their maximum (NaN is infinite).
    The one rule, for the product machine and for a program's costs over the starts."""
    with np.errstate(all="ignore"):
        costs = np.where(np.isnan(costs), np.inf, costs)
        return costs.mean(axis=axis) if objective == "mean" else costs.max(axis=axis)


def _cause(cause: np.ndarray) -> np.ndarray:
    """A pair's cause from its components' (F, K, A): the first chi-infinity's, else a
    no-op when every component is one, else an interrupt."""
    bad = cause > NOOP
    first = np.take_along_axis(cause, bad.argmax(axis=1)[:, None, :], axis=1)[:, 0, :]
    quiet = np.where((cause == NOOP).all(axis=1), NOOP, INTERRUPT).astype(np.int8)
    return np.where(bad.any(axis=1), first, quiet).astype(np.int8)


def _rate(cause: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """A pair's L_f g: its least transversal switch (the smallest |rate| of the components
    that ended by their interrupt), NaN when none did."""
    r = np.where((cause == INTERRUPT) & np.isfinite(rate), np.abs(rate), np.inf)
    i = r.argmin(axis=1)[:, None, :]
    out = np.take_along_axis(rate, i, axis=1)[:, 0, :]
    return np.where(np.isfinite(np.take_along_axis(r, i, axis=1)[:, 0, :]), out, np.nan)


def machine(model: Model, system: CompiledSystem | None = None):
    """(the model the search sees, the machine it explores) for a model: its own system
    from x0; with a start set of one point, the same from that point; with more, the
    ``Product``."""
    system = CompiledSystem.of(model, system)
    s = model.learn.starts
    if s is None:
        return model, system
    points = s.resolve(model.learn.seed)
    if points.shape[0] == 1:
        return dataclasses.replace(model, system=dataclasses.replace(model.system, x0=points[0])), system
    if model.cost.goal is not None and model.learn.merge_tol > MAX_FLAG_TOL:
        raise UsageError(f"a start set with a goal needs merge_tol at most {MAX_FLAG_TOL:g} (got "
                         f"{model.learn.merge_tol:g}): a start that has finished and one that has not must not merge")
    return model, Product(model, system, points, model.learn.objective)


def build(model: Model):
    """The machine a worker process or a cluster task expands with (picklable by name)."""
    return machine(model)[1]


def coordinate_names(model: Model, system) -> tuple[str, ...]:
    """The names of a node's coordinates: the state's (``x[1]``), or every start's of a
    start set's machine (``x[1]@2``, ``finished@2``, ...)."""
    names = tuple(v.name if v.size == 1 else f"{v.name}[{i + 1}]" for v in model.system.states for i in range(v.size))
    return system.coordinate_names(names) if isinstance(system, Product) else names


def shape(model: Model, system) -> tuple[int, np.ndarray]:
    """(the width of a node's vector, the root's vector) of the machine ``system``."""
    if isinstance(system, Product):
        return system.width, system.root
    return model.system.n, model.system.x0


__all__ = ["OBJECTIVES", "Product", "aggregate", "build", "carries", "coordinate_names", "machine", "shape"]
