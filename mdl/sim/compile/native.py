"""Tapes to machine code with LLVM: the only part of the simulation compiled per model.

Each distinct tape (mdl/sim/compile/tape.py) becomes one function with the C signature
``void f(double *y, double *dy, double *c, double *out)``, which the compiled core
(mdl/sim/core/integrator.py) calls through its address.  The functions of a model are
lowered into one LLVM module and compiled together by llvmlite's MCJIT: a few milliseconds
for a shipped problem (numba takes tens of seconds for a function of that size, which is
why the core is compiled once and a model's code is not numba's).
Compiled code is shared by the text of its module while a model holds it, so a
model whose numbers change (an edited constant, another family member) reuses the code
compiled for its structure; nothing is written to disk.

The lowering adds nothing to the arithmetic of the tape: no fast-math flags (no
reassociation, no fused multiply-add), so a tape computes exactly what its instructions
say, in IEEE double precision.  The signed distance to polygons and the grid lookup are
helpers of the core (core/geometry.py, C functions), called by address.
"""

from __future__ import annotations

import hashlib
import threading
import weakref

import llvmlite.binding as llvm
from llvmlite import ir

from .tape import Code

F64 = ir.DoubleType()
I64 = ir.IntType(64)
I1 = ir.IntType(1)
PTR = F64.as_pointer()
SIGNATURE = ir.FunctionType(ir.VoidType(), [PTR, PTR, PTR, PTR])
# LLVM intrinsics (lowered to the C library's functions, as numba lowers math.*), and the
# C library's functions that have none.
INTRINSIC = {"sin": "llvm.sin", "cos": "llvm.cos", "exp": "llvm.exp", "log": "llvm.log", "sqrt": "llvm.sqrt",
             "fabs": "llvm.fabs", "floor": "llvm.floor", "ceil": "llvm.ceil", "pow": "llvm.pow"}
LIBM = {"tan": 1, "tanh": 1, "atan2": 2}
FCMP = {"<": "<", "<=": "<=", ">": ">", ">=": ">=", "==": "=="}  # ordered; != is unordered
BINARY = {"fadd": "fadd", "fsub": "fsub", "fmul": "fmul", "fdiv": "fdiv", "and": "and_", "or": "or_"}

_LOCK = threading.Lock()
# Module digest -> the machine code compiled from it, while anything holds it: the same
# structure is compiled once however many models, edits or family members share it.
_ENGINES: weakref.WeakValueDictionary[str, Machine] = weakref.WeakValueDictionary()
_INITIALISED = False


class Machine:
    """Compiled functions; their code lives as long as this object (hold it while calling)."""

    def __init__(self, engine, addresses: list[int]):
        self._engine = engine
        self.addresses = addresses


def _target_machine():
    """A new target machine for this CPU: an execution engine takes ownership of its own."""
    global _INITIALISED
    if not _INITIALISED:
        llvm.initialize_native_target()
        llvm.initialize_native_asmprinter()
        _INITIALISED = True
    target = llvm.Target.from_default_triple()
    return target.create_target_machine(cpu=llvm.get_host_cpu_name(),
                                        features=llvm.get_host_cpu_features().flatten(), opt=2)


class _Lowering:
    """One tape as the body of one LLVM function."""

    def __init__(self, module: ir.Module, name: str, helpers: dict[str, int]):
        self.module = module
        self.fn = ir.Function(module, SIGNATURE, name=name)
        self.b = ir.IRBuilder(self.fn.append_basic_block("entry"))
        self.helpers = helpers

    def _load(self, ptr, i: int):
        return self.b.load(self.b.gep(ptr, [ir.Constant(I64, i)], inbounds=True))

    def _math(self, name: str, args):
        if name in INTRINSIC:
            fn = self.module.declare_intrinsic(INTRINSIC[name], [F64])
        else:
            fn = self.module.globals.get(name)
            if fn is None:
                fn = ir.Function(self.module, ir.FunctionType(F64, [F64] * LIBM[name]), name=name)
                # Pure functions of their arguments (errno aside, which nothing reads), so
                # LLVM may share a call repeated within a function, as for its intrinsics.
                fn.attributes.add("nounwind")
                fn.attributes.add("readnone")
        return self.b.call(fn, args)

    def _helper(self, name: str, ret, argtypes, args):
        fnty = ir.FunctionType(ret, argtypes)
        ptr = self.b.inttoptr(ir.Constant(I64, self.helpers[name]), fnty.as_pointer())
        return self.b.call(ptr, args)

    def lower(self, tape: tuple[tuple, ...]) -> None:
        """The body of the function: each instruction by its lowering (``LOWER``)."""
        regs: list = []
        for ins in tape:
            lowering = LOWER.get(ins[0])
            if lowering is None:
                raise ValueError(f"unknown tape instruction {ins[0]!r}")
            regs.append(lowering(self, ins, lambda k, ins=ins: regs[ins[k]]))
        self.b.ret_void()

    # -- the lowerings: (self, the instruction, r(k) = the register its operand k names) -> a value
    def _arg(self, which: int, ins, r):
        return self._load(self.fn.args[which], ins[1])

    def _binary(self, ins, r):
        return getattr(self.b, BINARY[ins[0]])(r(1), r(2))

    def _fcmp(self, ins, r):
        if ins[1] == "!=":  # unordered: NaN != anything holds
            return self.b.fcmp_unordered("!=", r(2), r(3))
        return self.b.fcmp_ordered(FCMP[ins[1]], r(2), r(3))

    def _table_call(self, ins, r):
        """sdist, sdist_rate and grid: a helper of the core called with the table's address."""
        op, nargs = ins[0], len(ins) - 2
        table = self.b.gep(self.fn.args[2], [ir.Constant(I64, ins[-1])], inbounds=True)
        v = self._helper(op, F64, [F64] * nargs + [PTR], [r(k) for k in range(1, nargs + 1)] + [table])
        return self.b.fcmp_ordered("!=", v, ir.Constant(F64, 0.0)) if op == "grid" else v

    def _store(self, ins, r):
        where = self.fn.args[3] if ins[0] == "out" else self.fn.args[1]  # out, or dy
        self.b.store(r(2), self.b.gep(where, [ir.Constant(I64, ins[1])], inbounds=True))


