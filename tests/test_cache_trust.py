"""The caches' trust rule (mdl/base/caches.py) and numba's own variables (mdl/base/numba_env.py).

numba's cache index and lark's parse tables are pickles: a payload planted in a cache that
others can write would run.  Each test plants one that writes a marker file when it is
unpickled, and checks that mdl never loads it (and, once, that the payload is real: in a
cache the rule trusts, numba does load it).  The stamps of compiled code are read and
written as regular files of the cache: a FIFO, a link to /dev/zero and a link out of the
cache are tried.  numba's variables with values numba fails on give a one-line notice.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from mdl.base import caches, compiled, numba_env

ROOT = Path(__file__).resolve().parent.parent

MODULE = '''
from mdl.base.compiled import njit

@njit(nogil=True)
def entry(x):
    return 2.0 * x + 1.0
'''
SCRIPT = "import cachedmod; print(cachedmod.entry(2.0))"


class _Payload:
    """Unpickled, it creates the file ``marker`` (as any code could run)."""

    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _plant(path: Path, marker: Path) -> None:
    path.write_bytes(pickle.dumps(_Payload(str(marker))))


def _run(folder: Path, cache: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(folder), str(ROOT)]), NUMBA_CACHE_DIR=str(cache))
    return subprocess.run([sys.executable, "-c", SCRIPT], cwd=folder, env=env, capture_output=True, text=True,
                          timeout=300)


@pytest.mark.slow  # fresh processes
@pytest.mark.parametrize("how", ["folder writable by others", "file writable by group", "file of another user",
                                 "trusted (the control)"])
def test_a_payload_planted_in_numbas_cache_runs_only_where_the_rule_trusts_it(tmp_path, how):
    (tmp_path / "cachedmod.py").write_text(MODULE)
    cache = tmp_path / "cache"
    assert _run(tmp_path, cache).stdout.split() == ["5.0"]  # fills the cache
    index = next(cache.rglob("*.nbi"))
    marker = tmp_path / "marker"
    _plant(index, marker)
    if how == "folder writable by others":
        index.parent.chmod(0o777)
    elif how == "file writable by group":
        index.chmod(0o664)
        if os.getuid() == 0:
            os.chown(index, -1, 12345)  # a group that is not root's own private one
        elif caches._group_is_private(index.stat().st_gid, os.getuid()):
            pytest.skip("the user's own private group may write (the rule)")
    elif how == "file of another user":
        if os.getuid() != 0:
            pytest.skip("only root can give a file to another user")
        os.chown(index, 12345, -1)
    out = _run(tmp_path, cache)
    assert out.returncode == 0 and out.stdout.split() == ["5.0"], out.stderr
    assert "Traceback" not in out.stderr
    if how == "trusted (the control)":
        assert marker.exists()  # the payload is real: numba loads an index it may trust
        return
    assert not marker.exists(), "a pickle from an untrusted cache was loaded"
    assert "is neither read from it nor kept there" in out.stderr and out.stderr.count("\n") <= 2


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


def _stamped(stamp: Path, source: Path) -> None:
    """compiled.drop_stale on ``stamp``, in a thread: a FIFO must not hang it."""
    done = threading.Thread(target=compiled.drop_stale, args=([source], [], stamp), daemon=True)
    done.start()
    done.join(timeout=20)
    assert not done.is_alive(), "the stamp was read from a FIFO"


@pytest.mark.parametrize("kind", ["fifo", "link to /dev/zero", "link out of the cache", "hard link"])
def test_a_stamp_is_a_regular_file_of_the_cache(tmp_path, kind):
    cache, outside = tmp_path / "cache", tmp_path / "precious.txt"
    cache.mkdir()
    outside.write_text("precious\n")
    source = tmp_path / "source.py"
    source.write_text("x = 1\n")
    stamp = cache / "mdl-core.sha256"
    if kind == "fifo":
        os.mkfifo(stamp)
    elif kind == "link to /dev/zero":
        os.symlink("/dev/zero", stamp)
    elif kind == "link out of the cache":
        os.symlink(outside, stamp)
    else:
        os.link(outside, stamp)
    _stamped(stamp, source)
    assert outside.read_text() == "precious\n"  # never written through
    assert not stamp.is_symlink() and stamp.is_file() and len(stamp.read_text().strip()) == 64
    assert caches.read_file(stamp, 4096) == stamp.read_bytes()
    _stamped(stamp, source)  # and it is read back: the same digest, nothing dropped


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
