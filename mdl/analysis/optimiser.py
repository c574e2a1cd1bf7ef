"""What scipy's L-BFGS-B says when it stops, in words a user can act on.

scipy's messages changed with its C rewrite of L-BFGS-B (1.15): a failed line search used to
say ``ABNORMAL_TERMINATION_IN_LNSRCH`` and now says ``ABNORMAL:`` with nothing after it, so
mdl says what each means itself and keeps scipy's own text beside it.
"""

from __future__ import annotations

import scipy

# (a piece of scipy's message, what it means), first match wins; both spellings of each.
WORDS = (
    ("ABNORMAL", "the line search found no lower point along L-BFGS-B's direction: a valley narrower "
                 "than its curvature model, or a gradient at odds with the cost"),
    ("REL_REDUCTION", "L-BFGS-B's relative-reduction test: the cost stopped falling by more than rounding"),
    ("RELATIVE REDUCTION", "L-BFGS-B's relative-reduction test: the cost stopped falling by more than rounding"),
    ("PROJ_G", "the projected gradient is below its tolerance"),
    ("PROJECTED GRADIENT", "the projected gradient is below its tolerance"),
    ("ITERATIONS REACHED LIMIT", "the iteration limit (--iterations)"),
    ("EVALUATIONS EXCEEDS LIMIT", "the limit on cost evaluations"),
)


def why_stopped(res) -> str | None:
    """None when L-BFGS-B converged; else why it stopped, with scipy's own words."""
    if res.success:
        return None
    raw = str(res.message).strip()
    meaning = next((words for key, words in WORDS if key in raw.upper()), None)
    said = f"scipy {scipy.__version__} said {raw!r}"
    return f"{meaning}; {said}" if meaning else f"L-BFGS-B stopped; {said}"


__all__ = ["WORDS", "why_stopped"]
