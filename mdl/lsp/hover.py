"""What a name is, in words for a hover: its declaration, value, shape, range or meaning.

A declaration is shown as its source text (as written, never a recovery stand-in of a
statement with an error) and where it is: its line, in another file that file's name
relative to the document's folder.

Built-in functions and clocks have their signature and meaning here (a test keeps this
table and the operation table naming the same functions); settings their default (the
settings dataclasses) and meaning (mdl/model/settings.py, the schema's own table).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..base.errors import Span
from ..base.numbers import exact, vec
from ..lang import ast
from ..lang.printer import expr_text
from ..model.ir import LearnSettings, SimSettings
from ..model.settings import LEARN_SCHEMA, MEANINGS, SIM_SCHEMA
from .symbols import Index, Occurrence

# name -> (signature, meaning); the functions of mdl/model/optable.py's FUNCTIONS.
FUNCTION_DOCS = {
    "sin": ("sin(x)", "sine, elementwise"), "cos": ("cos(x)", "cosine, elementwise"),
    "tan": ("tan(x)", "tangent, elementwise"), "exp": ("exp(x)", "e^x, elementwise"),
    "log": ("log(x)", "natural logarithm, elementwise"), "sqrt": ("sqrt(x)", "square root, elementwise"),
    "tanh": ("tanh(x)", "hyperbolic tangent, elementwise"), "abs": ("abs(x)", "absolute value, elementwise"),
    "sign": ("sign(x)", "-1, 0 or 1, elementwise"), "floor": ("floor(x)", "largest integer <= x"),
    "ceil": ("ceil(x)", "smallest integer >= x"), "atan2": ("atan2(y, x)", "the angle of (x, y), in (-pi, pi]"),
    "min": ("min(a, b, ...)", "the smallest argument (of one vector: its smallest component)"),
    "max": ("max(a, b, ...)", "the largest argument (of one vector: its largest component)"),
    "norm": ("norm(v)", "Euclidean norm of a vector"), "dot": ("dot(a, b)", "dot product of two vectors"),
    "clamp": ("clamp(x, lo, hi)", "x limited to [lo, hi]"), "sum": ("sum(v)", "the sum of the components"),
    "inside": ("inside(p, walls)", "whether point p is inside an obstacle"),
    "clearance": ("clearance(p, walls)", "distance from p to the nearest wall (0 inside)"),
}
SHAPE_DOCS = {
    "rect": ("rect(lo, hi)", "the box between two corners"),
    "polygon": ("polygon(p1, p2, p3, ...)", "the polygon of these corners"),
    "circle": ("circle(center, radius)", "a disc"),
    "distance": ("distance(x, ...)", "arc length of the given state coordinates in the mode (a clock)"),
}
CLOCK_DOCS = {
    "t": "clock t: the time spent in the mode (continuous systems); only in interrupts",
    "steps": "clock steps: the steps taken in the mode (discrete systems); only in interrupts",
    "dist": "clock dist: arc length of the whole state in the mode; only in interrupts",
}
COST_DOCS = {
    "running": "integrated over time (continuous) or summed per step (discrete)",
    "mode": "paid by every mode, at its end state",
    "terminal": "paid where the program stops",
    "goal": "a condition: a mode ending here ends the program",
    "discount": "gamma per mode (per mode) or gamma^duration (per time)",
}


def _code(text: str) -> str:
    return f"```mdl\n{text}\n```"


def setting_doc(key: str) -> str | None:
    for kind, schema, defaults in (("learn", LEARN_SCHEMA, LearnSettings()), ("simulate", SIM_SCHEMA, SimSettings())):
        if key in schema:
            default = getattr(defaults, key)
            shown = exact(default) if isinstance(default, (int, float)) and not isinstance(default, bool) else \
                str(default).lower()
            if key in ("interval", "updates") and default == 0:
                shown = "auto"
            choices = schema[key][2] if schema[key][0] == "choice" else None
            extra = f"; one of {', '.join(choices)}" if choices else ""
            return f"`{key}` ({kind} setting), default `{shown}`{extra}: {MEANINGS.get(key, '')}"
    return None


def builtin_doc(name: str) -> str | None:
    if name in CLOCK_DOCS:
        return CLOCK_DOCS[name]
    sig = FUNCTION_DOCS.get(name) or SHAPE_DOCS.get(name)
    if sig is not None:
        return f"{_code(sig[0])}\nbuilt-in: {sig[1]}"
    return None


def _family(node) -> str:
    family = getattr(node, "family", ()) or ()
    if not family:
        return ""
    ranges = ", ".join(f"{f.name} in {expr_text(f.lo)}..{expr_text(f.hi)}" for f in family)
    return f"\n\na family: {ranges}"


def _value(value) -> str:
    arr = np.asarray(value)
    if arr.dtype == bool:
        return str(bool(arr)).lower() if arr.ndim == 0 else str(arr.tolist()).lower()
    if arr.ndim == 0:
        return exact(float(arr))
    if arr.ndim == 1:
        return vec(arr)
    return "[" + ", ".join(vec(row) for row in arr) + "]"


SHOWN_LINES = 12  # of a declaration's text in a hover


def source_text(span: Span, source: str) -> str:
    """The text of a statement as written, its first ``SHOWN_LINES`` lines."""
    lines = source.split("\n")[span.line - 1:span.end_line]
    if not lines:
        return ""
    if span.end_line == span.line:
        lines[0] = lines[0][:span.end_column - 1]
    else:
        lines[-1] = lines[-1][:span.end_column - 1]
    lines[0] = lines[0][span.column - 1:]
    cut = len(lines) > SHOWN_LINES
    return "\n".join(lines[:SHOWN_LINES] + (["..."] if cut else [])).rstrip()


def place(span: Span, document: str) -> str:
    """Where a declaration is, for a reader of ``document``: ``line 3``, or ``base.mdl:3``
    (relative to the document's folder; the name alone when that climbs out of it)."""
    if span.file == document:
        return f"line {span.line}"
    name = Path(span.file).name
    if Path(span.file).is_absolute() and Path(document).is_absolute():
        rel = os.path.relpath(span.file, Path(document).parent)
        name = name if rel.startswith("..") else rel
    return f"{name}:{span.line}"


def describe(occ: Occurrence, index: Index, model, sources: dict[str, str], document: str) -> str | None:
    """The hover text (markdown) of the name under the cursor, or None."""
    if occ.role == "setting":
        return setting_doc(occ.name)
    if occ.role == "cost":
        doc = COST_DOCS.get(occ.name)
        return f"`{occ.name}` (cost): {doc}" if doc else None
    decl = index.declarations.get(occ.key)
    if decl is None:
        return builtin_doc(occ.name)
    node = decl.node
    if isinstance(node, ast.FamilyIndex):
        return f"family index `{node.name}` in {expr_text(node.lo)}..{expr_text(node.hi)}"
    head = _code(source_text(node.span, sources.get(node.span.file, "")))
    where = f"\n\ndeclared at {place(decl.span, document)}"
    return head + _details(node, model) + _family(node) + where


def _details(node, model) -> str:
    """What the model knows of a declaration beyond its text (the file checked)."""
    if isinstance(node, ast.Const):
        if model is not None and node.name in model.consts:
            return f"\n\nconstant = {_value(model.consts[node.name])}"
        return "\n\nconstant"
    if isinstance(node, ast.Let):
        return "\n\na named expression of the state: written wherever it is used"
    if isinstance(node, ast.StateDecl):
        var = next((v for v in model.system.states if v.name == node.name), None) if model is not None else None
        if var is None:
            return "\n\nstate"
        x0 = model.system.x0[var.start:var.start + var.size]
        shape = "a scalar" if not var.shape else f"shape ({var.shape[0]},)"
        return f"\n\nstate: {shape}, x0 = {_value(x0) if var.shape else exact(float(x0[0]))}"
    if isinstance(node, ast.InputDecl):
        return "\n\ninput: set by every law"
    if isinstance(node, ast.ClockDecl):
        return "\n\nclock: arc length of these coordinates in the mode; only in interrupts"
    if isinstance(node, ast.Law) and model is not None:
        members = [k for k in model.laws if k == node.name or k.startswith(node.name + "[")]
        return f"\n\nlaw ({len(members)} member{'s' * (len(members) != 1)})" if node.family else "\n\nlaw"
    if isinstance(node, ast.Interrupt):
        return "\n\ninterrupt" + (" (edge: must become true after being false)" if node.edge else "")
    if isinstance(node, ast.Program):
        return f"\n\nprogram of {len(node.items)} item{'s' * (len(node.items) != 1)}"
    return ""


def schema_keys(kind: str) -> list[str]:
    return list(LEARN_SCHEMA if kind == "learn" else SIM_SCHEMA)


__all__ = ["CLOCK_DOCS", "COST_DOCS", "FUNCTION_DOCS", "SHAPE_DOCS", "builtin_doc", "describe", "place", "schema_keys",
           "setting_doc", "source_text"]
