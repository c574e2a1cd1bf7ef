"""The child of learn/ahead.py: ``python -m mdl.learn.warm METHOD`` learns a tiny problem by
METHOD ("q" or "dp"), so that every compiled function of learning is compiled and cached.
"""

from __future__ import annotations

import sys

from ..model.checker import check
from . import ahead
from .learner import learn

# The smallest problem that takes every compiled function of learning: a discrete one (its
# core compiles in 3 s), with modes that end and modes that do not, merges and a depth of 3.
PROBLEM = """
system discrete { state x = 0 input u next x = x + u }
law up: u = 1
law down: u = -1
interrupt far: abs(x) >= 2
interrupt once: x != 0
modes (up, far), (down, far), (up, once), (down, once)
cost { terminal: (x - 1)^2 }
learn { horizon: 3 }
"""


def main(argv: list[str]) -> int:
    ahead._inside = True  # no child of its own: it would wait for it, and that one for the next
    learn(check(PROBLEM, file="<learn ahead>"), method=argv[0] if argv and argv[0] in ("q", "dp") else "q")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
