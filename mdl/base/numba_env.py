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


def num_threads(environ=os.environ) -> int:
    """The number of threads numba takes (``numba.config.NUMBA_NUM_THREADS``), known without
    importing it: NUMBA_NUM_THREADS once ``prepare`` has checked it, else one per core this
    process may run on."""
    if environ.get("NUMBA_NUM_THREADS"):
        return int(environ["NUMBA_NUM_THREADS"])
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # no sched_getaffinity (macOS): numba counts the CPUs
        return os.cpu_count() or 1


DISABLE_JIT = ("NUMBA_DISABLE_JIT is set: mdl's code is compiled all the same (it calls machine code by address, "
               "which plain Python cannot)")


def say_notices(environ=os.environ) -> None:
    """Say, once, what ``prepare`` dropped, and that NUMBA_DISABLE_JIT does not reach mdl's
    code: when compiled code is first set up (base/compiled.py, sim/core/objects.py), by
    which time the command line has set up the ``mdl`` logger."""
    from .caches import say_once

    for notice in NOTICES:
        say_once(notice, "%s", notice)
    if environ.get("NUMBA_DISABLE_JIT", "0").strip() not in ("", "0"):
        say_once("disable-jit", DISABLE_JIT)


__all__ = ["DISABLE_JIT", "MAX_THREADS", "NOTICES", "num_threads", "prepare", "say_notices"]
