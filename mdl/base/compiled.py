"""numba as mdl uses it: compiled once and kept on disk, and never a traceback because of it.

numba keeps compiled code in a cache folder (``NUMBA_CACHE_DIR``, next to the package, or
the user's cache).  Three things about that cache must not break a run:

* no folder can be written (a read-only installation, a cache path that is a file): the
  code is compiled and used, just not kept; this is said once on the ``mdl`` logger;
* a cache entry is damaged (truncated, garbage, a disk that filled up): it is found before
  it is loaded, dropped, and the code compiled again and kept anew;
* a cache folder that others can write (base/caches.py, the trust rule): numba's index is a
  pickle, so it is neither read nor written; the code is compiled and used uncached.

numba's own variables are made safe before numba is imported (base/numba_env.py); what was
dropped there is said here, once, and NUMBA_DISABLE_JIT does not reach mdl's code, which
runs only compiled (it calls machine code by address).

numba's cache API is private (``Dispatcher._cache``), so everything here that reads it is
guarded: a numba whose internals differ loses the repair, not the run.
"""

from __future__ import annotations

import hashlib
import logging
import sys
from pathlib import Path

import numba
from llvmlite import ir as llvm_ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from . import caches, numba_env

log = logging.getLogger("mdl")
_DISPATCHERS: list = []  # every function compiled through njit below, for repair_all
_checked = False
_once, _no_cache, _untrusted = caches.say_once, caches.no_cache, caches.untrusted

numba_env.say_notices()


def _compiled(make):
    """``make()`` with numba's compiler on even under NUMBA_DISABLE_JIT (said once)."""
    if not numba.config.DISABLE_JIT:
        return make()
    _once("disable-jit", numba_env.DISABLE_JIT)
    numba.config.DISABLE_JIT = False
    try:
        return make()
    finally:
        numba.config.DISABLE_JIT = True


def _linked_compiler():
    """numba's compiler with a function's code kept in a library that is only linked into its
    callers (see njit's ``linked``); None where numba's internals differ from those this is
    written for (numba 0.68's codegen): then such functions are compiled as any other, which
    costs compile time, not results."""
    try:
        from numba.core.codegen import JITCodeLibrary
        from numba.core.compiler import Compiler
        from numba.core.compiler_lock import require_global_compiler_lock
    except ImportError:
        return None
    if not all(hasattr(JITCodeLibrary, a) for a in ("finalize", "_raise_if_finalized", "codegen")):
        return None

    class LinkedLibrary(JITCodeLibrary):
        """The code of a function compiled only to be linked into its callers: numba's
        finalize without the optimization of the whole linked module and without its
        machine code, which an entry point does once for everything it links (numba would
        do both again for each function along the way: two thirds of the LLVM time of the
        core, bench/bench_core_load.py).  The entry point's optimization gives its code the
        same bits (bench/outputs.py)."""

        def finalize(self):
            require_global_compiler_lock()
            self._raise_if_finalized()
            seen = set()
            for library in self._linking_libraries:
                if library not in seen:
                    self._reload_init.update(library._reload_init)
                    seen.add(library)
                    self._final_module.link_in(library._get_module_for_linking(), preserve=True)
            self._final_module.verify()
            self._finalized = True

        @property
        def codegen(self):
            return _NoEnv(self._codegen)

    class LinkedCompiler(Compiler):
        """numba's compiler, the function's code kept in a LinkedLibrary."""

        def compile_extra(self, func):
            if self.state.library is None:
                self.state.library = LinkedLibrary(self.state.targetctx.codegen(), func.__qualname__)
            return super().compile_extra(func)

    return LinkedCompiler


class _NoEnv:
    """A codegen that does not set a function's environment: a linked library's module is in
    no execution engine (its environment would be written at address 0), and the functions
    compiled so read none (nopython code; the same as when an entry point is loaded from the
    cache, where the environments of what it links are never set either)."""

    def __init__(self, codegen):
        self._codegen = codegen

    def __getattr__(self, name):
        return getattr(self._codegen, name)

    def set_env(self, env_name, env):
        pass


_LINKED = _linked_compiler()


def njit(linked: bool = False, **options):
    """``numba.njit(**options)`` with the disk cache when one can be written and trusted;
    ``linked``: a function called only from compiled code, whose code is optimized and
    compiled to machine code only as part of its callers' (and not cached by itself)."""

    def decorate(fn):
        if linked and _LINKED is not None:
            disp = _compiled(lambda: numba.njit(pipeline_class=_LINKED, **options)(fn))
            _DISPATCHERS.append(disp)
            return disp
        disp = _compiled(lambda: numba.njit(**options)(fn))
        try:
            disp.enable_caching()
        except RuntimeError as err:  # numba: "cannot cache function ...: no locator available"
            _no_cache(err)
        if _untrusted(cache_folder(disp)):
            disp._cache = numba.core.caching.NullCache()  # what a dispatcher has before enable_caching
        _DISPATCHERS.append(disp)
        return disp

    return decorate


