"""Calls from the compiled core into a model's compiled functions, by address.

A model's functions (mdl/sim/native.py) share one C signature,
``void f(double *y, double *dy, double *c, double *out)``; the core holds their
addresses as integers, so it is compiled once for every model.  ``call`` is the one
place where an address becomes a call.  A model as the core sees it is the tuple of eight
integers ``md``: the addresses of its field, level, break and field-and-level functions,
then the addresses of the constant vector each of them reads (the arrays are kept alive by
the compiled mode).  Integers, not arrays: a tuple of arrays passed from function to
function costs reference counting at every call, and these calls are the hot path.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from ...base.compiled import njit

FIELD, LEVEL, BREAKS, FIELD_LEVEL = 0, 1, 2, 3
CONSTANTS = 4  # md[CONSTANTS + i]: the constants of function i

# The core's own functions are called only from compiled code: no wrapper for Python or C
# calls (each is compiled code too, a tenth of the core's compile), and no inlining by
# numba's IR (``inline="always"``), whose cost grows with the inlined code of every level
# (two thirds of the core's compile): the helpers below are inlined by LLVM instead
# (``forceinline``, LLVM's alwaysinline), which gives the same machine code.
_INTERNAL = dict(error_model="numpy", nogil=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
jit = njit(linked=True, forceinline=False, **_INTERNAL)
# For the small functions on the hot path: inlined where they are called, so a call costs
# no argument passing; what is not inlined is called as a function.
inline = njit(linked=True, forceinline=True, **_INTERNAL)


@intrinsic
def call(typingctx, address, y, dy, c, out):
    """address(y.data, dy.data, c, out.data) for 1-D float64 arrays y, dy, out and the
    address c of a float64 vector."""
    sig = types.void(address, y, dy, c, out)

    def codegen(context, builder, signature, args):
        ptr = ir.DoubleType().as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [ptr] * 4)
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        y_, dy_, c_, out_ = args[1:]
        data = [cgutils.create_struct_proxy(ty)(context, builder, value=v).data
                for ty, v in ((signature.args[1], y_), (signature.args[2], dy_), (signature.args[4], out_))]
        builder.call(fn, [data[0], data[1], builder.inttoptr(c_, ptr), data[2]])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def borrowed(typingctx, arr):
    """The array ``arr`` without its reference count (no meminfo, no parent): views and
    calls with it skip the atomic increments and decrements of numba's reference counting,
    which were half the run time of a short affine row.  Only for an array that outlives
    every use of the result (an argument of the function that borrows it)."""
    if not isinstance(arr, types.Array):
        return None
    sig = arr(arr)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, value=args[0])
        ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
        ary.parent = cgutils.get_null_value(ary.parent.type)
        return ary._getvalue()

    return sig, codegen


@intrinsic
def variable(typingctx, x):
    """``x`` as a value of its type, not a compile-time literal: numba compiles a function
    again for every literal argument it is called with (``abandon(..., DEADLINE)``: a
    compile for each cause), and a variable's first value (``k0_valid = False``) is typed
    as that literal while its loop is typed, which compiles its callees twice."""
    sig = types.unliteral(x)(x)

    def codegen(context, builder, signature, args):
        return context.cast(builder, args[0], signature.args[0], signature.return_type)

    return sig, codegen


@inline
def field(md, y, out):
    """out = dY/dt at y, the augmented field of the mode."""
    call(md[FIELD], y, y, md[CONSTANTS + FIELD], out)


@inline
def level(md, y, dy, res):
    """(g(y), dg/dy . dy, whether the interrupt holds at y); res is scratch of 3."""
    call(md[LEVEL], y, dy, md[CONSTANTS + LEVEL], res)
    return res[0], res[1], res[2] != 0.0


@inline
def breaks(md, y, out):
    """out[i] = 1.0 where condition i of the running cost holds at y, else 0.0."""
    call(md[BREAKS], y, y, md[CONSTANTS + BREAKS], out)


@inline
def field_level(md, y, f, res):
    """f = dY/dt at y, and (g(y), L_f g, holds) as ``level`` gives them along f: one call."""
    call(md[FIELD_LEVEL], y, f, md[CONSTANTS + FIELD_LEVEL], res)
    return res[0], res[1], res[2] != 0.0
