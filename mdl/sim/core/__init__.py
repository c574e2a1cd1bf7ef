"""The simulation core: numba code compiled once per installation, serving every model.

The entry point is batches.py (``run_batch``, ``run_recorded``, ``evaluate``): it picks the
integrator's entry point for the mode's kind (affine, nonlinear, discrete; each compiled on
its first use), announces its compile, and runs a batch's rows on the threads of the
process (threads.py).  The entry points are C functions (entries.py) whose arguments are
one vector of integers (arguments.py); their machine code is kept as object files and
loaded without numba (objects.py), so a command that runs a cached core never imports
numba, and batches.py, arguments.py, objects.py, threads.py and constants.py do not.  The compiled
code is integrator.py (one mode from each row: entry rule, steps, events, chi-infinity) with its
parts: events.py, breaks.py, within_step.py, dop853.py, geometry.py, discrete.py (a
discrete mode's row), rows.py (what every row writes), model_calls.py (the calls into a
model's machine code) and constants.py (every number of the core).  Every
.py file here is in the object files' digest: an edit of any of them compiles the core again.
"""