# Every instruction of tape_base.py's set and how it becomes LLVM IR; the function's
# arguments are (y, dy, c, out).
LOWER = {
    "y": lambda lo, ins, r: lo._arg(0, ins, r),
    "dy": lambda lo, ins, r: lo._arg(1, ins, r),
    "c": lambda lo, ins, r: lo._arg(2, ins, r),
    "lit": lambda lo, ins, r: ir.Constant(F64, ins[1]),
    "true": lambda lo, ins, r: ir.Constant(I1, 1),
    "false": lambda lo, ins, r: ir.Constant(I1, 0),
    **{op: _Lowering._binary for op in BINARY},
    "fneg": lambda lo, ins, r: lo.b.fneg(r(1)),
    "not": lambda lo, ins, r: lo.b.not_(r(1)),
    "fn": lambda lo, ins, r: lo._math(ins[1], [r(k) for k in range(2, len(ins))]),
    "fcmp": _Lowering._fcmp,
    "beq": lambda lo, ins, r: lo.b.icmp_unsigned("==", r(1), r(2)),
    "bne": lambda lo, ins, r: lo.b.icmp_unsigned("!=", r(1), r(2)),
    "select": lambda lo, ins, r: lo.b.select(r(1), r(2), r(3)),
    "b2f": lambda lo, ins, r: lo.b.select(r(1), ir.Constant(F64, 1.0), ir.Constant(F64, 0.0)),
    "f2b": lambda lo, ins, r: lo.b.fcmp_unordered("!=", r(1), ir.Constant(F64, 0.0)),
    "sdist": _Lowering._table_call,
    "sdist_rate": _Lowering._table_call,
    "grid": _Lowering._table_call,
    "out": _Lowering._store,
    "outdy": _Lowering._store,
}


class Helpers(dict):
    """The addresses of the obstacle and grid helpers (core/geometry.py), loaded (or
    compiled) when a tape first calls one: most problems have no walls or grids."""

    def __missing__(self, name: str) -> int:
        from ..core import batches

        self[name] = batches.entry(name).address
        return self[name]


def compile_tapes(tapes: list[tuple[tuple, ...]], helpers: dict[str, int]) -> Machine:
    """Machine code for each tape: a ``Machine`` with the function addresses, in order.

    ``helpers`` maps 'sdist', 'sdist_rate' and 'grid' to the addresses of the core's
    helper functions.  Machines are shared by the text of their module while they live.
    """
    module = ir.Module(name="mdl_model")
    module.triple = llvm.get_process_triple()
    for i, tape in enumerate(tapes):
        _Lowering(module, f"f{i}", helpers).lower(tape)
    text = str(module)
    digest = hashlib.sha256(text.encode()).hexdigest()
    with _LOCK:
        machine = _ENGINES.get(digest)
        if machine is None:
            mod = llvm.parse_assembly(text)
            mod.verify()
            # The O2 pipeline: CSE of the repeated loads, instcombine (exact rewrites only:
            # without fast-math flags LLVM changes no result).
            pb = llvm.create_pass_builder(_target_machine(), llvm.create_pipeline_tuning_options(speed_level=2))
            pb.getModulePassManager().run(mod, pb)
            engine = llvm.create_mcjit_compiler(mod, _target_machine())
            engine.finalize_object()
            machine = Machine(engine, [engine.get_function_address(f"f{i}") for i in range(len(tapes))])
            _ENGINES[digest] = machine
    return machine


def unique(codes: list[Code]) -> tuple[list[tuple[tuple, ...]], list[int]]:
    """The distinct tapes among ``codes`` and, per code, the index of its tape."""
    tapes: list[tuple[tuple, ...]] = []
    where: dict[tuple, int] = {}
    index = []
    for code in codes:
        k = where.get(code.tape)
        if k is None:
            k = where[code.tape] = len(tapes)
            tapes.append(code.tape)
        index.append(k)
    return tapes, index


__all__ = ["Helpers", "Machine", "compile_tapes", "unique"]
