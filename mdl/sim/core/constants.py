"""Every number of the simulation core, defined once.

The compiled core (integrator.py and its modules) and the Python side (run_mode.py, the
messages of run_program.py) read these; numba takes module globals as compile-time constants,
so naming them costs nothing in the compiled code.
"""

# Termination causes of one mode, as small integers in batched results; their names are
# run_mode.CAUSES, in this order.
INTERRUPT, NOOP, TIME_LIMIT, DIVERGED, NAN, STEP_LIMIT, SINGULAR, STIFF, DEADLINE = range(9)
MAX_STEPS = 200_000
# Why a trial step cannot be taken: the step fell below the rounding level of t,
# H_FLOOR * max(1, |t|); MAX_TRIES shrinks (0.2^100 reaches any floor).
H_FLOOR = 64 * 2.220446049250313e-16
MAX_TRIES = 100
# Step-size control of DOP853 (Hairer): err^(-1/8) with a safety factor, within bounds.
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0
# Stiffness (Hairer's test in DOP853): |h lambda| above STIFF_HLAMB on STIFF_RUN accepted
# steps in a row means the step is held by stability, not accuracy.  It ends the mode
# only after STIFF_MIN_STEPS steps: a short stiff stretch is integrated (slowly but right).
STIFF_HLAMB, STIFF_RUN, STIFF_MIN_STEPS = 6.1, 15, 2000
BREAK_SAMPLES = 16  # interior samples per step for the conditions of a running cost
BREAK_TOL = 1e-9  # the cut at a jump of the running cost, at least this fine
MAX_STALLS = 4  # cuts in a row within BREAK_TOL of their step's start: the conditions chatter
POLISH_TAYLOR = 1e-7  # polish moves an event state to first order by up to this part of the step
SURFACE_TOL = 1e3  # a state within SURFACE_TOL * event_tol of the surface is on it (entry rule)
PEAK_ITERATIONS = 60  # the bracketed search for a kinked margin's interior peak
LOCATE_ITERATIONS = 200  # the safeguarded Newton search for the event (and the break cuts)
TAYLOR_TERMS = 18  # e^{Ms} for ||M s|| <= 1/2: the remainder is below 0.5^18 / 18! ~ 6e-22
AFFINE_NORM_STEP = 0.5  # affine steps keep ||M|| h <= 1/2
TIME_LIMIT_SLACK = 1e-15  # a mode at T (1 - this) has reached its time limit
# DOP853's stages (the 12 of a step, 16 with the dense output's extra ones) and the rows of
# its dense output: the sizes of the buffers a caller makes (arguments.py; dop853_writer.py
# checks them against the tableau).
RK_STAGES, RK_STAGES_EXT, RK_DENSE = 12, 16, 7
SERIAL_ROWS = 64  # smaller batches run on the calling thread: no threads to wake
# The integer and real parameters of a batch, by position (see run_mode.parameters); a
# discrete mode's (I_DISCRETE 1) has its limit of steps and the cause past it (TIME_LIMIT,
# or STEP_LIMIT where MAX_STEPS cut simulate.time_limit short).
I_N, I_W, I_COST, I_NLOCK, I_AFFINE, I_EDGE, I_DISCRETE, I_STEPS, I_LIMIT_CAUSE = range(9)
BUDGET_STEPS = 1024  # a discrete mode looks at the stop flag (--time-limit, Ctrl-C) every this many steps
R_MAX_STEP, R_T, R_RTOL, R_ATOL, R_EVENT_TOL, R_DIVERGENCE, R_H_AFFINE = range(7)
