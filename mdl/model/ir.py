"""The checked model: names resolved, families expanded, every expression typed.

Expressions of the model are a small resolved tree (``Const``, ``StateRef``, ``InputRef``,
``ClockRef``, ``Apply``) that the compiler turns into batched callables; nothing here
refers back to the text except the spans kept for diagnostics.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Union

import numpy as np

from ..base.errors import NO_SPAN, Span


@dataclass(frozen=True)
class Type:
    """``kind`` is 'num' or 'bool'; ``shape`` is () for scalars, (n,) or (n, m)."""

    kind: str
    shape: tuple[int, ...] = ()

    def __str__(self) -> str:
        if self.kind == "bool":
            return "a condition"
        if not self.shape:
            return "a number"
        if len(self.shape) == 1:
            return f"a {self.shape[0]}-vector"
        return f"a {self.shape[0]}x{self.shape[1]} matrix"


NUM = Type("num")
BOOL = Type("bool")


@dataclass(frozen=True, eq=False)
class Const:
    value: np.ndarray  # unbatched: shape == type.shape
    type: Type


@dataclass(frozen=True, eq=False)
class StateRef:
    start: int
    type: Type  # () for a scalar state, (n,) for a vector


@dataclass(frozen=True, eq=False)
class InputRef:
    start: int
    type: Type


@dataclass(frozen=True, eq=False)
class ClockRef:
    index: int
    type: Type = NUM


@dataclass(frozen=True, eq=False)
class Apply:
    """An operation of mdl/model/ops.py; ``data`` holds static operands (indices, a grid)."""

    op: str
    args: tuple[Ir, ...]
    type: Type
    data: object = None


Ir = Union[Const, StateRef, InputRef, ClockRef, Apply]


def walk(ir: Ir) -> Iterator[Ir]:
    """Every node of an expression, each parent before its children, left to right: the
    one traversal of the expression tree (what an analysis does at each node is in the
    operation table, mdl/model/optable.py)."""
    stack = [ir]
    while stack:
        node = stack.pop()
        yield node
        if isinstance(node, Apply):
            stack.extend(reversed(node.args))


def uses(ir: Ir, kinds: tuple[type, ...]) -> bool:
    """Whether a model expression refers to any node of the given classes."""
    return any(isinstance(node, kinds) for node in walk(ir))


@dataclass(frozen=True)
class Var:
    name: str
    start: int
    size: int
    shape: tuple[int, ...]
    span: Span = NO_SPAN


@dataclass(frozen=True)
class Clock:
    """A per-mode clock: 'time', 'steps', or 'distance' over state coordinates."""

    name: str
    kind: str
    coords: tuple[int, ...] = ()


@dataclass(frozen=True)
class SystemModel:
    kind: str  # "continuous" | "discrete"
    states: tuple[Var, ...]
    inputs: tuple[Var, ...]
    x0: np.ndarray = field(compare=False)
    flow: tuple[Ir, ...] = field(compare=False)  # one per state var, in order
    clocks: tuple[Clock, ...] = ()

    @property
    def n(self) -> int:
        return sum(v.size for v in self.states)

    @property
    def m(self) -> int:
        return sum(v.size for v in self.inputs)

    @property
    def continuous(self) -> bool:
        return self.kind == "continuous"


@dataclass(frozen=True, eq=False)
class LawModel:
    key: str  # "k1" or "push[2]"
    assigns: tuple[Ir, ...]  # one per input var, in order
    span: Span = NO_SPAN


@dataclass(frozen=True, eq=False)
class InterruptModel:
    key: str
    cond: Ir
    edge: bool = False
    span: Span = NO_SPAN


@dataclass(frozen=True, eq=False)
class ModeModel:
    law: LawModel
    interrupt: InterruptModel
    name: str | None = None

    @property
    def key(self) -> str:
        return f"({self.law.key}, {self.interrupt.key})"

    def __repr__(self) -> str:
        return self.name or self.key


@dataclass(frozen=True)
class RepeatModel:
    count: int
    items: tuple[ProgramStep, ...]


ProgramStep = Union[ModeModel, RepeatModel]


@dataclass(frozen=True)
class ProgramModel:
    name: str
    items: tuple[ProgramStep, ...]
    span: Span = NO_SPAN

    def modes(self) -> Iterator[ModeModel]:
        """The mode string with every ``repeat`` unrolled, lazily: a ``repeat 10^9`` costs
        nothing until it runs, and a repeat without modes in it is skipped, not counted."""

        def walk(items):
            for item in items:
                if isinstance(item, RepeatModel):
                    if _has_modes(item.items):
                        for _ in range(item.count):
                            yield from walk(item.items)
                else:
                    yield item

        return walk(self.items)

    def flat(self, limit: int | None = None) -> tuple[ModeModel, ...]:
        """The mode string with every ``repeat`` unrolled (at most ``limit`` modes)."""
        return tuple(itertools.islice(self.modes(), limit))


def _has_modes(items) -> bool:
    return any(not isinstance(i, RepeatModel) or (i.count > 0 and _has_modes(i.items)) for i in items)


def discount_weight(gamma: float, by_time: bool, modes, duration):
    """The discount of what follows ``modes`` modes that took ``duration``: gamma^duration
    (``per time``, semi-Markov) or gamma^modes (``per mode``, the paper); 1 without a
    discount.  The one rule: the interpreter, the DP, the pruner and the Q-learning loop
    (compiled by numba from this same function) all weight costs with it; ``duration``
    may be an array."""
    if gamma == 1.0:
        return 1.0
    return gamma ** duration if by_time else gamma ** modes


@dataclass(frozen=True, eq=False)
class CostModel:
    running: Ir | None = None  # integrated over time or summed over steps
    per_mode: Ir | None = None  # paid once per mode, at the state where it ends
    terminal: Ir | None = None  # paid where the program stops
    goal: Ir | None = None  # a condition: a mode ending on it ends the program
    discount: float = 1.0
    discount_by: str = "mode"  # "mode" | "time"
    declared: bool = False  # whether the problem has a cost block (one with no entries costs 0 too)

    def weight(self, modes, duration):
        """discount_weight of this cost (see there)."""
        return discount_weight(self.discount, self.discount_by == "time", modes, duration)

    @property
    def log_rate(self) -> float | None:
        """ln gamma of a discount per time, else None: inside a mode, a cost paid s time
        units after the mode's start is weighted gamma^s = exp(log_rate * s) (the running
        cost's integrand, a discrete step's cost at the step it lands on, the per-mode cost
        at the mode's end), so a path costs the same however it is cut into modes."""
        if self.discount == 1.0 or self.discount_by != "time":
            return None
        return math.log(self.discount)

    def in_mode(self, t):
        """The weight of a cost paid ``t`` after its mode's start (a number or an array):
        gamma^t under a discount per time (log_rate), else 1."""
        rate = self.log_rate
        return 1.0 if rate is None else np.exp(rate * np.asarray(t, dtype=float))


