"""Compiled simulation kernels: generated per model, compiled by numba, cached on disk.

For a model whose expressions the code generator supports (everything but grid and
obstacle lookups), one module holds ``field(k, y, dy, out)`` and ``level(k, y, dy)`` for
every mode k, the DOP853 tableau written out as code (``tableau_source``) and the driver
of mdl/_driver.py, which runs whole batches of rows in parallel.  The module is written to
a cache folder keyed by a hash of its text, so numba can cache the machine code and later
runs start at once.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
from pathlib import Path

import numba
import numpy as np

from .codegen import Emitter, Unsupported, check_source
from .flows import _A, _A_EXTRA, _B, _D, _E3, _E5, _STAGES
from ..model.ir import SimSettings
from . import system as _system
from .system import CompiledMode, CompiledSystem

_DRIVER = Path(__file__).with_name("_driver.py")
_LOADED: dict[str, object] = {}
_NOTICED: set[str] = set()  # modules whose cache state was looked at in this process


def cache_dir() -> Path:
    root = os.environ.get("MDL_CACHE_DIR")
    if root:
        return Path(root)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "mdl" / "kernels"


def _with_inputs(em: Emitter, cm: CompiledMode) -> Emitter:
    """Emit the mode's law first, so expressions over the inputs can use its registers."""
    for var, ir in zip(cm.system.model.system.inputs, cm.mode.law.assigns):
        vals = em.emit(ir)
        if len(vals) == 1 and var.size > 1:
            vals = vals * var.size  # a scalar law for a vector input broadcasts
        for i, v in enumerate(vals):
            em.inputs[var.start + i] = [v]
    return em


def _mode_functions(cm: CompiledMode, k: int) -> tuple:
    lay = cm.layout
    model = cm.system.model
    sysm = model.system
    em = _with_inputs(Emitter(clock_cols=lay.clock_cols), cm)
    flows = []
    for var, ir in zip(sysm.states, sysm.flow):
        vals = em.emit(ir)
        flows.extend(vals * var.size if len(vals) == 1 and var.size > 1 else vals)
    body = list(em.lines)
    outs = [f"out[{i}] = {v[0]}" for i, v in enumerate(flows)]
    outs.append(f"out[{lay.n}] = 1.0")
    for j, c in enumerate(lay.integral_clocks):
        coords = sysm.clocks[c].coords
        outs.append(f"out[{lay.n + 1 + j}] = math.sqrt({' + '.join(f'{flows[i][0]} * {flows[i][0]}' for i in coords)})")
    if lay.cost_col is not None:
        if lay.lock_cols:
            # The conditions read their locked branch (simulator._cut_at_breaks): the
            # locked expression's ClockRef i is lock column i.
            saved = em.clock_cols
            em.clock_cols = lay.lock_cols
            (run,) = em.emit(cm.system.running_locked_ir)[:1]
            em.clock_cols = saved
        else:
            (run,) = em.emit(model.cost.running)[:1]
        body = list(em.lines)
        outs.append(f"out[{lay.cost_col}] = {run[0]}")
        outs.extend(f"out[{c}] = 0.0" for c in lay.lock_cols)
    field = [f"def field_{k}(y, dy, out):"] + ["    " + s for s in body + outs]
    # The running cost's conditions as bits, for the step cutting of the driver.
    em3 = _with_inputs(Emitter(clock_cols=lay.clock_cols), cm)
    bits = [f"(1 if {em3.emit(t)[0][0]} else 0) * {1 << i}" for i, t in enumerate(cm.system.running_test_irs)]
    # Derivatives are not needed here; dy is y so the generated text stays uniform.
    breaks = [f"def breaks_{k}(y):", "    dy = y"] + ["    " + s for s in em3.lines] + [f"    return {' + '.join(bits) or '0'}"]
    # The level function re-emits the law so derivatives along dy flow through the inputs.
    em2 = _with_inputs(Emitter(clock_cols=lay.clock_cols), cm)
    m, dm = em2.margin(cm.mode.interrupt.cond)
    (holds,) = em2.emit(cm.mode.interrupt.cond)
    level = [f"def level_{k}(y, dy):"] + ["    " + s for s in em2.lines] + [f"    return {m}, {dm}, bool({holds[0]})"]
    return field, level, breaks, em.data, em2.data, em3.data


def _renumber(line: str, base: int, count: int) -> str:
    """Shift the table names D0..D{count-1} of one function by ``base``."""
    if not count or base == 0:
        return line
    import re

    return re.sub(r"\bD(\d+)\b", lambda m: f"D{int(m.group(1)) + base}", line)


