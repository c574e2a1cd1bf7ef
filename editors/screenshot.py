"""Draw docs/editor.png: an MDL file as the editor shows it, from the real parts.

The colours are the scopes the TextMate grammar gives each token (editors/textmate.py
tokenizes as TextMate does), painted with the colours of VS Code's Dark+ theme; the
squiggles, gutter marks and messages are the language server's own diagnostics for the
text (mdl.lsp.analysis: what ``mdl lsp`` publishes), at the ranges it sends.  Nothing is
drawn by hand::

    python editors/screenshot.py            # writes docs/editor.png
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))

import textmate  # noqa: E402

from mdl.lsp import analysis  # noqa: E402

# Dark+ colours by scope prefix, the longest prefix winning.
THEME = {
    "comment": "#6A9955", "string": "#CE9178", "constant.numeric": "#B5CEA8", "constant.language": "#569CD6",
    "storage": "#569CD6", "keyword.control": "#C586C0", "keyword.operator": "#D4D4D4",
    "keyword.operator.word": "#569CD6", "entity.name.function": "#DCDCAA", "entity.name.type": "#4EC9B0",
    "entity.name.section": "#4EC9B0", "support.function": "#DCDCAA", "variable": "#9CDCFE",
    "variable.language": "#4FC1FF", "variable.other.constant": "#4FC1FF", "variable.other.property": "#9CDCFE",
    "punctuation": "#D4D4D4", "invalid": "#F44747",
}
BACKGROUND, FOREGROUND, GUTTER, ERROR, WARNING = "#1E1E1E", "#D4D4D4", "#858585", "#F14C4C", "#CCA700"
FONT_SIZE = 11.0
CELL = FONT_SIZE * 0.6021  # the advance of DejaVu Sans Mono, in points per character
LINE = FONT_SIZE * 1.55

SAMPLE = """// Section 3.1 of Mehta & Egerstedt: a planar integrator with two unstable linear laws.
problem planar

const M = 1
const delta = 0.75

system continuous {
  state x = [1, 1]  // x0
  input u[2]
  flow x' = u
}

law k1: u = [[1, 0.1], [0, -1]] * x
law k2: u = [[-1, 0], [-0.2, 2]] ** x

interrupt xi1[j in 1..5]: x[2]^2 < M * delta^j
interrupt xi2[j in 1..5]: x[1]^2 < M * delta^j

modes (k1, xi1[1..5]), (k2, xi3[1..5])

cost {
  terminal: norm(x)
}
learn { horizon: 5 }
"""


def colour(scope: str | None) -> str:
    if scope is None:
        return FOREGROUND
    best = max((p for p in THEME if scope.startswith(p)), key=len, default=None)
    return THEME[best] if best else FOREGROUND


def draw(text: str, out: Path, file: str = "planar.mdl") -> None:
    lines = text.rstrip("\n").split("\n")
    analysed = analysis.analyse(text, str(ROOT / "programs" / file))
    found = analysis.diagnostics(analysed)
    gutter = 5
    width = gutter + max(len(line) for line in lines) + 2
    messages = [(d, f"{'error' if d.severity == 1 else 'warning'}: {d.message}") for d in found]
    height = len(lines) + 2 + len(messages)
    fig = plt.figure(figsize=(width * CELL / 72, height * LINE / 72), dpi=150, facecolor=BACKGROUND)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)
    ax.axis("off")
    style = dict(family="DejaVu Sans Mono", fontsize=FONT_SIZE, va="center", ha="left")
    bad = {d.range.start.line: d for d in found}
    for n in range(len(lines)):
        mark = bad.get(n)
        ax.text(gutter - 1.2, n + 1, str(n + 1), color=GUTTER if mark is None else ERROR, ha="right",
                **{k: v for k, v in style.items() if k != "ha"})
    for tok in textmate.tokenize("\n".join(lines)):
        ax.text(gutter + tok.column, tok.line + 1, tok.text, color=colour(tok.scope), **style)
    for d, _ in messages:
        r = d.range
        x0, x1 = gutter + r.start.character, gutter + max(r.end.character, r.start.character + 1)
        xs = [x0 + k * 0.25 for k in range(int((x1 - x0) / 0.25) + 1)]
        ys = [r.start.line + 1.42 + (0.08 if k % 2 else -0.08) for k in range(len(xs))]
        ax.plot(xs, ys, color=ERROR if d.severity == 1 else WARNING, linewidth=0.9)
        note = f"  {d.message}"
        ax.text(gutter + len(lines[r.start.line]) + 1, r.start.line + 1, note[:70],
                color=ERROR, alpha=0.85, **{**style, "fontsize": FONT_SIZE * 0.85, "style": "italic"})
    # The problems panel, as the editor lists what the server published.
    top = len(lines) + 1
    ax.add_patch(Rectangle((0, top), width, height - top, color="#252526"))
    for k, (d, message) in enumerate(messages):
        where = f"{file}:{d.range.start.line + 1}:{d.range.start.character + 1}"
        ax.text(1, top + 0.9 + k, f"{where}  {message}", color=ERROR if d.severity == 1 else WARNING,
                **{**style, "fontsize": FONT_SIZE * 0.9})
    fig.savefig(out, facecolor=BACKGROUND)
    plt.close(fig)


if __name__ == "__main__":
    target = ROOT / "docs" / "editor.png"
    draw(SAMPLE, target)
    print(f"wrote {target}")
