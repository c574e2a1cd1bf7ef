"""Pictures of runs and analyses (matplotlib, without pyplot): each function draws into an
optional ``Axes`` and returns the ``Figure``, so a notebook shows it inline and the command
line saves it."""

from .robust import plot_robust
from .trace import plot_trace

__all__ = ["plot_robust", "plot_trace"]