def _combination(coefs: np.ndarray) -> str:
    """sum_q c_q K[q, j] for the nonzero c_q, in the order of q, with exact literals."""
    terms = [f"{float(c)!r} * K[{q}, j]" for q, c in enumerate(coefs) if c != 0.0]
    return " + ".join(terms) or "0.0"


def tableau_source() -> str:
    """DOP853's stages, error estimate and dense output as straight-line code.

    The tableau of mdl/flows.py (scipy's coefficients, exact as float literals) unrolled
    with its zeros skipped: a third of the products of the generic loops are by zero, and
    constants in the code beat loads from arrays (about 10% of a step).  The sums run over q
    in order, as the loops they replace did, so finite results are the same to the last bit.
    """
    deco = '@numba.njit(error_model="numpy", cache=True)'
    ns = _STAGES
    lines = [f"RK_STAGES = {ns}", f"RK_STAGES_EXT = {_A_EXTRA.shape[1]}", f"RK_DENSE = {_D.shape[0] + 3}", ""]
    # The stages: K[0] = field(y) unless first same as last (or a retry) already put it
    # there; K[ns] = field(y1), the next step's first.
    lines += [deco, "def _rk_stages(k, y, h, K, w, out, tmp, have_k0=False):",
              "    if not have_k0:", "        field(k, y, y, K[0])"]
    for st in range(1, ns):
        lines += ["    for j in range(w):", f"        tmp[j] = y[j] + h * ({_combination(_A[st, :st])})",
                  f"    field(k, tmp, tmp, K[{st}])"]
    lines += ["    for j in range(w):", f"        out[j] = y[j] + h * ({_combination(_B)})",
              f"    field(k, out, out, K[{ns}])", ""]
    # The error norm of RungeKuttaFlow._error for one row.
    lines += [deco, "def _rk_error(y, y1, K, h, rtol, atol, w):", "    n5 = 0.0", "    n3 = 0.0",
              "    for j in range(w):", "        sc = atol + max(abs(y[j]), abs(y1[j])) * rtol",
              f"        e5 = ({_combination(_E5)}) / sc", f"        e3 = ({_combination(_E3)}) / sc",
              "        n5 += e5 * e5", "        n3 += e3 * e3", "    denom = n5 + 0.01 * n3",
              "    if denom == 0.0:", "        return 0.0", "    return abs(h) * n5 / math.sqrt(denom * w)", ""]
    # flows.DenseSegment._build for one row: the extra stages into K[ns + 1:], the
    # interpolant's coefficients into Fd (y1: the step's own end, h: its length).
    lines += [deco, "def _dense_build(k, y, y1, h, K, w, Fd, tmp):"]
    for e in range(_A_EXTRA.shape[0]):
        st = ns + 1 + e
        lines += ["    for j in range(w):", f"        tmp[j] = y[j] + h * ({_combination(_A_EXTRA[e, :st])})",
                  f"    field(k, tmp, tmp, K[{st}])"]
    lines += ["    for j in range(w):", "        dlt = y1[j] - y[j]", "        Fd[0, j] = dlt",
              "        Fd[1, j] = h * K[0, j] - dlt", f"        Fd[2, j] = 2 * dlt - h * (K[{ns}, j] + K[0, j])"]
    lines += [f"        Fd[{3 + r}, j] = h * ({_combination(_D[r])})" for r in range(_D.shape[0])]
    return "\n".join(lines) + "\n"


