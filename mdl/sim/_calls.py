"""Calls from the compiled driver into a model's compiled functions, by address.

A model's functions (mdl/sim/native.py) share one C signature,
``void f(double *y, double *dy, double *c, double *out)``; the driver holds their
addresses as integers, so it is compiled once for every model.  ``call`` is the one
place where an address becomes a call.  A model as the driver sees it is the tuple
``md = (addresses, c_field, c_level, c_breaks)``: the addresses of its field, level and
break functions (int64[3]) and the constant vector each of them reads.
"""

from __future__ import annotations

import numba
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

FIELD, LEVEL, BREAKS = 0, 1, 2

jit = numba.njit(error_model="numpy", cache=True, nogil=True)


@intrinsic
def call(typingctx, address, y, dy, c, out):
    """address(y.data, dy.data, c.data, out.data) for 1-D float64 arrays."""
    sig = types.void(address, y, dy, c, out)

    def codegen(context, builder, signature, args):
        ptr = ir.DoubleType().as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [ptr] * 4)
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        data = [cgutils.create_struct_proxy(ty)(context, builder, value=v).data
                for ty, v in zip(signature.args[1:], args[1:])]
        builder.call(fn, data)
        return context.get_dummy_value()

    return sig, codegen


@jit
def field(md, y, out):
    """out = dY/dt at y, the augmented field of the mode."""
    call(md[0][FIELD], y, y, md[1], out)


@jit
def level(md, y, dy, res):
    """(g(y), dg/dy . dy, whether the interrupt holds at y); res is scratch of 3."""
    call(md[0][LEVEL], y, dy, md[2], res)
    return res[0], res[1], res[2] != 0.0


@jit
def breaks(md, y, out):
    """out[i] = 1.0 where condition i of the running cost holds at y, else 0.0."""
    call(md[0][BREAKS], y, y, md[3], out)
