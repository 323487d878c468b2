"""Every numerical tolerance the test suite uses, with the reason for its size.

Append only: other test modules add their constants below. Absolute tolerances
carry their unit in the comment; relative ones are scaled by ``max(1, |ref|)``
unless stated otherwise.
"""

# --- linear algebra and QPs ---------------------------------------------------
# Active-set BoxQP vs a brute-force enumeration of all 3^n working sets: both
# end in one dense solve of the same reduced system, so only rounding differs
# (condition numbers of the random problems are kept <= 1e4).
QP_ENUM_RTOL = 1e-10
# BoxQP / ExactSolver vs Clarabel run at tol 1e-12: an interior-point solution
# is accurate to about cond(M) * 1e-12; the brief and solvers/exact.py promise 1e-8.
QP_VS_CLARABEL_RTOL = 1e-8
# Unbounded BoxQP (cached inverse) vs np.linalg.solve; cond(M) <= 1e4 so rounding
# differences stay near 1e4 * 1e-16.
QP_UNBOUNDED_RTOL = 1e-11
# Natural residual at a solution returned by BoxQP: a few roundings of M @ x - b
# relative to max(1, |b|_inf).
QP_NATURAL_RESIDUAL_RTOL = 1e-10
# Stationarity of free components and sign of the multipliers at bounds (KKT),
# relative to max(1, |b|_inf): the same rounding as the natural residual.
QP_KKT_RTOL = 1e-10

# --- the horizon game -----------------------------------------------------------
# Condensed prediction Phi x0 + G U vs stepping the ZOH model (brief: 1e-10 m);
# both use matrix powers of the same Ad, 100 steps of rounding at |y| <= ~10 m.
PREDICTION_ATOL = 1e-10
# Independent discretisation (scipy.signal.cont2discrete) vs plant.zoh: two
# different expm evaluations of the same block matrix.
DISCRETISATION_RTOL = 1e-10
# Central finite differences of a quadratic are exact up to rounding
# eps * |J| / h; with h = 0.1 rad and |J| <= 1e5 this is ~1e-10 relative.
FD_GRADIENT_RTOL = 1e-7
# Exact equilibrium vs the stacked linear solve (unbounded game): the same
# system solved two ways; cond(M) of the game reaches ~1e7.
STACKED_RTOL = 1e-8
# Nash gap of an exact equilibrium: game.md's "stated tolerance", the default
# of Certificate.is_nash, relative to max(1, |J_i|).
NASH_GAP_RTOL = 1e-6
# KKT (natural) residual of an exact equilibrium, rad: the active-set solution
# is exact up to rounding of M U - b with |b| up to ~1e4.
KKT_ATOL = 1e-8
# Best response vs Clarabel on the agent's own QP; same reasoning as
# QP_VS_CLARABEL_RTOL.
BEST_RESPONSE_RTOL = 1e-8

# --- closed loop ----------------------------------------------------------------
# Mirror symmetry of a whole run (y -> -y): the mirrored weights 1 - (1 - w)
# differ from w by one ulp and 450 warm-started updates accumulate rounding;
# brief: ~1e-9 relative to the signal's scale.
MIRROR_RTOL = 1e-9
# LinearStepper block products vs repeated single ZOH steps: 10 matrix products
# of rounding on states of order 1.
ZOH_STEPPER_RTOL = 1e-12
# Closed loop with Clarabel vs with the exact active-set solver: per-update
# solutions agree to QP_VS_CLARABEL_RTOL, the plant is stable and contracts them.
CLOSED_LOOP_SOLVER_RTOL = 1e-6
# The reference cases carry their own tolerances (cases.json "tolerance").