def build_source(system: CompiledSystem) -> str | None:
    """The generated module text, or None when some expression is not supported."""
    parts = ["import math", "import numba", "import numpy as np", "nan = np.nan", "inf = np.inf", ""]
    deco = '@numba.njit(error_model="numpy", cache=True)'
    functions, tables = [], []
    try:
        for k, cm in enumerate(system.modes):
            field, level, breaks, fdata, ldata, bdata = _mode_functions(cm, k)
            # Each function numbers its tables from D0; give them module-unique names.
            for fn, data in ((field, fdata), (level, ldata), (breaks, bdata)):
                base = len(tables)
                tables.extend(data)
                functions.append([_renumber(line, base, len(data)) for line in fn])
    except Unsupported:
        return None
    for i, t in enumerate(tables):
        rows = ",\n    ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in np.atleast_2d(t))
        parts.append(f"D{i} = np.array([\n    {rows},\n])")
    names = {f"{kind}_{k}" for k in range(len(system.modes)) for kind in ("field", "level", "breaks")} | {"bool"}
    for fn in functions:
        check_source("\n".join(fn), names)  # the generated text, before our fixed decorator
        parts.extend([deco] + fn + [""])
    generated = "\n".join(parts)
    count = len(system.modes)
    disp = [deco, "def field(k, y, dy, out):"]
    for k in range(count):
        disp.append(f"    {'if' if k == 0 else 'elif'} k == {k}:\n        field_{k}(y, dy, out)")
    disp += ["", deco, "def level(k, y, dy):"]
    for k in range(count):
        disp.append(f"    {'if' if k == 0 else 'elif'} k == {k}:\n        return level_{k}(y, dy)")
    disp.append("    return np.nan, np.nan, False")
    disp += ["", deco, "def breaks(k, y):"]
    for k in range(count):
        disp.append(f"    {'if' if k == 0 else 'elif'} k == {k}:\n        return breaks_{k}(y)")
    disp.append("    return 0")
    return (generated + "\n" + "\n".join(disp) + "\n\n" + tableau_source() + "\n\n"
            + _DRIVER.read_text(encoding="utf-8"))


def load(system: CompiledSystem):
    """The compiled kernel module of a model (built and cached on first use), or None."""
    src = build_source(system)
    if src is None:
        return None
    digest = hashlib.sha1((src + numba.__version__ + sys.version).encode()).hexdigest()[:20]
    if digest in _LOADED:
        return _LOADED[digest]
    folder = cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"mdl_kernel_{digest}.py"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(src, encoding="utf-8")
        os.replace(tmp, path)
    spec = importlib.util.spec_from_file_location(f"mdl_kernel_{digest}", path)
    module = importlib.util.module_from_spec(spec)
    # numba's disk cache re-imports the module by name when it loads machine code.
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    _LOADED[digest] = module
    return module


def _notice_compile(module) -> None:
    """Tell ``system.compile_notice`` when the driver is not in numba's disk cache yet."""
    if module.__name__ in _NOTICED:
        return
    _NOTICED.add(module.__name__)
    path = Path(module.__file__)
    if _system.compile_notice is None:
        return
    if not any((path.parent / "__pycache__").glob(f"{path.stem}.run_batch-*.nbi")):  # numba's cache index
        _system.compile_notice(f"compiling the kernels of this model (once, 15-35 s; cached in {path.parent})")


def run_compiled(module, cm: CompiledMode, k: int, X0: np.ndarray, sim: SimSettings) -> dict:
    """Run mode k of the kernel module from every row of X0; the result dict of run_mode."""
    _notice_compile(module)
    lay = cm.layout
    B, n = X0.shape
    Y0 = np.zeros((B, lay.width))
    Y0[:, :n] = X0
    if lay.lock_cols:
        from .simulator import _break_bits, _unpack

        with np.errstate(all="ignore"):
            Y0[:, list(lay.lock_cols)] = _unpack(_break_bits(cm, Y0), len(lay.lock_cols))
    affine = cm.affine is not None
    if affine:
        from .simulator import _flow_for

        flow = _flow_for(cm, sim)
        E = np.ascontiguousarray(flow.E)
        MT = np.ascontiguousarray(flow.MT)
        h_aff = flow.h
        eig = flow._eigen
    else:
        E = MT = np.zeros((1, 1))
        h_aff = 0.0
        eig = None
    if eig is None:
        lam, VT, VinvT, xstar = np.zeros(0, complex), np.zeros((0, 0), complex), np.zeros((0, 0), complex), np.zeros(0)
    else:
        lam, VT, VinvT = (np.ascontiguousarray(a, dtype=complex) for a in eig[:3])
        xstar = np.ascontiguousarray(eig[3], dtype=float)
    out_x = np.empty((B, n))
    res = np.zeros((B, 4))
    res[:, 3] = np.nan
    module.run_batch(
        k, affine, Y0, n, lay.width, -1 if lay.cost_col is None else lay.cost_col, len(lay.lock_cols),
        sim.max_step, sim.time_limit, sim.rtol,
        sim.atol, sim.event_tol, sim.divergence, sim.event_tol * 1e3, cm.edge, E, MT, h_aff,
        lam, VT, VinvT, xstar, out_x, res,
    )
    return {"x": out_x, "tau": res[:, 0], "cost": res[:, 1], "cause": res[:, 2].astype(np.int8), "rate": res[:, 3]}
