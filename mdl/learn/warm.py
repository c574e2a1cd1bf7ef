"""The child of learn/ahead.py: ``python -m mdl.learn.warm`` compiles learning's compiled
functions (calls.LEARNING) and keeps their object files, while its parent compiles the core.
"""

from __future__ import annotations

import sys

from . import ahead
from .calls import LEARNING


def main() -> int:
    ahead._inside = True  # no child of its own
    LEARNING.compile_missing()
    return 0


if __name__ == "__main__":
    sys.exit(main())
