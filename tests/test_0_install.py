"""A fresh install: its first command compiles the simulation core once, and says so.

This file's name sorts first, so that on a machine whose cache is empty (CI's fresh clone)
this test is the suite's first compile of the core, into the cache every later test uses,
as a user's first command is: the compile, a minute on a slow machine, is paid once. Where
the core is cached already, the test compiles it again into a new cache folder.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"


def _core_is_cached() -> bool:
    from mdl.sim.core import batches, objects

    return objects.load("run_affine", batches.CORE) is not None  # planar's modes are affine; not stale code


@pytest.mark.slow
def test_a_fresh_install_announces_its_one_compile_on_a_pipe(tmp_path):
    # Nothing cached: the first command compiles the core and says so on stderr, though
    # stderr is a pipe, not a terminal; the second says nothing.
    env = dict(os.environ)
    if _core_is_cached() or "NUMBA_CACHE_DIR" in env or "MDL_CACHE_DIR" in env:
        env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")  # a new cache folder: nothing in it
    cmd = [sys.executable, "-m", "mdl", "run", str(PROGRAMS / "planar.mdl"), "--modes", "(k2, xi2[3])"]
    first = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    assert "mdl: compiling mdl's simulation core for affine modes (once per installation" in first.stderr
    assert "mdl: compiled the simulation core for affine modes in" in first.stderr
    again = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert again.returncode == 0 and "compiling" not in again.stderr
    assert again.stdout == first.stdout
