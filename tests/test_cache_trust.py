"""The caches' trust rule (mdl/base/caches.py) and numba's own variables (mdl/base/numba_env.py).

lark's parse tables are pickles, and mdl's object files machine code: a payload planted in a
cache that others can write would run.  The parse tables' test plants one that writes a
marker file when it is unpickled, and checks that mdl never loads it (tests/test_objects.py
does the same for object files).  Object files are read and written as regular files of the
cache: a FIFO, a link to /dev/zero, a link out of the cache and a hard link are tried.
numba's variables with values numba fails on give a one-line notice.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from mdl.base import caches, numba_env
from mdl.sim.core import batches, objects

ROOT = Path(__file__).resolve().parent.parent


class _Payload:
    """Unpickled, it creates the file ``marker`` (as any code could run)."""

    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _plant(path: Path, marker: Path) -> None:
    path.write_bytes(pickle.dumps(_Payload(str(marker))))


def test_the_rule(tmp_path):
    folder = tmp_path / "c"
    folder.mkdir(mode=0o755)
    assert caches.folder_problem(folder) is None and caches.folder_problem(tmp_path / "none") is None
    (folder / "f").write_bytes(b"x")
    os.symlink(folder / "f", folder / "link")
    assert "not a regular file" in caches.folder_problem(folder)
    os.unlink(folder / "link")
    os.mkfifo(folder / "fifo")
    assert "not a regular file" in caches.folder_problem(folder)
    os.unlink(folder / "fifo")
    (folder / "f").chmod(0o666)
    assert "writable by group or others" in caches.folder_problem(folder)
    (folder / "f").chmod(0o644)
    folder.chmod(0o775)
    private = caches._group_is_private(folder.stat().st_gid, folder.stat().st_uid)
    assert (caches.folder_problem(folder) is None) == private
    folder.chmod(0o755)
    assert caches.folder_problem(folder) is None


def test_the_parse_tables_are_kept_only_in_a_trusted_folder_of_the_package(tmp_path, monkeypatch):
    from mdl.lang import parser

    marker = tmp_path / "marker"
    monkeypatch.setenv("MDL_CACHE_DIR", str(tmp_path))  # never a place for the tables
    (tmp_path / "lark").mkdir()
    _plant(tmp_path / "lark" / f"mdl-grammar.lark-{parser.lark.__version__}.tables", marker)
    own = tmp_path / "own"
    own.mkdir(mode=0o755)
    monkeypatch.setattr(parser, "_tables_folder", lambda: own)
    assert Path(parser._tables_file()).parent == own
    planted = Path(parser._tables_file())
    _plant(planted, marker)
    planted.chmod(0o666)  # writable by others: the folder is not trusted
    assert parser._tables_file() is False
    parser.lark_parser.cache_clear()
    try:
        assert parser.parse("problem p\n", "a.mdl") is not None
        assert not marker.exists()
        own.chmod(0o777)
        planted.chmod(0o644)
        assert parser._tables_file() is False
    finally:
        own.chmod(0o755)
        parser.lark_parser.cache_clear()


def _loaded(group, name: str) -> list:
    """objects.load of ``name`` in a thread: a FIFO must not hang it."""
    out: list = []
    done = threading.Thread(target=lambda: out.append(objects.load(name, group)), daemon=True)
    done.start()
    done.join(timeout=20)
    assert not done.is_alive(), "the object file was read from a FIFO"
    return out


@pytest.mark.parametrize("kind", ["fifo", "link to /dev/zero", "link out of the cache", "hard link"])
def test_an_object_file_is_a_regular_file_of_the_cache(tmp_path, kind, monkeypatch):
    cache, outside = tmp_path / "cache", tmp_path / "precious.txt"
    cache.mkdir()
    outside.write_text("precious\n")
    path = cache / ("run_discrete" + objects.SUFFIX)
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "link to /dev/zero":
        os.symlink("/dev/zero", path)
    elif kind == "link out of the cache":
        os.symlink(outside, path)
    else:
        os.link(outside, path)
    monkeypatch.setattr(objects, "folders", lambda: [cache])
    group = dataclasses.replace(batches.CORE, _loaded={})
    assert _loaded(group, "run_discrete") == [None]  # not loaded: compiled again
    caches.write_file(path, b"an object file\n")  # as objects.compile_entry keeps one
    assert outside.read_text() == "precious\n"  # never written through
    assert not path.is_symlink() and path.is_file() and path.stat().st_nlink == 1
    assert caches.read_file(path, caches.MAX_FILE) == b"an object file\n"


@pytest.mark.parametrize("value, kept", [("4", True), ("1", True), ("1024", True), ("0", False), ("-1", False),
                                          ("abc", False), ("", False), ("\u00b2", False), ("9" * 5000, False),
                                          ("1025", False)])
def test_numba_num_threads_is_kept_only_when_numba_takes_it(value, kept, monkeypatch):
    monkeypatch.setattr(numba_env, "NOTICES", [])
    env = {"NUMBA_NUM_THREADS": value}
    numba_env.prepare(env)
    assert ("NUMBA_NUM_THREADS" in env) == kept and len(numba_env.NOTICES) == (not kept)
    if not kept:
        assert "\n" not in numba_env.NOTICES[0] and "NUMBA_NUM_THREADS" in numba_env.NOTICES[0]


RUN = [sys.executable, "-m", "mdl", "run", str(ROOT / "programs" / "planar.mdl"), "--modes", "(k2, xi2[3])"]


@pytest.fixture(scope="module")
def plain_run():
    return subprocess.run(RUN, capture_output=True, text=True, timeout=300)


@pytest.mark.slow  # fresh processes
@pytest.mark.parametrize("var, value", [("NUMBA_NUM_THREADS", "0"), ("NUMBA_NUM_THREADS", "-1"),
                                        ("NUMBA_NUM_THREADS", "abc"), ("NUMBA_DISABLE_JIT", "1"),
                                        ("NUMBA_DISABLE_JIT", "yes")])
def test_numbas_variables_give_a_notice_never_a_traceback(var, value, plain_run):
    out = subprocess.run(RUN, env=dict(os.environ, **{var: value}), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout == plain_run.stdout, out.stderr
    assert "Traceback" not in out.stderr
    notices = [line for line in out.stderr.splitlines() if var in line]
    assert len(notices) == 1, out.stderr
