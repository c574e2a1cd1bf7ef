"""mdl's compiled code on disk: what an object file's digest covers, and lark's parse tables.

The object files themselves (kept, damaged, stale, untrusted, unwritable) are
tests/test_objects.py's; the trust rule is tests/test_cache_trust.py's.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _mdl_imports(path: Path, module: str) -> set[str]:
    """The mdl modules that the module at ``path`` imports (anywhere in its text)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
            target = ".".join(base + ([node.module] if node.module else []))
            if not (target == "mdl" or target.startswith("mdl.")):
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                found.add(sub if hasattr(importlib.import_module(target), "__path__")
                          and importlib.util.find_spec(sub) is not None else target)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return {m for m in found if m == "mdl" or m.startswith("mdl.")}


@pytest.mark.parametrize("where", ["mdl.sim.core.batches:CORE", "mdl.learn.calls:LEARNING"])
def test_an_object_files_digest_covers_its_code_and_the_modules_it_imports(where):
    # Stale machine code runs when a file compiled into a kept object file is not in its
    # digest: a helper imported by the integrator, a constant of learn/table.py read by
    # Q-learning's loop.  A group's sources must hold every module of its compiled code
    # (the builder, and those that import numba or its compiler) and every mdl module they import
    # (sim/core/objects.py, Group).
    module, name = where.split(":")
    group = getattr(importlib.import_module(module), name)
    sources = {p.resolve() for p in group.files()}
    builder = Path(importlib.util.find_spec(group.builder).origin).resolve()
    assert builder in sources
    package = ROOT / "mdl"
    code = [p for p in sources if p == builder
            or any(k in p.read_text() for k in ("import numba", "from numba", "base.compiled import"))]
    assert len(code) > 1
    missing = {}
    for path in code:
        module_name = "mdl." + ".".join(path.relative_to(package).with_suffix("").parts)
        for imported in _mdl_imports(path, module_name):
            if Path(importlib.util.find_spec(imported).origin).resolve() not in sources:
                missing[module_name] = missing.get(module_name, []) + [imported]
    assert not missing, f"{where}: imported modules not in the digest: {missing}"


def test_the_grammars_parse_tables_are_kept_and_a_damaged_copy_is_rebuilt(tmp_path, monkeypatch):
    from mdl.lang import parser

    monkeypatch.setattr(parser, "_tables_folder", lambda: tmp_path / "tables")  # not the package's own
    tables = Path(parser._tables_file())
    assert tables.parent == tmp_path / "tables"
    parser.lark_parser.cache_clear()
    try:
        assert parser.parse("problem p\n", "a.mdl") is not None and tables.stat().st_size > 1000
        tables.write_bytes(b"not the tables\n\x80\x04junk")  # damaged (a crash while writing it)
        parser.lark_parser.cache_clear()
        assert parser.parse("problem p\n", "a.mdl") is not None  # built again, nothing said
    finally:
        parser.lark_parser.cache_clear()
