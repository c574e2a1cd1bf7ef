"""The matrix exponentials of affine modes, kept on disk, so that a run need not import scipy.

An affine mode is stepped by E = e^{Mh} (affine_flow.py), and mdl's outputs are pinned to
the bits of ``scipy.linalg.expm`` (numpy has no matrix exponential, and another one would
round otherwise).  Importing scipy.linalg costs 0.3 s, more than the rest of a cached
``mdl run``; so every exponential computed is kept in one file of the cache, by the bytes
of Mh and scipy's version, and a later run of the same problem (another program of it, an
edited horizon, a start set) reads its exponentials back, the same bits, without scipy.

The file holds the ``KEEP`` most recently computed; it is read whole (a few kilobytes), trusted
as mdl's other caches are (base/caches.py), and written atomically.  A file that is
damaged, or not this format, is ignored and written anew.  Numbers, not code: what is read
is taken as float64 values and nothing else.
"""

from __future__ import annotations

import hashlib
import struct
import threading
from pathlib import Path

import numpy as np

from ...base import caches

MAGIC = b"mdl exponentials 1\n"
FILE = "expm.bin"
KEEP = 256  # entries kept (the most recently used)
_DIGEST = 32
_LOCK = threading.Lock()
_known: dict[bytes, np.ndarray] | None = None  # key -> E, oldest first (the file as last read)
_version: bytes | None = None


def folders() -> list[Path]:
    """Where the file may be (base/caches.py, ``folders``)."""
    return caches.folders("mdl-flows", __file__)


def _scipy_version() -> bytes:
    """scipy's version file, read without importing scipy: its expm gives the bits."""
    global _version
    if _version is None:
        folder = caches.package_folder("scipy")
        path = folder / "version.py" if folder else None
        _version = path.read_bytes() if path and path.is_file() else b"no scipy"
    return _version


def _key(A: np.ndarray) -> bytes:
    h = hashlib.sha256(_scipy_version())
    h.update(struct.pack("<II", *A.shape) + A.tobytes())
    return h.digest()


def _decode(data: bytes) -> dict[bytes, np.ndarray]:
    """The entries of a whole file (its last 32 bytes: the digest of the rest), else none."""
    if not data.startswith(MAGIC) or len(data) < len(MAGIC) + _DIGEST:
        return {}
    body, check = data[:-_DIGEST], data[-_DIGEST:]
    if hashlib.sha256(body).digest() != check:
        return {}
    out, at = {}, len(MAGIC)
    while at < len(body):
        if at + _DIGEST + 8 > len(body):
            return {}
        key = body[at:at + _DIGEST]
        rows, cols = struct.unpack_from("<II", body, at + _DIGEST)
        at += _DIGEST + 8
        size = rows * cols * 8
        if at + size > len(body):
            return {}
        out[key] = np.frombuffer(body, dtype="<f8", count=rows * cols, offset=at).reshape(rows, cols).astype(np.float64)
        at += size
    return out


def _encode(known: dict[bytes, np.ndarray]) -> bytes:
    parts = [MAGIC]
    for key, E in known.items():
        parts += [key, struct.pack("<II", *E.shape), np.ascontiguousarray(E, dtype="<f8").tobytes()]
    body = b"".join(parts)
    return body + hashlib.sha256(body).digest()


def _load() -> dict[bytes, np.ndarray]:
    global _known
    if _known is None:
        _known = {}
        for folder in folders():
            path = folder / FILE
            if path.exists() and not caches.untrusted(folder):
                data = caches.read_file(path, caches.MAX_FILE)
                _known = _decode(data) if data is not None else {}
                break
    return _known


def expm(A: np.ndarray) -> np.ndarray:
    """``scipy.linalg.expm(A)`` for a square float64 matrix, read from the cache when it
    was computed before (by any process), else computed and kept."""
    A = np.ascontiguousarray(A, dtype=np.float64)
    key = _key(A)
    with _LOCK:
        known = _load()
        E = known.pop(key, None)
        if E is not None:
            known[key] = E  # the most recently used, last
            return E.copy()
    import scipy.linalg  # (0.3 s of imports, once a process)

    global _known
    E = np.ascontiguousarray(scipy.linalg.expm(A))
    with _LOCK:
        _known = None  # what other processes kept meanwhile, read again before the write
        known = _load()
        known[key] = E.copy()
        while len(known) > KEEP:
            del known[next(iter(known))]
        folder = caches.writable(folders())
        if folder is not None:
            try:
                caches.write_file(folder / FILE, _encode(known))
            except OSError:
                pass  # not kept: computed again next time
    return E


__all__ = ["KEEP", "expm", "folders"]
