"""An MDL problem as a Gymnasium environment: the modes are the actions, a step runs one mode.

``ModeEnv`` puts reinforcement-learning agents on the problem mdl itself solves.  Action
``i`` is the i-th mode of the problem in the order the file declares them (families
expanded in index order, as ``Problem.model.modes``); the observation is the sampled
state, where the last mode's interrupt fired.  One ``step`` runs one mode to its interrupt
with the simulator ``mdl run`` uses, so a string of actions costs exactly what the same
mode string costs in ``mdl run``:

* reward = -(the mode's cost: running cost over the mode plus the per-mode cost),
  undiscounted between modes (a discount per time weights costs inside the mode from its
  start: CostModel.log_rate); ``info["weight"]`` is the weight mdl gives that cost (gamma^k per mode,
  gamma^t per time, the one rule of ``CostModel.weight``), ``info["discount"]`` the factor
  of the next state's value (gamma, or gamma^tau for semi-Markov learners), so that
  sum_k weight_k * reward_k = -(the program's cost);
* ``terminated`` when a mode ends on the goal set or in chi-infinity (reward
  ``-chi_penalty``, by default -inf: the program has no finite cost); ``truncated`` after
  ``horizon`` modes.  Where the program ends at the goal or the horizon its terminal cost
  is paid, in that step's reward (times ``info["discount"]``): a learner should not
  bootstrap past it.

gymnasium is imported here and only here: ``import mdl`` never imports it.  Importing this
module registers ``mdl/ModeEnv-v0``; ``gymnasium.make("mdl.gym:mdl/ModeEnv-v0", ...)``
imports it on the way (gymnasium 1.x no longer loads the ``gymnasium.envs`` entry point
that mdl also declares).
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, ClassVar

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as err:  # the optional extra
    raise ImportError("mdl.gym needs gymnasium: pip install 'mdl[gym]'") from err

from .api import Problem, load
from .base.errors import MdlError, UsageError
from .base.numbers import short, vec
from .sim.run_mode import CAUSES, NOOP, run_mode
from .sim.run_program import ProgramRun

ENV_ID = "mdl/ModeEnv-v0"
# Model time (steps for a discrete system) of the probe that tells a no-op from a mode
# that moves: the entry rule is decided before the first step, so any positive limit
# gives the same answer, and a tiny one costs one step at most.
_PROBE_TIME = 1e-12
_STOP = "stop"


class ModeEnv(gymnasium.Env):
    """A Gymnasium environment whose actions are the modes of an MDL problem.

    Parameters
    ----------
    problem : Problem, str or path-like
        A loaded problem, a path to an ``.mdl`` file, or MDL text (``mdl.load``).
    horizon : int, optional
        Modes per episode before truncation (default: the file's ``learn.horizon``).
    start_box : (low, high), optional
        Every ``reset`` draws the start state uniformly from this box (seeded by
        ``reset(seed=...)``), for agents that learn a policy over states rather than one
        program; default: the file's x0.
    stop_action : bool
        Add action ``len(mode_names)``, "stop": end the episode here and pay the terminal
        cost, as a program of fewer than N modes does.  Refused when the file says
        ``exactly``.
    chi_penalty : float
        The reward of a mode that ends in chi-infinity is ``-chi_penalty`` (default inf,
        mdl's cost of such a program; a finite number suits learners that average).
    action_mask : bool
        Compute ``info["action_mask"]`` (int8 per action, gymnasium's convention: 1 for an
        action that does something, 0 for a mode that would be a no-op from the new state,
        its interrupt already holding; all 0 after the last step).  Costs one probe per
        mode at each new state, cached with the transitions; None when False.
    cache : int
        Transitions and state data kept, keyed by the exact state (the dynamics are
        deterministic, so a cached step is the same step bit for bit); 0: none.
    render_mode : {"ansi"}, optional
        ``render()`` returns one line: modes so far, time, state, cost so far.
    """

    # render_fps: what gymnasium's checker asks of every render mode; text has no frame rate.
    metadata: ClassVar[dict] = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(self, problem: Problem | str | os.PathLike, horizon: int | None = None, *, start_box=None,
                 stop_action: bool = False, chi_penalty: float = math.inf, action_mask: bool = True,
                 cache: int = 100_000, render_mode: str | None = None):
        self.problem = problem if isinstance(problem, Problem) else load(problem)
        model = self.problem.model
        self.model = model
        self.system = self.problem.system
        self.sim = model.simulate
        self._probe = dataclasses.replace(self.sim, time_limit=_PROBE_TIME)
        self.horizon = _horizon(model, horizon)
        if stop_action and model.learn.exactly:
            raise UsageError("stop_action: the problem says learn.exactly (programs of exactly N modes), so no "
                             "program stops early")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise UsageError(f"render_mode {render_mode!r}: ModeEnv renders {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.mode_names = tuple(model.mode_name(m) for m in model.modes)
        self.stop_action = bool(stop_action)
        self.action_names = self.mode_names + ((_STOP,) if stop_action else ())
        self.chi_penalty = float(chi_penalty)
        self.want_mask = bool(action_mask)
        self.cache_size = max(0, int(cache))
        n = model.system.n
        bound = float(self.sim.divergence)  # past it a state ends in chi-infinity
        self.observation_space = spaces.Box(-bound, bound, shape=(n,), dtype=np.float64)
        self.action_space = spaces.Discrete(len(self.action_names))
        self.start_box = None if start_box is None else _box(start_box, n, bound)
        self._transitions: dict[tuple[int, bytes], tuple] = {}
        self._goals: dict[bytes, bool] = {}
        self._masks: dict[bytes, np.ndarray] = {}
        self._run = self._new_run(np.array(model.system.x0, dtype=float))
        self._done = True

    # -- Gymnasium's API --------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode at x0, ``options["x0"]``, or a random state of the start box
        (``options["start_box"]`` or the constructor's); returns (observation, info)."""
        super().reset(seed=seed)
        options = options or {}
        n = self.model.system.n
        bound = float(self.sim.divergence)
        box = _box(options["start_box"], n, bound) if options.get("start_box") is not None else self.start_box
        if options.get("x0") is not None:
            x = _state(options["x0"], n, bound)
        elif box is not None:
            x = self.np_random.uniform(box[0], box[1])
        else:
            x = np.array(self.model.system.x0, dtype=float)
        self._run = self._new_run(x)
        self._done = False
        return self._observe(x), {"modes": 0, "time": 0.0, "weight": float(self.model.cost.weight(0, 0.0)),
                                  "action_mask": self._mask(x)}

    def step(self, action):
        """Run one mode (or stop) from the current state: (obs, reward, terminated, truncated, info)."""
        if self._done:
            raise UsageError("the episode has ended: call reset() before step()")
        n_actions = int(self.action_space.n)
        if isinstance(action, np.ndarray) and action.shape == ():
            action = action.item()
        if isinstance(action, bool) or not isinstance(action, (int, np.integer)) or not 0 <= action < n_actions:
            raise UsageError(f"action {action!r} is not one of the {n_actions} actions 0..{n_actions - 1}")
        a = int(action)
        if a == len(self.mode_names):
            return self._stop_here()
        run = self._run
        x_next, tau, cost, cause, rate = row = self._transition(a, run.x)
        discount = float(self.model.cost.weight(1, tau))
        run.step(self.model.modes[a], row)  # the program's rules: chi-infinity, zeno, the goal
        info = {"mode": self.mode_names[a], "duration": tau, "cause": CAUSES[cause],
                "rate": abs(rate) if math.isfinite(rate) else None,
                "cost": cost, "weight": float(run.weight), "discount": discount, "terminal_cost": 0.0, "goal": False,
                "modes": run.k, "time": run.t}
        if run.status == "incomplete":
            return self._chi(x_next, info)
        goal = run.status == "goal"
        info["goal"] = goal
        truncated = not goal and run.k >= self.horizon
        reward = 0.0 - cost  # not -0.0 for a mode that costs nothing
        if goal or truncated:
            terminal = run.finish()  # paid only where the program ends
            if run.status == "incomplete":
                return self._chi(x_next, info)
            info["terminal_cost"] = terminal
            reward -= discount * terminal
        self._done = goal or truncated
        info["action_mask"] = self._mask(x_next) if not self._done else self._ended()
        return self._observe(x_next), float(reward), bool(goal), bool(truncated), info

    def render(self):
        if self.render_mode != "ansi":
            return None
        run = self._run
        return (f"modes {run.k}/{self.horizon}, t = {short(run.t)}, x = {vec(run.x)}, "
                f"cost so far {short(run.total, 10)}")

    @property
    def spec(self):
        return self._spec

    @spec.setter
    def spec(self, value) -> None:
        # gymnasium.make records the keyword arguments in the spec and deep-copies them to
        # make the environment again (check_env, spec.make); a Problem holds machine code
        # and cannot be copied, so a problem loaded from a file is recorded by its path.
        if value is not None and isinstance(value.kwargs.get("problem"), Problem) and value.kwargs["problem"].path:
            value = dataclasses.replace(value, kwargs={**value.kwargs, "problem": value.kwargs["problem"].path})
        self._spec = value

    _spec = None

    # -- the parts of a step ----------------------------------------------------------

    def _new_run(self, x: np.ndarray) -> ProgramRun:
        return ProgramRun(self.model, self.system, self.sim, x0=x, at_goal=self._goal, record=False)

    def _stop_here(self):
        """The stop action: the program ends at the current state and pays its terminal cost."""
        run = self._run
        goal = self._goal(run.x)
        weight = float(self.model.cost.weight(run.k, run.t))
        terminal = run.finish()
        info = {"mode": _STOP, "duration": 0.0, "cause": _STOP, "rate": None, "cost": 0.0, "weight": weight,
                "discount": 1.0, "terminal_cost": terminal, "goal": goal, "modes": run.k, "time": run.t}
        if run.status == "incomplete":
            return self._chi(run.x, info)
        self._done = True
        info["action_mask"] = self._ended()
        return self._observe(run.x), float(-terminal), True, False, info

    def _chi(self, x: np.ndarray, info: dict):
        """The program ended in chi-infinity (its cause from the run's rules): the episode ends."""
        self._done = True
        info["cause"] = self._run.cause
        info["action_mask"] = self._ended()
        return self._observe(x), -self.chi_penalty, True, False, info

    def _transition(self, a: int, x: np.ndarray) -> tuple:
        """(next state, duration, cost, cause, L_f g) of mode ``a`` from x, cached."""
        key = (a, x.tobytes())
        hit = self._transitions.get(key)
        if hit is not None:
            return hit
        result = run_mode(self.system.modes[a], x[None, :], self.sim).row(0)
        self._remember(self._transitions, key, result)
        return result

    def _goal(self, x: np.ndarray) -> bool:
        """Whether x is on the goal set, cached."""
        key = x.tobytes()
        hit = self._goals.get(key)
        if hit is None:
            hit = bool(self.system.at_goal(x[None, :])[0])
            self._remember(self._goals, key, hit)
        return hit

    def _ended(self) -> np.ndarray | None:
        """The mask after an episode's last step: no action is left (not probed)."""
        return np.zeros(self.action_space.n, dtype=np.int8) if self.want_mask else None

    def _mask(self, x: np.ndarray) -> np.ndarray | None:
        """The action mask at x (a new array per call: callers keep them), cached."""
        if not self.want_mask:
            return None
        key = x.tobytes()
        mask = self._masks.get(key)
        if mask is None:
            # The entry rule, decided by the simulator itself: a mode is a no-op where its
            # probe ends as one (run_mode decides before the first step).
            mask = np.ones(self.action_space.n, dtype=np.int8)
            X = x[None, :]
            for a, cm in enumerate(self.system.modes):
                mask[a] = run_mode(cm, X, self._probe).cause[0] != NOOP
            self._remember(self._masks, key, mask)
        return mask.copy()

    def _remember(self, table: dict, key, value) -> None:
        if not self.cache_size:
            return
        if len(table) >= self.cache_size:
            table.clear()  # bounded memory; a cleared entry is recomputed, identically
        table[key] = value

    def _observe(self, x: np.ndarray) -> np.ndarray:
        """The state as an observation: a new float64 array inside the observation space
        (the last state of a chi-infinity run may be past the divergence bound, or NaN)."""
        bound = self.observation_space.high
        if np.all(np.abs(x) <= bound):  # the usual case (False for NaN)
            return x.astype(np.float64)  # a copy
        return np.clip(np.nan_to_num(x, nan=0.0, posinf=bound[0], neginf=-bound[0]), -bound, bound).astype(np.float64)


def _horizon(model, horizon: int | None) -> int:
    N = model.learn.horizon if horizon is None else horizon
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
        raise MdlError(f"the horizon must be an integer of at least 1, got {N!r}")
    if N > model.simulate.max_switches:
        raise MdlError(f"the horizon {N} is past simulate.max_switches = {model.simulate.max_switches}")
    return int(N)


def _state(x, n: int, bound: float) -> np.ndarray:
    try:
        v = np.array(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise UsageError(f"the start state {x!r} is not a vector of numbers") from None
    if v.size != n:
        raise UsageError(f"the start state has {v.size} components, the system has {n}")
    if not np.all(np.isfinite(v)) or np.any(np.abs(v) > bound):
        raise UsageError(f"the start state {vec(v)} is not finite within simulate.divergence = {bound:g}")
    return v


def _box(box, n: int, bound: float) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of a start box, checked: n components each, low <= high, finite."""
    try:
        low, high = box
    except (TypeError, ValueError):
        raise UsageError("a start box is a pair (low, high) of vectors") from None
    low, high = _state(low, n, bound), _state(high, n, bound)
    if np.any(low > high):
        raise UsageError(f"the start box has low {vec(low)} above high {vec(high)}")
    return low, high


def register_envs() -> None:
    """Register ``mdl/ModeEnv-v0`` with gymnasium (once; the ``gymnasium.envs`` entry point)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="mdl.gym:ModeEnv")


register_envs()

__all__ = ["ENV_ID", "ModeEnv", "register_envs"]
