"""The kept matrix exponentials (mdl/sim/compile/exponentials.py): scipy's bits, read back.

A run of an affine mode reads e^{Mh} from the cache instead of importing scipy.linalg; what
it reads must be what scipy computes, bit for bit, and a damaged or untrusted file must be
passed over, never believed.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from mdl.base import caches
from mdl.sim.compile import exponentials
from mdl.sim.core import batches, objects

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def folder(tmp_path, monkeypatch):
    monkeypatch.setattr(exponentials, "folders", lambda: [tmp_path / "flows"])
    monkeypatch.setattr(exponentials, "_known", None)
    return tmp_path / "flows"


def _matrices(seed: int, count: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.normal(size=(n, n)) * scale for n, scale in zip(rng.integers(1, 8, count), rng.uniform(0.01, 3, count))]


def test_a_kept_exponential_is_scipys_to_the_bit(folder, monkeypatch):
    mats = _matrices(0, 12)
    first = [exponentials.expm(A) for A in mats]
    assert (folder / exponentials.FILE).is_file()
    monkeypatch.setattr(exponentials, "_known", None)  # as a new process: read from the file
    for A, E in zip(mats, first):
        again = exponentials.expm(A)
        assert again.tobytes() == E.tobytes() == np.ascontiguousarray(scipy.linalg.expm(A)).tobytes()


@pytest.mark.parametrize("damage", ["truncated", "flipped byte", "garbage", "empty"])
def test_a_damaged_file_is_passed_over_and_written_anew(folder, monkeypatch, damage):
    A = _matrices(1, 1)[0]
    exponentials.expm(A)
    path = folder / exponentials.FILE
    data = path.read_bytes()
    path.write_bytes({"truncated": data[:-40], "flipped byte": data[:-60] + bytes([data[-60] ^ 4]) + data[-59:],
                      "garbage": os.urandom(len(data)), "empty": b""}[damage])
    monkeypatch.setattr(exponentials, "_known", None)
    assert exponentials._load() == {}
    B = _matrices(2, 1)[0]
    assert exponentials.expm(B).tobytes() == np.ascontiguousarray(scipy.linalg.expm(B)).tobytes()
    monkeypatch.setattr(exponentials, "_known", None)
    assert len(exponentials._load()) == 1  # the new file: whole again


def test_a_file_in_a_folder_others_can_write_is_not_read(folder, monkeypatch):
    A = _matrices(3, 1)[0]
    exponentials.expm(A)
    path = folder / exponentials.FILE
    known = exponentials._decode(path.read_bytes())
    key = next(iter(known))
    path.write_bytes(exponentials._encode({key: np.full(A.shape, 7.0)}))  # planted: wrong numbers
    folder.chmod(0o777)
    monkeypatch.setattr(exponentials, "_known", None)
    monkeypatch.setattr(caches, "_UNTRUSTED", {})  # (a process learns a folder's trust once)
    assert exponentials.expm(A).tobytes() == np.ascontiguousarray(scipy.linalg.expm(A)).tobytes()


def test_the_file_keeps_the_most_recent(folder, monkeypatch):
    monkeypatch.setattr(exponentials, "KEEP", 5)
    mats = _matrices(4, 8)
    for A in mats:
        exponentials.expm(A)
    monkeypatch.setattr(exponentials, "_known", None)
    kept = exponentials._load()
    assert list(kept) == [exponentials._key(np.ascontiguousarray(A)) for A in mats[-5:]]


@pytest.mark.slow  # fresh processes
def test_a_second_run_of_an_affine_mode_imports_no_scipy(tmp_path):
    code = ("import sys, mdl\n"
            "mdl.load(sys.argv[1]).run('(k2, xi2[3])')\n"
            "print('scipy' in sys.modules)\n")
    batches.entry("run_affine")  # kept, if it was not: copied into the new cache, not compiled again
    kept = next(f / "run_affine.mdlo" for f in objects.folders() if (f / "run_affine.mdlo").is_file())
    (tmp_path / "cache" / "mdl-core").mkdir(parents=True)
    (tmp_path / "cache" / "mdl-core" / "run_affine.mdlo").write_bytes(kept.read_bytes())
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(ROOT))
    env.pop("MDL_CACHE_DIR", None)
    runs = [subprocess.run([sys.executable, "-c", code, str(ROOT / "programs" / "planar.mdl")], env=env,
                           capture_output=True, text=True, timeout=600) for _ in range(2)]
    assert all(r.returncode == 0 for r in runs), runs[0].stderr + runs[1].stderr
    assert [r.stdout.split()[-1] for r in runs] == ["True", "False"]
