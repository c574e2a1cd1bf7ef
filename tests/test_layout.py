"""The house: one package per stage, imports only downward, rooms of a readable size.

The stages, bottom to top, are the packages of ``LAYERS``; a module may import from its own
package and from the packages below it, never from above, and the modules import each
other without a cycle (imports inside functions count too: a lazy import is still a
dependency).  No module passes 400 lines; a function longer than 80 lines says why in a
``# One function:`` comment just above it.  The layout table of docs/development.md lists every module.
"""

from __future__ import annotations

import ast
import functools
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "mdl"
# Bottom to top.  The top-level modules of mdl/ (the public API) sit between plot and lsp,
# the language server, which the command line starts.
LAYERS = ("base", "lang", "model", "sim", "learn", "analysis", "plot", "", "lsp", "ui")
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 80
GENERATED = {"mdl/sim/core/dop853.py"}  # written by mdl/sim/core/dop853_writer.py


def modules() -> dict[str, Path]:
    """'mdl.sim.core.integrator' -> its path, for every module of the package."""
    out = {}
    for p in sorted(PACKAGE.rglob("*.py")):
        rel = p.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def layer(module: str) -> int:
    if module == "mdl.__main__":
        return LAYERS.index("ui")  # the entry point of the command line
    parts = module.split(".")
    pkg = parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in LAYERS) else ""
    if len(parts) == 2 and parts[1] not in LAYERS:
        pkg = ""  # a top-level module such as mdl.api
    return LAYERS.index(pkg)


def imports_of(module: str, path: Path, known: set[str]) -> set[str]:
    """The mdl modules that ``module`` imports, anywhere in its text."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.name == "__init__.py"
    base = module.split(".") if is_pkg else module.split(".")[:-1]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base[: len(base) - node.level + 1]
                target = ".".join(anchor + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("mdl"):
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                found.add(sub if sub in known else target)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("mdl"):
                    found.add(alias.name)
    return {m for m in found if m in known and m != module}


@functools.cache  # read once for the layout's tests: parsing every module takes most of a second
def graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {m: imports_of(m, p, known) for m, p in mods.items()}


@pytest.mark.slow
def test_imports_go_only_downward():
    upward = []
    for m, deps in graph().items():
        for d in deps:
            if d == "mdl" and layer(m) == LAYERS.index(""):
                continue
            if layer(d) > layer(m):
                upward.append(f"{m} ({LAYERS[layer(m)] or 'api'}) imports {d} ({LAYERS[layer(d)] or 'api'})")
    assert not upward, "upward imports:\n" + "\n".join(sorted(upward))


def test_there_is_no_import_cycle():
    g = graph()
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(g[m]):
            if state.get(d) == 1:
                cycles.append(" -> ".join(stack[stack.index(d):] + [d]))
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


@pytest.mark.parametrize("module", sorted(modules()))
def test_modules_and_functions_are_of_a_readable_size(module):
    path = modules()[module]
    rel = path.relative_to(ROOT).as_posix()
    if rel in GENERATED:
        return
    lines = path.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= MAX_MODULE_LINES, f"{rel} has {len(lines)} lines (split it before {MAX_MODULE_LINES})"
    long = []
    for node in ast.walk(ast.parse("\n".join(lines))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            size = node.end_lineno - node.lineno + 1
            first = min([node.lineno] + [d.lineno for d in node.decorator_list])
            said = any("# One function:" in lines[i] for i in range(max(0, first - 4), first - 1))
            if size > MAX_FUNCTION_LINES and not said:
                long.append(f"{rel}:{node.lineno} {node.name} ({size} lines)")
    assert not long, "functions over 80 lines without a '# One function:' reason:\n" + "\n".join(long)


def test_the_docs_layout_table_lists_every_module():
    text = (ROOT / "docs" / "development.md").read_text(encoding="utf-8")
    listed = set(re.findall(r"mdl/[\w/]+\.py", text))
    have = {p.relative_to(ROOT).as_posix() for p in PACKAGE.rglob("*.py")
            if p.name != "__init__.py" or p.parent == PACKAGE}
    assert have - listed == set(), f"modules missing from docs/development.md's table: {sorted(have - listed)}"
    assert listed - have == set(), ("docs/development.md's table names modules that do not exist: "
                                    f"{sorted(listed - have)}")


@pytest.mark.parametrize("module", sorted(m for m in modules() if m.startswith("mdl.ui")))
def test_the_command_line_uses_only_the_public_api(module):
    # The command line builds on mdl's public API (and on its own layer, the pictures and
    # the shared base: errors, stopping); never on the stages' modules directly. `mdl lsp`
    # starts the language server, the one module above the API it may reach.
    allowed = ("mdl.base.", "mdl.plot.", "mdl.ui.")
    bad = sorted(d for d in graph()[module]
                 if not (d in ("mdl", "mdl.api", "mdl.lsp.server") or d.startswith(allowed)))
    assert not bad, f"{module} imports stage modules: {bad}"
