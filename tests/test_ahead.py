"""Learning's compiled code compiled in a second process after an installation (learn/ahead.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import mdl
from mdl.learn import ahead

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"

_AFTER = """
import sys
import mdl
from mdl.learn import ahead, calls
print(ahead.needed())
mdl.load(sys.argv[1]).learn(horizon=2, method="q")
print(sorted(e.source for e in map(calls.LEARNING.entry, calls.LEARNING.loaded())) == ["cache"] * 9,
      "numba" in sys.modules)
"""


@pytest.mark.slow
def test_the_child_keeps_everything_learning_calls_and_starts_no_child_of_its_own(tmp_path):
    # After the child, learning a problem finds all of learning's compiled functions kept:
    # it loads them (and the core, copied in) and imports no numba.  The child starts no
    # child of its own: it would wait for it, and that one for the next (the timeout says so).
    from mdl.sim.core import batches, objects

    env = {k: v for k, v in os.environ.items() if k not in ("MDL_CACHE_DIR", "NUMBA_CACHE_DIR")}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")
    (tmp_path / "numba" / "mdl-core").mkdir(parents=True)
    batches.entry("run_affine")  # the core for planar, kept: copied, not compiled again
    kept = next(f / "run_affine.mdlo" for f in objects.folders() if (f / "run_affine.mdlo").is_file())
    (tmp_path / "numba" / "mdl-core" / "run_affine.mdlo").write_bytes(kept.read_bytes())
    child = subprocess.run([sys.executable, "-m", "mdl.learn.warm"], env=env, capture_output=True, text=True,
                           timeout=600)
    assert child.returncode == 0, child.stderr
    assert "compiling mdl's learning code for the merge, the layers and Q-learning" in child.stderr
    after = subprocess.run([sys.executable, "-c", _AFTER, str(PROGRAMS / "planar.mdl")], env=env,
                           capture_output=True, text=True, timeout=600)
    assert after.returncode == 0, after.stderr
    assert after.stdout.split() == ["False", "True", "False"]


def test_a_learning_whose_code_is_kept_starts_no_child():
    mdl.load(PROGRAMS / "planar.mdl").learn(horizon=1, method="q")  # compiled or loaded: kept now
    assert not ahead.needed() and not ahead.start()
    assert ahead._child is None


def test_waiting_for_the_child_is_said_and_a_finished_child_is_not(monkeypatch, caplog):
    import logging

    class Child:
        def __init__(self, running):
            self.running, self.waited = running, False

        def poll(self):
            return None if self.running else 0

        def wait(self):
            self.waited = True

    with caplog.at_level(logging.WARNING, logger="mdl"):
        for running in (False, True):
            child = Child(running)
            monkeypatch.setattr(ahead, "_child", child)
            ahead.wait()
            assert ahead._child is None and child.waited == running
    messages = [r.getMessage() for r in caplog.records]
    assert len(messages) == 2
    assert messages[0].startswith("compiling mdl's learning code (once per installation")
    assert messages[1].startswith("compiled mdl's learning code in ")
