"""A model compiled for simulation, once per model: model -> numpy closures and tapes -> machine code.

The entry point is ``compiled_system.CompiledSystem(model)``; ``system.mode(m)`` gives a
mode's ``CompiledMode``: its layout of the augmented state, its numpy closures
(closures.py), its tapes (tape.py) compiled to machine code by LLVM (native.py), the exact
flow of an affine mode (affine_flow.py), and the plan of a straight mode
(straight_plan.py).  Nothing here runs a mode: the runners of mdl/sim do.
"""
