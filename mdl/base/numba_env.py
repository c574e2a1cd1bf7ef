"""numba's environment as mdl needs it, set before numba is first imported (mdl/__init__.py).

numba reads its variables once, when it is first imported.  mdl points NUMBA_CACHE_DIR at
``$MDL_CACHE_DIR/numba`` when only MDL_CACHE_DIR is given, and drops the values of numba's
own variables that would stop it there with a traceback: a NUMBA_NUM_THREADS that is not a
whole number from 1 to ``MAX_THREADS`` (numba raises for 0 and -1, and prints a parse
traceback for ``abc``; without the variable it takes one thread per core), and a
NUMBA_DISABLE_JIT that is not a whole number.  What was dropped is in ``NOTICES``, said
once on the ``mdl`` logger when compiled code is first set up (base/compiled.py).
"""

from __future__ import annotations

import os

MAX_THREADS = 1024
NOTICES: list[str] = []


def _whole(value: str, top: int) -> bool:
    text = value.strip()
    return text.isascii() and text.isdigit() and len(text) <= len(str(top)) and 0 <= int(text) <= top


def prepare(environ=os.environ) -> None:
    """Set ``environ`` (the process's) for numba's first import; see the module."""
    if environ.get("MDL_CACHE_DIR") and not environ.get("NUMBA_CACHE_DIR"):
        environ["NUMBA_CACHE_DIR"] = os.path.join(environ["MDL_CACHE_DIR"], "numba")
    threads = environ.get("NUMBA_NUM_THREADS")
    if threads is not None and not (_whole(threads, MAX_THREADS) and int(threads) >= 1):
        del environ["NUMBA_NUM_THREADS"]
        NOTICES.append(f"NUMBA_NUM_THREADS={threads[:40]!r} is not a whole number of threads from 1 to {MAX_THREADS}: "
                       "ignored (one thread per core)")
    jit = environ.get("NUMBA_DISABLE_JIT")
    if jit is not None and not _whole(jit, 1 << 31):
        del environ["NUMBA_DISABLE_JIT"]
        NOTICES.append(f"NUMBA_DISABLE_JIT={jit[:40]!r} is not a whole number: ignored")


__all__ = ["MAX_THREADS", "NOTICES", "prepare"]
