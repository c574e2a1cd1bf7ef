"""Simulation: a checked model's modes and programs run, in three jobs.

* ``compile/`` turns a model into what runs: ``CompiledSystem(model)``
  (compile/compiled_system.py) is the entry point, once per model; per mode it holds the
  augmented state's layout, the numpy closures, the tapes and their machine code.
* ``core/`` is the numba code compiled once per installation that runs every continuous
  mode of every model (entry point: core/batches.py).
* The modules here are the runners: ``run_mode.run_mode`` runs one mode from a batch of
  states (the core, or the closed form of run_straight.py for a straight mode);
  ``run_program.simulate`` runs a program from a start state and returns its ``Trace``.
"""