def cfunc(signature, **options):
    """``numba.cfunc(signature, cache=True, **options)``, compiled at once; uncached where
    no folder can be written, and compiled again where its cache entry is damaged."""

    def decorate(fn):
        repair_all()  # a cfunc is compiled now, with the functions it calls
        try:
            if _untrusted(numba.core.caching.FunctionCache(fn)._cache_path):  # the folder a cfunc caches in
                return numba.cfunc(signature, **options)(fn)
            return numba.cfunc(signature, cache=True, **options)(fn)
        except RuntimeError as err:
            _no_cache(err)
        except Exception as err:  # noqa: BLE001 - a damaged cache entry: numba unpickles it
            _once(f"damaged:{fn.__name__}", "the cached code of %s was damaged (%s); compiled again", fn.__name__,
                  type(err).__name__)
            drop_cache(lambda: numba.core.caching.FunctionCache(fn))  # what a cfunc caches with
            try:
                return numba.cfunc(signature, cache=True, **options)(fn)
            except Exception:  # noqa: BLE001 - still not loadable: use it uncached
                pass
        return numba.cfunc(signature, **options)(fn)

    return decorate


# What mdl's C functions read their descriptor with (base/descriptors.py): inlined into them.
_UNPACK = njit(linked=True, forceinline=True, error_model="numpy", nogil=True, no_cpython_wrapper=True,
               no_cfunc_wrapper=True)
C_SIGNATURE = types.int64(types.CPointer(types.int64))  # int64 f(int64 *d): every C function of mdl


@intrinsic
def _pointer(typingctx, address, dtype):
    """The integer ``address`` as a pointer to elements of ``dtype`` (a numba number class)."""
    sig = types.CPointer(dtype.dtype)(address, dtype)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


@intrinsic
def _bits_as_float(typingctx, bits):
    """The int64 ``bits`` as the float64 they are the bits of (Layout.pack's scalars)."""
    sig = types.float64(bits)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], llvm_ir.DoubleType())

    return sig, codegen


@_UNPACK
def c_float(d, k):
    return _bits_as_float(d[k])


@_UNPACK
def c_array1(d, k, dtype):
    return numba.carray(_pointer(d[k], dtype), (d[k + 1],))


@_UNPACK
def c_array2(d, k, dtype):
    return numba.carray(_pointer(d[k], dtype), (d[k + 1], d[k + 2]))


@_UNPACK
def c_array3(d, k, dtype):
    return numba.carray(_pointer(d[k], dtype), (d[k + 1], d[k + 2], d[k + 3]))


def compile_c(signature, fn, **options):
    """``numba.cfunc(signature, **options)(fn)``, compiled now and uncached: the caller keeps
    its machine code (``object_code``)."""
    return _compiled(lambda: numba.cfunc(signature, **options)(fn))


def object_code(cfunc) -> bytes | None:
    """The object file of a C function compiled by ``compile_c`` (None where numba's
    internals differ from those this is written for: its library's compiled object)."""
    try:
        return bytes(cfunc._library._get_compiled_object())
    except Exception:  # noqa: BLE001 - numba internals
        return None