@dataclass(frozen=True, eq=False)
class StartSet:
    """``learn.starts``: the starts a program is learned over (the nominal x0 stays the
    system's ``state`` declaration).

    Either explicit ``points`` (K, n), or ``count`` points drawn uniformly from the box
    [``low``, ``high``] by the generator seeded with ``learn.seed``: the same points on
    every run with that seed (``resolve``).
    """

    points: np.ndarray | None = None  # (K, n)
    low: np.ndarray | None = None  # (n,)
    high: np.ndarray | None = None
    count: int = 0
    span: Span = NO_SPAN

    @property
    def size(self) -> int:
        """K, the number of starts."""
        return self.count if self.points is None else int(self.points.shape[0])

    def resolve(self, seed: int) -> np.ndarray:
        """The starts as a (K, n) array: the points, or the box's draws under ``seed``."""
        if self.points is not None:
            return self.points.copy()
        rng = np.random.default_rng(seed)
        return rng.uniform(self.low, self.high, size=(self.count, self.low.size))

    def describe(self) -> str:
        """For people: ``9 points`` or ``box([0.9, 0.9], [1.1, 1.1], 64)``."""
        if self.points is not None:
            return f"{self.size} point{'s' * (self.size != 1)}"
        low, high = (", ".join(f"{x:.12g}" for x in v) for v in (self.low, self.high))
        return f"box([{low}], [{high}], {self.count})"


@dataclass(frozen=True)
class LearnSettings:
    horizon: int = 5
    exactly: bool = False
    method: str = "q"  # "q" | "dp"
    alpha: str = "1"  # a number, or "1/k" / "1/sqrt(k)" schedules over visits of a pair
    init: str = "pessimistic"  # or a number
    interval: int = 0  # stationarity interval L; 0 = automatic (several times the pair count)
    epsilon: float = 1e-9
    updates: int = 0  # update budget; 0 = automatic
    exploration: str = "uniform"  # "uniform" | "biased"
    confidence: float = 0.5
    prune: str = "none"  # "none" | "bound" | "heuristic"
    beam: int = 1000  # nodes kept per depth by heuristic pruning
    merge_tol: float = 1e-6
    max_states: int = 20_000_000
    seed: int = 0
    workers: int = 1  # processes for large frontiers of affine modes; 0 = one per core
    starts: StartSet | None = None  # learn over a set of starts (None: from x0 alone)
    objective: str = "mean"  # over the starts: "mean" or "max" (worst case)


@dataclass(frozen=True)
class SimSettings:
    time_limit: float = 100.0  # per mode, in model time (continuous) or steps (discrete)
    divergence: float = 1e40
    max_switches: int = 10_000
    max_zero_length: int = 1_000
    rtol: float = 1e-10
    atol: float = 1e-12
    event_tol: float = 1e-12
    graze_tol: float = 1e-6
    semantics: str = "level"  # "level" | "edge"
    backend: str = "auto"  # accepted for files of mdl 0.1, ignored: one compiled core runs every mode
    max_step: float = float("inf")  # largest Runge-Kutta step (for running costs that jump)


@dataclass(frozen=True, eq=False)
class GridModel:
    name: str
    cells: np.ndarray  # bool, shape (width, height), indexed [x1, x2], x2 = 0 at the bottom
    start: tuple[int, int] | None
    goal: tuple[int, int] | None
    span: Span = NO_SPAN


@dataclass(frozen=True, eq=False)
class ObstacleModel:
    name: str
    polygons: tuple[np.ndarray, ...]  # each (k, 2), counter-clockwise or not
    span: Span = NO_SPAN


@dataclass(frozen=True, eq=False)
class Model:
    """A checked problem: what ``mdl.check`` returns and every later stage consumes."""

    name: str
    file: str
    system: SystemModel
    consts: dict[str, np.ndarray]
    laws: dict[str, LawModel]
    interrupts: dict[str, InterruptModel]
    modes: tuple[ModeModel, ...]
    named_modes: dict[str, ModeModel]
    programs: dict[str, ProgramModel]
    cost: CostModel
    learn: LearnSettings
    simulate: SimSettings
    grids: dict[str, GridModel]
    obstacles: dict[str, ObstacleModel]
    module: object = None  # the ast.Module of the main file
    sources: dict[str, str] = field(default_factory=dict)
    includes: tuple[str, ...] = ()  # include statements of the main file, as written
    names: frozenset[str] = frozenset()  # every name declared, in this file or an included one

    def mode_name(self, mode: ModeModel) -> str:
        return mode.name or mode.key
