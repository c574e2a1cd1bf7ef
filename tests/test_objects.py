"""The core's object files (mdl/sim/core/objects.py): compiled once, loaded without numba.

A command whose core is kept loads its machine code with llvmlite and never imports
numba; an object file that is damaged, compiled from other sources or kept in a folder
others can write is not loaded, and costs a compile, never a traceback.  The fresh-process
tests use a tiny discrete problem, whose entry point compiles in seconds, in a cache folder
of their own.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mdl.base import caches, descriptors, numba_env
from mdl.base.descriptors import Layout
from mdl.sim.core import arguments, batches, objects

ROOT = Path(__file__).resolve().parent.parent
# A tiny discrete problem: its entry point compiles in seconds.
PROBLEM = """
system discrete { state x = 0 input u next x = x + u }
law up: u = 1
law down: u = -1
interrupt far: abs(x) >= 2
interrupt once: x != 0
modes (up, far), (down, far), (up, once), (down, once)
cost { terminal: (x - 1)^2 }
learn { horizon: 3 }
"""
SCRIPT = """
import logging, sys
logging.basicConfig(level=logging.WARNING, stream=sys.stderr, format="LOG %(message)s")
import mdl
from mdl.sim.core import batches
trace = mdl.load(sys.argv[1]).run("(up, far) (down, once)")
print(trace.cost, batches.entry("run_discrete").source, "numba" in sys.modules)
"""


def _run(folder: Path, cache: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    env.pop("MDL_CACHE_DIR", None)
    return subprocess.run([sys.executable, "-c", SCRIPT, str(folder / "p.mdl")], env=env, capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def kept(tmp_path_factory):
    """A folder with the problem and a cache whose object file the first run wrote."""
    folder = tmp_path_factory.mktemp("objects")
    (folder / "p.mdl").write_text(PROBLEM)
    first = _run(folder, folder / "cache")
    assert first.returncode == 0, first.stderr
    assert "LOG compiling mdl's simulation core for discrete modes" in first.stderr
    cost, source, _ = first.stdout.split()
    assert source == "compiled"
    obj = folder / "cache" / "mdl-core" / "run_discrete.mdlo"
    assert obj.is_file()
    return folder, float(cost), obj.read_bytes()


def _cache_with(folder: Path, tmp_path: Path, data: bytes) -> Path:
    cache = tmp_path / "cache"
    (cache / "mdl-core").mkdir(parents=True)
    (cache / "mdl-core" / "run_discrete.mdlo").write_bytes(data)
    return cache


@pytest.mark.slow  # fresh processes
def test_a_kept_object_file_runs_without_importing_numba(kept, tmp_path):
    folder, cost, data = kept
    out = _run(folder, _cache_with(folder, tmp_path, data))
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [repr(cost), "cache", "False"]
    assert out.stderr == ""


@pytest.mark.slow  # fresh processes
@pytest.mark.parametrize("damage", ["truncated", "garbage", "flipped byte"])
def test_a_damaged_object_file_is_compiled_again(kept, tmp_path, damage):
    folder, cost, data = kept
    bad = {"truncated": data[: len(data) // 2], "garbage": os.urandom(256),
           "flipped byte": data[:-100] + bytes([data[-100] ^ 1]) + data[-99:]}[damage]
    cache = _cache_with(folder, tmp_path, bad)
    out = _run(folder, cache)
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr
    assert out.stdout.split() == [repr(cost), "compiled", "True"]
    assert "was damaged; compiling it again" in out.stderr
    again = _run(folder, cache)  # kept anew
    assert again.stdout.split() == [repr(cost), "cache", "False"] and again.stderr == ""


@pytest.mark.slow  # fresh processes
def test_an_object_file_compiled_from_other_sources_is_compiled_again(kept, tmp_path):
    folder, cost, data = kept
    head = len(objects.MAGIC)
    stale = data[:head] + b"0" * 64 + data[head + 64:]  # another digest of the sources
    out = _run(folder, _cache_with(folder, tmp_path, stale))
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [repr(cost), "compiled", "True"]
    assert "compiling mdl's simulation core" in out.stderr and "damaged" not in out.stderr


@pytest.mark.slow  # fresh processes
@pytest.mark.parametrize("how", ["folder writable by others", "file writable by group", "file of another user"])
def test_an_object_file_others_can_write_is_not_loaded(kept, tmp_path, how):
    # An object file is machine code: one planted where others can write must not run.
    folder, cost, data = kept
    cache = _cache_with(folder, tmp_path, data)
    obj = cache / "mdl-core" / "run_discrete.mdlo"
    if how == "folder writable by others":
        obj.parent.chmod(0o777)
    elif how == "file writable by group":
        obj.chmod(0o664)
        if os.getuid() == 0:
            os.chown(obj, -1, 12345)  # a group that is not root's own private one
        elif caches._group_is_private(obj.stat().st_gid, os.getuid()):
            pytest.skip("the user's own private group may write (the rule)")
    elif os.getuid() != 0:
        pytest.skip("only root can give a file to another user")
    else:
        os.chown(obj, 12345, -1)
    out = _run(folder, cache)
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr
    assert out.stdout.split() == [repr(cost), "compiled", "True"]
    assert "so mdl's compiled code is neither read from it nor kept" in out.stderr
    assert "no folder for compiled" not in out.stderr and out.stderr.count("\n") <= 3, out.stderr


@pytest.mark.slow  # fresh processes
def test_no_folder_that_can_be_written_runs_the_code_uncached(kept, tmp_path):
    # Every place an object file could be kept is under a file: compiled, used, said once
    # (the folder that cannot be made: its code neither read nor kept).
    folder, cost, _ = kept
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(blocker / "cache"), HOME=str(blocker), XDG_CACHE_HOME=str(blocker),
               PYTHONPATH=str(ROOT))
    env.pop("MDL_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(folder / "p.mdl")], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr
    assert out.stdout.split() == [repr(cost), "compiled", "True"]
    said = [line for line in out.stderr.splitlines() if not line.startswith("LOG compil")]
    assert len(said) == 1 and "cannot be read (Not a directory)" in said[0] and "nor kept" in said[0], out.stderr


def test_an_object_file_needs_only_symbols_this_process_has():
    entry = batches.entry("run_affine")  # loaded from its file, or compiled and kept
    assert entry.source in ("cache", "compiled")
    kept = next(f / "run_affine.mdlo" for f in objects.folders() if (f / "run_affine.mdlo").is_file())
    digest, symbol, needs, obj = objects._decode(kept.read_bytes())
    assert digest == batches.CORE.digest() and needs == objects.undefined_symbols(obj)
    assert any(name.startswith("NRT_") for name in needs)  # numba's runtime, loaded without numba
    assert objects._link(obj, symbol, needs) is not None
    # A symbol the process lacks: not loaded (LLVM would abort the process on the call).
    assert objects._link(obj, symbol, needs + ["mdl_no_such_symbol"]) is None
    assert objects.undefined_symbols(b"not an object file") is None


def test_the_descriptor_takes_only_the_arrays_the_core_indexes():
    layout = arguments.EVALUATE
    Y = np.zeros((3, 4))
    d = layout.pack(*range(8), Y, Y, Y, Y)
    assert d.shape == (layout.size,) == (8 + 4 * 3,) and d.dtype == np.int64
    at = layout.offsets["F"]
    assert list(d[:8]) == list(range(8)) and list(d[at:at + 3]) == [Y.ctypes.data, 3, 4]
    with pytest.raises(TypeError, match="C-contiguous 2-D float64"):
        layout.pack(*range(8), Y[:, ::2], Y, Y, Y)
    with pytest.raises(TypeError, match="2-D float64"):
        layout.pack(*range(8), Y.astype(np.float32), Y, Y, Y)
    floats = Layout((("x", descriptors.F64, 0), ("flag", descriptors.BOOL, 0)))
    assert list(floats.pack(-0.5, True)) == [int(np.float64(-0.5).view(np.int64)), 1]


def test_the_threads_are_numbas_count_without_importing_numba(monkeypatch):
    import numba

    for value in ("3", None):
        if value is None:
            monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
            expected = numba.config.NUMBA_DEFAULT_NUM_THREADS
        else:
            monkeypatch.setenv("NUMBA_NUM_THREADS", value)
            expected = 3
        assert numba_env.num_threads() == expected
