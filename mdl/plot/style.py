"""What every picture of mdl shares: its colours, its legend outside the data, its number
labels placed where they do not cover each other.

The colours are one qualitative palette, defined here only.  Red and green are kept out of
it, since they have a meaning of their own in every picture (a mode that ended in
chi-infinity; the goal set); grey is kept out too, being the colour of walls.
"""

from __future__ import annotations

import numpy as np

from ..base.numbers import short
from ..base.shown import printable

PALETTE = ("tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
# The same hues, light (tab20's pairs): the second seven modes of a long run.
LIGHT = ("#aec7e8", "#ffbb78", "#c5b0d5", "#c49c94", "#f7b6d2", "#dbdb8d", "#9edae5")
FAILED = "tab:red"  # a mode that ended in chi-infinity
GOAL = "tab:green"  # the goal set, the goal cell
MARK = "black"  # start, switch points, the target of the cost

LABEL_SIZE = 8  # points: the numbers of switch points
LEGEND_SIZE = 8


def set_title(ax, text: str, **options) -> None:
    """A title as it is written: a ``$`` in a file's name is not mathtext (an error there
    ends the drawing), and control characters and a name's bytes that are not UTF-8
    (which an SVG cannot hold) are written as escapes (``shown.printable``)."""
    ax.set_title(printable(text, surrogates=False), parse_math=False, **options)


def point_text(v) -> str:
    """(1, 1), (9.5, 9.5): a point as the legend names it, four digits a coordinate."""
    return "(" + ", ".join(short(float(x), 4) for x in v) + ")"


def distinct(k: int) -> list:
    """``k`` colours, no two alike: the palette, then its light variants, or (past both)
    hues spread evenly round the colour wheel, since a repeated colour would say two
    modes are one."""
    if k <= len(PALETTE) + len(LIGHT):
        return list((PALETTE + LIGHT)[:k])
    import matplotlib

    wheel = matplotlib.colormaps["hsv"]
    return [matplotlib.colors.to_hex(wheel(i / k)) for i in range(k)]


# The legend's rows: what the run did first, then where it stood (the order of reading).
_CONTEXT = ("surface", "start", "target", "goal")


def _rank(label: str) -> int:
    return next((k + 1 for k, word in enumerate(_CONTEXT) if label.startswith(word)), 0)


def legend_outside(ax) -> None:
    """The legend to the right of the axes, where it cannot cover the data: the modes
    first, then the surfaces, the start, the target and the goal."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        order = sorted(range(len(labels)), key=lambda i: _rank(labels[i]))  # stable: modes keep their order
        ax.legend([handles[i] for i in order], [labels[i] for i in order], loc="upper left",
                  bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=LEGEND_SIZE, framealpha=0.9)


def equal_box(box, least: float = 1 / 3):
    """``box`` ((x0, x1), (y0, y1)) with its shorter side widened, about its centre, to at
    least ``least`` of the longer one: at equal aspect a flat run would otherwise be drawn
    as a strip too thin to read."""
    (x0, x1), (y0, y1) = box
    long = max(x1 - x0, y1 - y0)
    out = []
    for lo, hi in ((x0, x1), (y0, y1)):
        if hi - lo < least * long:
            mid = 0.5 * (lo + hi)
            lo, hi = mid - 0.5 * least * long, mid + 0.5 * least * long
        out.append((lo, hi))
    return tuple(out)


# Where a label may go, in points from its point (beyond its marker, ``marker`` = 5 points),
# with the alignment that keeps it there: up right first (the reader's habit), then the
# other corners, the sides, and farther out.
_SPOTS = ((6, 6, "left", "bottom"), (6, -6, "left", "top"), (-6, 6, "right", "bottom"),
          (-6, -6, "right", "top"), (0, 7, "center", "bottom"), (0, -7, "center", "top"),
          (7, 0, "left", "center"), (-7, 0, "right", "center"), (12, 12, "left", "bottom"),
          (-12, -12, "right", "top"), (12, -12, "left", "top"), (-12, 12, "right", "bottom"))


def _extent(dx, dy, ha, va, w, h):
    """(x0, y0, x1, y1) of a label of size (w, h), placed at (dx, dy) with that alignment."""
    x0 = dx if ha == "left" else dx - w if ha == "right" else dx - w / 2
    y0 = dy if va == "bottom" else dy - h if va == "top" else dy - h / 2
    return x0, y0, x0 + w, y0 + h


def _overlap(e, boxes: np.ndarray) -> float:
    """The area that the extent ``e`` shares with the boxes (N, 4), summed."""
    if not len(boxes):
        return 0.0
    dx = np.clip(np.minimum(e[2], boxes[:, 2]) - np.maximum(e[0], boxes[:, 0]), 0.0, None)
    dy = np.clip(np.minimum(e[3], boxes[:, 3]) - np.maximum(e[1], boxes[:, 1]), 0.0, None)
    return float(np.sum(dx * dy))


def merge_labels(points: np.ndarray, texts: list[str], at: np.ndarray | None = None,
                 near: float = 0.0) -> tuple[np.ndarray, list[str]]:
    """One label per place: a no-op switches where the previous mode did ("2, 3"), and
    switch points closer than ``near`` on the page (``at``: their places in points) share
    one label, since two labels there would read as one number ("12")."""
    at = points if at is None else at
    heads: list[int] = []
    joined: dict[int, list[str]] = {}
    for i, text in enumerate(texts):
        head = next((h for h in heads if np.all(np.abs(at[i] - at[h]) <= near)), None)
        if head is None:
            heads.append(i)
            joined[i] = [text]
        else:
            joined[head].append(text)
    return points[heads].reshape(-1, 2), [", ".join(joined[h]) for h in heads]


def place_labels(ax, points: np.ndarray, texts: list[str], avoid=None, marker: float = 5.0,
                 size: float = LABEL_SIZE) -> list:
    """Annotate each point with its text, each label at the first spot round it that covers
    no label placed before, no point nor any of ``avoid`` (data points: markers of
    half-width ``marker`` points) and stays inside the axes; where there is none, the spot
    that covers least.  Returns the annotations.

    Call it when the limits and the aspect are final: the places are worked out in points
    on the figure as it is then (text sizes estimated from the font size, no renderer).
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if not len(texts):
        return []
    ax.apply_aspect()
    scale = 72.0 / ax.figure.dpi  # pixels to points
    points, texts = merge_labels(points, texts, ax.transData.transform(points) * scale, near=2.5 * marker)
    at = ax.transData.transform(points) * scale
    frame = ax.bbox.extents * scale
    keep = at if avoid is None or not len(avoid) else np.vstack([at, ax.transData.transform(
        np.asarray(avoid, dtype=float).reshape(-1, 2)) * scale])
    keep = keep[np.all(np.isfinite(keep), axis=1)]
    boxes = np.column_stack([keep - marker, keep + marker])
    out = []
    for (x, y), q, text in zip(at, points, texts):
        w, h = 0.62 * size * len(text), 0.95 * size
        best, cost = None, np.inf
        for dx, dy, ha, va in _SPOTS:
            e = _extent(x + dx, y + dy, ha, va, w, h)
            outside = w * h - _overlap(e, np.array([frame]))  # rounding leaves 1e-14 of a label inside
            c = _overlap(e, boxes) + 4 * (outside if outside > 1e-6 * w * h else 0.0)
            if c < cost:
                best, cost = (dx, dy, ha, va, e), c
            if c == 0:
                break
        dx, dy, ha, va, e = best
        boxes = np.vstack([boxes, e])
        out.append(ax.annotate(text, tuple(q), xytext=(dx, dy), textcoords="offset points", ha=ha, va=va,
                               fontsize=size, zorder=9))
    return out


__all__ = ["FAILED", "GOAL", "LABEL_SIZE", "LEGEND_SIZE", "LIGHT", "MARK", "PALETTE", "distinct", "equal_box",
           "legend_outside", "merge_labels", "place_labels", "point_text"]
