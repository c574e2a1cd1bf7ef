"""The pages of docs/ and the README: their examples run as written, their links lead somewhere.

The Python examples of the "Python API" page (docs/api.md) and of the Gymnasium page
(docs/gym.md) are executed line by line from the repository's top folder; every
``print(...)  # text`` in them must print that text (``...`` at the end: a prefix), so a page
cannot drift from what users see.  Every relative link of the README and the pages names a
file of the repository (and a heading of it, for ``#anchor``), so the README's links work
on GitHub as the site's do (``mkdocs build --strict`` checks the site's own links).
Other pages' text is checked where it is about: the MDL blocks (tests/test_lexer.py), the
layout table (tests/test_layout.py), the ``mdl robust --json`` table (tests/test_robust_cli.py).
"""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]


def example(page: str) -> str:
    """The first ```python block of a page of docs/."""
    return re.search(r"```python\n(.*?)```", (DOCS / page).read_text(encoding="utf-8"), re.S).group(1)


def run_as_it_says(block: str, name: str) -> dict:
    """Run ``block``; each ``print(...)  # text`` must print ``text``. Returns its names."""
    expected = [m.group(1).strip() for line in block.splitlines()
                if (m := re.match(r"\s*print\(.*\)\s+# (.*)$", line))]
    out = io.StringIO()
    scope: dict = {}
    with contextlib.redirect_stdout(out):
        exec(compile(block, name, "exec"), scope)  # our own docs, not an MDL file
    printed = out.getvalue().splitlines()
    assert len(printed) == len(expected) >= 1
    for got, want in zip(printed, expected):
        if want.endswith("..."):
            assert got.startswith(want[:-3]), (got, want)
        else:
            assert got == want, (got, want)
    return scope


@pytest.mark.slow
def test_the_api_example_runs_and_prints_what_it_says(monkeypatch):
    monkeypatch.chdir(ROOT)
    block = example("api.md")
    assert block.count("# ") >= 5
    scope = run_as_it_says(block, "docs/api.md")
    from matplotlib.figure import Figure

    assert isinstance(scope["fig"], Figure)


def test_the_gymnasium_example_runs_and_prints_what_it_says(monkeypatch):
    pytest.importorskip("gymnasium")
    monkeypatch.chdir(ROOT)
    scope = run_as_it_says(example("gym.md"), "docs/gym.md")
    assert scope["obs"].shape == (2,) and not scope["terminated"]


def anchor(heading: str) -> str:
    """A heading's anchor as GitHub makes it (and the site: mkdocs.yml's slugify)."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
    return {anchor(h) for h in re.findall(r"^#+ (.+)$", text, re.M)}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_names_a_file_and_a_heading_of_it(page):
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
    links = re.findall(r"\]\(([^)\s]+)\)", text)
    for link in links:
        if re.match(r"[a-z]+:", link):
            continue
        path, _, tag = link.partition("#")
        target = (page.parent / path).resolve() if path else page
        assert target.is_file() and ROOT in target.parents, f"{page.name}: {link}"
        if tag:
            assert tag in anchors(target), f"{page.name}: {link}"


def test_the_readme_links_every_page():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    linked = set(re.findall(r"\]\(docs/([\w.]+\.md)", readme))
    assert linked == {p.name for p in DOCS.glob("*.md")}


def test_the_docs_name_nothing_outside_the_repository():
    for page in [*PAGES, ROOT / "mkdocs.yml"]:
        text = page.read_text(encoding="utf-8")
        assert "../shared" not in text and "/work/" not in text, page
