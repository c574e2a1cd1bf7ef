"""The checker's worlds: grids (the §2.3 maze) and obstacles (the §3.2 walls)."""

from __future__ import annotations

import numpy as np

from ..base.limits import limit, limit_hint
from ..lang import ast
from .check_common import err
from .ir import (
    NUM,
    GridModel,
    ObstacleModel,
    Type,
)
from .typecheck import Entry, lower


class Worlds:
    def grid(self, g: ast.Grid) -> GridModel:
        rows = g.rows
        width = len(rows[0])
        if width == 0:
            raise err("grid rows must not be empty", g)
        if width * len(rows) > limit("grid_cells"):
            raise err(f"grid has {width * len(rows)} cells; {limit_hint('grid_cells')}", g)
        marks: dict[str, tuple[int, int]] = {}
        cells = np.zeros((width, len(rows)), dtype=bool)
        for r, row in enumerate(rows):
            if len(row) != width:
                raise err(f"grid row {r + 1} has {len(row)} cells, the first has {width}", g)
            x2 = len(rows) - 1 - r  # the last row is x2 = 0, as on a map
            for x1, ch in enumerate(row):
                if ch not in ".#SG":
                    raise err(f"grid cell {ch!r} in row {r + 1}: use '.', '#', 'S' (start) or 'G' (goal)", g)
                if ch in "SG":
                    if ch in marks:
                        raise err(f"grid has more than one '{ch}' cell", g)
                    marks[ch] = (x1, x2)
                cells[x1, x2] = ch == "#"
        model = GridModel(g.name, cells, marks.get("S"), marks.get("G"), g.span)
        self.declare(g.name, Entry("grid", model), g)
        return model

    def _point(self, expr, what: str) -> np.ndarray:
        ir = lower(expr, self.scope((), "in an obstacle"))
        if ir.type != Type("num", (2,)):
            raise err(f"{what} must be a 2-vector, got {ir.type}", expr)
        return ir.value

    def obstacle(self, o: ast.Obstacle) -> ObstacleModel:
        polygons = []
        for shape in o.shapes:
            if shape.kind == "rect":
                if len(shape.args) != 2:
                    raise err("rect() takes two corners: rect([x1, y1], [x2, y2])", shape)
                a, b = (self._point(x, "a corner") for x in shape.args)
                lo, hi = np.minimum(a, b), np.maximum(a, b)
                if np.any(hi <= lo):
                    raise err("rect() has zero width or height", shape)
                polygons.append(np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]]))
            elif shape.kind == "polygon":
                if len(shape.args) < 3:
                    raise err("polygon() takes at least three vertices", shape)
                polygons.append(np.array([self._point(x, "a vertex") for x in shape.args]))
            elif shape.kind == "circle":
                if len(shape.args) != 2:
                    raise err("circle() takes a centre and a radius: circle([x, y], r)", shape)
                c = self._point(shape.args[0], "the centre")
                r = lower(shape.args[1], self.scope((), "in an obstacle"))
                if r.type != NUM or float(r.value) <= 0:
                    raise err("the radius must be a positive number", shape.args[1])
                ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
                polygons.append(c + float(r.value) * np.stack([np.cos(ang), np.sin(ang)], axis=1))
            else:
                raise err(f"unknown shape '{shape.kind}' (use rect, polygon or circle)", shape)
        model = ObstacleModel(o.name, tuple(polygons), o.span)
        self.declare(o.name, Entry("obstacle", model), o)
        return model

    # ---- the system --------------------------------------------------------------------------
