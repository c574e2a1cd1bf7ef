"""What learning tells a progress display after each batch of work."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class Tick:
    """What a progress display is told (``progress(phase, done, tick)``) after each batch.

    ``explore``: ``done`` of ``total`` frontier states expanded at ``depth`` (1 to
    ``horizon``); ``learn``: ``done`` Q updates over ``nodes`` (state, depth) nodes.
    """

    phase: str
    done: int
    total: int = 0  # 0: not known in advance
    depth: int = 0
    horizon: int = 0
    states: int = 0  # distinct states known
    pairs: int = 0  # (state, mode) pairs integrated so far
    nodes: int = 0
    modes: int = 0  # pairs per state


__all__ = ["Tick"]
