"""mdl's compiled code on disk (mdl/base/compiled.py): a damaged or unwritable cache costs
a compile, never a traceback.

numba keeps the machine code of mdl's core in a cache folder.  A module of a few small
functions, compiled the way mdl compiles its core, is run in fresh processes: once to fill
the cache, then with its entries damaged (garbage, truncated, empty) or with no folder that
can be written; every later run must give the right answer and say what happened.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

MODULE = '''
from numba import types
from mdl.base.compiled import cfunc, njit, repair_all

@njit(nogil=True)
def helper(x):
    return 2.0 * x + 1.0

@njit(nogil=True)
def entry(x):
    return helper(x) * 3.0

@cfunc(types.float64(types.float64), error_model="numpy")
def c_entry(x):
    return helper(x) - 1.0
'''
SCRIPT = '''
import logging, sys
logging.basicConfig(level=logging.WARNING, stream=sys.stderr, format="LOG %(message)s")
import cachedmod
from mdl.base.compiled import repair_all
repair_all()
print(cachedmod.entry(2.0), cachedmod.c_entry.ctypes(2.0))
'''


def run(folder: Path, env_extra: dict | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(folder), str(ROOT)]),
               NUMBA_CACHE_DIR=str(folder / "cache"))
    env.update(env_extra or {})
    return subprocess.run([sys.executable, "-c", SCRIPT], cwd=folder, env=env, capture_output=True, text=True,
                          timeout=300)


@pytest.fixture
def module(tmp_path):
    (tmp_path / "cachedmod.py").write_text(MODULE)
    first = run(tmp_path)
    assert first.returncode == 0, first.stderr
    assert first.stdout.split() == ["15.0", "4.0"]
    assert list((tmp_path / "cache").rglob("*.nbc")), "the first run should have filled the cache"
    return tmp_path


@pytest.mark.slow  # fresh processes
@pytest.mark.parametrize("damage", ["garbage index", "truncated data", "empty data", "garbage data"])
def test_a_damaged_cache_entry_is_compiled_again(module, damage):
    cache = module / "cache"
    if damage == "garbage index":
        for f in cache.rglob("*.nbi"):
            f.write_bytes(b"garbage\n")
    else:
        for f in cache.rglob("*.nbc"):
            data = f.read_bytes()
            f.write_bytes({"truncated data": data[: len(data) // 2], "empty data": b"",
                           "garbage data": os.urandom(64)}[damage])
    again = run(module)
    assert again.returncode == 0, again.stderr
    assert again.stdout.split() == ["15.0", "4.0"]
    assert "Traceback" not in again.stderr
    if damage != "garbage index":  # a garbage index is no entry at all: numba simply compiles
        assert "was damaged" in again.stderr
    third = run(module)  # the cache was written anew
    assert third.returncode == 0 and "damaged" not in third.stderr and third.stdout == again.stdout


@pytest.mark.slow  # fresh processes
def test_no_writable_cache_folder_runs_uncached(tmp_path):
    (tmp_path / "cachedmod.py").write_text(MODULE)
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    # Every place numba could keep code is a file: its folder, the module's __pycache__,
    # the user's cache.
    (tmp_path / "__pycache__").write_text("")
    env = {"NUMBA_CACHE_DIR": str(blocker / "numba"), "HOME": str(blocker), "XDG_CACHE_HOME": str(blocker)}
    out = run(tmp_path, env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["15.0", "4.0"]
    assert "no folder for compiled code can be written" in out.stderr and "Traceback" not in out.stderr


CALLEE = '''
from mdl.base.compiled import njit

@njit(nogil=True)
def helper(x):
    return 2.0 * x + 1.0
'''
CALLER = '''
from mdl.base.compiled import Stamp, njit
import calleemod

@njit(nogil=True)
def entry(x):
    return calleemod.helper(x) * 3.0

def fresh(use_stamp):
    if use_stamp:
        Stamp("stamp", [__name__], imports=[calleemod]).drop_stale()
    return entry(2.0)
'''


def _run_caller(folder: Path, use_stamp: bool) -> str:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(folder), str(ROOT)]), NUMBA_CACHE_DIR=str(folder / "cache"))
    done = subprocess.run([sys.executable, "-c", f"import callermod; print(callermod.fresh({use_stamp}))"], cwd=folder,
                          env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


@pytest.mark.slow  # fresh processes
@pytest.mark.parametrize("use_stamp", [True, False])
def test_an_edit_of_a_callees_file_alone_recompiles_its_callers(tmp_path, use_stamp):
    # numba keeps a caller's machine code while the caller's file is unchanged, with its
    # callees compiled in: an edit of the callee's file alone would run the old code.  The
    # core's files are stamped with their digest (base/compiled.py, Stamp) for this.
    (tmp_path / "calleemod.py").write_text(CALLEE)
    (tmp_path / "callermod.py").write_text(CALLER)
    assert _run_caller(tmp_path, use_stamp) == "15.0"
    (tmp_path / "calleemod.py").write_text(CALLEE.replace("2.0 * x + 1.0", "2.0 * x + 2.0"))
    st = (tmp_path / "calleemod.py").stat()
    os.utime(tmp_path / "calleemod.py", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    # With the stamp, the new code; without it, numba's cache gives the old (the hazard).
    assert _run_caller(tmp_path, use_stamp) == ("18.0" if use_stamp else "15.0")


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