@intrinsic
def prefetch(typingctx, arr, i):
    """Ask the CPU for the cache line of element ``i`` (a flat index) of a C-contiguous
    array: a hint, which changes no number. Loops that wait on memory at random places
    (Q-learning's draws, the merge's hash table) ask for the rows of their next turns."""
    sig = types.void(arr, i)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        i8p = llvm_ir.IntType(8).as_pointer()
        i32 = llvm_ir.IntType(32)
        fn = cgutils.get_or_insert_function(builder.module,
                                            llvm_ir.FunctionType(llvm_ir.VoidType(), [i8p, i32, i32, i32]),
                                            "llvm.prefetch.p0")
        # (address, read, the highest locality, data cache)
        builder.call(fn, [builder.bitcast(builder.gep(ary.data, [args[1]]), i8p), llvm_ir.Constant(i32, 0),
                          llvm_ir.Constant(i32, 3), llvm_ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


def drop_cache(make_cache) -> None:
    """Empty the cache index that ``make_cache()`` gives (its entries are then ignored)."""
    try:
        make_cache().flush()  # an empty index, written atomically: the entries are ignored
    except Exception:  # noqa: BLE001 - numba internals changed: nothing to repair with
        pass


def dispatchers() -> list:
    """Every function compiled through ``njit`` so far."""
    return list(_DISPATCHERS)


def drop_stale(sources, functions, stamp) -> bool:
    """Drop the cached code of ``functions`` unless ``stamp`` holds the digest of
    ``sources`` (paths), then write it there; True when cached code was dropped.

    numba keeps a function's machine code valid while the file of that function is
    unchanged, and compiles into a caller the functions it calls from other files: after
    an edit of a callee's file alone, the caller's cache would still run the old code.
    """
    h = hashlib.sha256()
    for path in sources:
        path = Path(path)
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    digest = h.hexdigest()
    stamp = Path(stamp)
    # A regular file of the cache, a few bytes (base/caches.py); else no stamp: cached code
    # (if any) of unknown sources.
    if (caches.read_file(stamp, 4096) or b"").strip() == digest.encode():
        return False
    stale = any(is_cached(d) for d in functions)
    for d in functions:
        drop_cache(lambda: d._cache)
    try:
        caches.write_file(stamp, (digest + "\n").encode())
    except OSError:
        pass  # an unwritable cache keeps nothing anyway
    return stale


class Stamp:
    """The sources of a group of compiled functions, stamped beside their cached code.

    The rule, for every group mdl compiles (the simulation core, Q-learning's loop, the
    merge's hash table): the stamp covers the files of the group's modules and of every mdl
    module they import, since numba compiles into a function what it calls and the
    numbers it reads from other files.  ``modules`` are the group's modules by name (a
    package: every .py file of its folder); their functions compiled through ``njit`` are
    the ones dropped when a source changed.  ``imports`` are the modules they import from
    outside the group; tests/test_cache.py checks each group's list against its imports.
    """

    def __init__(self, name: str, modules, imports=()):
        self.name = name
        self.modules = tuple(modules)
        self.imports = tuple(imports)
        self._done = False

    def sources(self) -> list[Path]:
        """Every file the group's code is compiled from, in order."""
        files = [Path(m.__file__) for m in self.imports]
        for name in self.modules:
            module = sys.modules[name]
            files += Path(module.__file__).parent.glob("*.py") if hasattr(module, "__path__") else [module.__file__]
        return sorted({Path(f).resolve() for f in files})

    def functions(self) -> list:
        """The group's functions compiled through ``njit`` so far."""
        def ours(module) -> bool:
            return isinstance(module, str) and any(module == m or module.startswith(m + ".") for m in self.modules)

        return [d for d in _DISPATCHERS if ours(getattr(getattr(d, "py_func", None), "__module__", None))]

    def drop_stale(self) -> bool:
        """Drop the group's cached code when its sources differ from those it was compiled
        from (``drop_stale``); True when it did.  Once per process."""
        if self._done:
            return False
        self._done = True
        functions = self.functions()
        folder = cache_folder(functions[0]) if functions else None
        if folder is None:
            return False
        return drop_stale(self.sources(), functions, Path(folder) / self.name)


def cache_folder(dispatcher) -> str | None:
    """Where numba keeps a dispatcher's machine code (None: it keeps none)."""
    path = getattr(getattr(dispatcher, "_cache", None), "_cache_path", None)
    return None if path is None else str(path)


def is_cached(dispatcher) -> bool | None:
    """Whether numba's disk cache holds machine code for the dispatcher's current source
    (None: cannot tell, e.g. no cache at all)."""
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:  # noqa: BLE001 - numba internals, or a damaged index (see repair)
        return None


def repair_all() -> int:
    """``repair`` every function compiled through ``njit``, once per process (a call loads
    the cached code of everything it calls); the number repaired."""
    global _checked
    if _checked:
        return 0
    _checked = True
    return sum(repair(d) for d in _DISPATCHERS)


def repair(dispatcher) -> bool:
    """Drop a dispatcher's cache entries when they cannot be read; True when it did.

    Checked before the first call: numba would otherwise raise from inside its loader on
    every run until the files were deleted by hand.
    """
    cache = getattr(dispatcher, "_cache", None)
    cache_file = getattr(cache, "_cache_file", None)
    if cache_file is None or not hasattr(cache_file, "_load_index"):
        return False
    try:
        for data_name in cache_file._load_index().values():
            cache_file._load_data(data_name)
        return False
    except Exception as err:  # noqa: BLE001 - whatever the damage: drop the entries
        _once("damaged", "the cached code of mdl's simulation core was damaged (%s: %s); compiling it again",
              type(err).__name__, err)
        drop_cache(lambda: cache)
        return True


__all__ = ["C_SIGNATURE", "Stamp", "c_array1", "c_array2", "c_array3", "c_float", "cache_folder", "cfunc",
           "compile_c", "dispatchers", "drop_cache", "drop_stale", "is_cached",
           "njit", "object_code", "prefetch", "repair", "repair_all"]
