"""numba as mdl uses it: what mdl's C functions are compiled with, and never a traceback because of it.

mdl keeps no code in numba's cache: its compiled code is C functions (``compile_c``) whose
object files it keeps and loads itself (sim/core/objects.py), each with the functions it
calls compiled in.  The functions compiled here (``njit``) are compiled only into those.

numba's own variables are made safe before numba is imported (base/numba_env.py); what was
dropped there is said here, once, and NUMBA_DISABLE_JIT does not reach mdl's code, which
runs only compiled (it calls machine code by address).
"""

from __future__ import annotations

import numba
from llvmlite import ir as llvm_ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from . import caches, numba_env

_once = caches.say_once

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
    """``numba.njit(**options)``, uncached (its code is kept as part of the C functions that
    call it); ``linked``: a function called only from compiled code, whose code is optimized
    and compiled to machine code only as part of its callers'."""

    def decorate(fn):
        if linked and _LINKED is not None:
            return _compiled(lambda: numba.njit(pipeline_class=_LINKED, **options)(fn))
        return _compiled(lambda: numba.njit(**options)(fn))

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


__all__ = ["C_SIGNATURE", "c_array1", "c_array2", "c_array3", "c_float", "compile_c", "njit", "object_code",
           "prefetch"]
