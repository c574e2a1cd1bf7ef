"""A discrete mode's step on a tape: the row x+ = delta(x, kappa(x)) lands on, and its interrupt.

A discrete mode runs on the compiled core as a continuous one does (core/discrete.py), one
call of machine code a step.  The augmented row is the mode's Layout, ``y = [x, steps,
distance clocks..., cost]``; a step computes, from y, the row it lands on:

* the state: the ``next`` equations at x with the law's input u = kappa(x);
* ``steps`` + 1, and each distance clock (of the interrupt) + the length of the step;
* the running cost so far + the running cost at the state the step lands on, with the input
  of the step (the paper's c(x, u) is defined on delta(x, u)), weighted by gamma^steps of
  the row it lands on under a discount per time (paid when it is incurred);

and whether the interrupt holds at the new row (its state, its clocks, and the law's input
there when the interrupt reads the input).  These are the rules of the numpy stepping that
this replaced, with the same arithmetic: the results are the same bits where the model's
operations are (sums, products, comparisons, grids, walls, the C library's functions);
numpy's matrix products (BLAS) and its own tanh round differently, and a tape computes what
a continuous mode's tape computes.
"""

from __future__ import annotations

from .tape import Code, Emitter, Tape, discounted, state_equations


def _step(tape: Tape, model, law, layout, running_ir) -> dict[int, int]:
    """The row a step lands on: column -> register, for every column of ``layout``."""
    sysm = model.system
    em = Emitter(tape, clock_cols=layout.clock_cols, derivs=False).with_law(sysm.inputs, law)
    nxt = [v for v, _ in state_equations(em, sysm)]
    new: dict[int, int] = {}
    for col, (kind, i) in enumerate(layout.columns):
        if kind == "state":
            new[col] = nxt[i]
        elif kind == "time":  # the steps clock
            new[col] = tape.op("fadd", tape.op("y", col), tape.lit(1.0))
        elif kind == "distance":
            diffs = [tape.op("fsub", nxt[c], tape.op("y", c)) for c in sysm.clocks[i].coords]
            length = tape.op("fn", "sqrt", em._sum([tape.op("fmul", d, d) for d in diffs]))
            new[col] = tape.op("fadd", tape.op("y", col), length)
        elif kind == "cost":
            landed = Emitter(tape, derivs=False)
            landed.y_regs, landed.inputs = dict(enumerate(nxt)), em.inputs
            (run,) = landed.emit(running_ir)[:1]
            # Paid when the step lands: at gamma^(the steps clock after it) per time.
            new[col] = tape.op("fadd", tape.op("y", col), discounted(tape, model, run[0], new[layout.n]))
        else:  # a discrete system locks no branches (no running cost is integrated)
            raise ValueError(f"a discrete mode has no column of kind {kind!r}")
    return new


def next_code(model, law, layout, running_ir) -> Code:
    """The row a step lands on: out[0:w] (a discrete mode's field, for ``evaluate``)."""
    tape = Tape()
    for col, r in _step(tape, model, law, layout, running_ir).items():
        tape.op("out", col, r)
    return tape.finish()


def step_code(model, law, cond, layout, running_ir, uses_input: bool) -> Code:
    """One step in one call: the row it lands on into dy[0:w], and whether the interrupt
    holds there into out[2] (out[0:2], a continuous mode's level function and its rate,
    are 0).  ``uses_input``: the interrupt reads the input, the law's at the new state."""
    tape = Tape()
    new = _step(tape, model, law, layout, running_ir)
    for col, r in new.items():
        tape.op("outdy", col, r)
    em = Emitter(tape, clock_cols=layout.clock_cols, derivs=False)
    em.y_regs = new
    if uses_input:
        em.with_law(model.system.inputs, law)
    (holds,) = em.emit(cond)
    tape.op("out", 0, tape.lit(0.0))
    tape.op("out", 1, tape.lit(0.0))
    tape.op("out", 2, tape.op("b2f", holds[0]))
    return tape.finish()


__all__ = ["next_code", "step_code"]
