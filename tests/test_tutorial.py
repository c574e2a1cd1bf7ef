"""docs/tutorial.ipynb, executed by nbclient on a real Jupyter kernel (ipykernel).

The notebook is committed without outputs (checked here): its outputs are pictures and
timings that would churn in every diff and go stale with any change of a picture; the
test executes it as a reader would and checks what the text says.  Each code cell named in
``STATED`` must show those strings, and the markdown states them too, so the prose and the
results cannot drift apart.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest
from test_display import text_of

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOK = ROOT / "docs" / "tutorial.ipynb"
STATED = {  # code cell id -> what its output shows, as the text before it says
    "load": ["10", "(k1, xi1[1..5]), (k2, xi2[1..5])", "terminal: norm(x)"],
    "learn": ["cost 0.4949895964", "optimal", "(k2, xi2[3]) (k1, xi1[3]) (k2, xi2[1]) (k1, xi1[4]) (k2, xi2[5])"],
    "run": ["0.5649644256"],
    "slider-set": ["cost 1.011032262"],
    "maze": ["cost 4"],
    "error": ["<cell>:7:18: error: '**' is not an operator"],
    "robust": ["[827.941, 0]", "5 switches, all transversal"],
}


def notebook():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    return nb


def shown(cell) -> str:
    """Everything a cell's outputs show, as text."""
    out = []
    for o in cell.outputs:
        if o.output_type == "stream":
            out.append(o.text)
        data = o.get("data", {})
        out.append(data.get("text/plain", ""))
        out.append(text_of(data.get("text/html", "")))
    return "\n".join(out)


def test_the_committed_notebook_has_no_outputs():
    code = [c for c in notebook().cells if c.cell_type == "code"]
    assert len(code) >= 10
    assert all(c.outputs == [] and c.execution_count is None for c in code)


def test_the_markdown_states_what_the_cells_show():
    nb = notebook()
    ids = [c.id for c in nb.cells]
    for cid, wants in STATED.items():
        i = ids.index(cid)
        before = [c.source for c in nb.cells[:i] if c.cell_type == "markdown"][-1]
        for want in wants:
            assert want in before, (cid, want)


@pytest.mark.slow
def test_the_tutorial_runs_on_a_kernel_and_shows_what_it_states():
    from nbclient import NotebookClient

    nb = notebook()
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(ROOT / "docs")}}).execute()
    code = {c.id: c for c in nb.cells if c.cell_type == "code"}
    errors = [(cid, o.get("ename"), o.get("evalue")) for cid, c in code.items() for o in c.outputs
              if o.output_type == "error"]
    assert not errors
    for cid, wants in STATED.items():
        text = shown(code[cid])
        for want in wants:
            assert want in text, (cid, want, text[:500])
    assert "Traceback" not in shown(code["error"])
    for cid in ("learn", "run", "maze", "robust"):  # results with their pictures
        (html,) = [o.data["text/html"] for o in code[cid].outputs if "text/html" in o.get("data", {})]
        assert 'src="data:image/png;base64,' in html, cid
    assert any("image/png" in o.get("data", {}) for o in code["plot"].outputs)  # a Figure is a picture
    widgets = nb.metadata["widgets"]["application/vnd.jupyter.widget-state+json"]["state"].values()
    status = [w["state"]["value"] for w in widgets if w["model_name"] == "HTMLModel"]
    assert any(s.startswith("M = 1.5, delta = 0.75: cost 1.011032262 (learned in ") for s in status)
