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

# --- plant models (test_plant.py, test_nonlinear.py) ----------------------------
# Hand-built A, B, C vs CasADi's algorithmic Jacobian vs control.linearize of the
# NumPy right-hand side (model.md: relative 1e-6). Row-scaled: each row's
# difference over that row's largest entry. linearize's forward differences
# (eps = 1e-8) leave ~C/(3 mu F_z) * eps / v_x ~ 1e-8 from the Fiala |a| a term.
JACOBIAN_RTOL = 1e-6
LINEARIZE_EPS = 1e-8
# NumPy vs CasADi right-hand side at the same point: two transcriptions of the
# same formulas, so only rounding differs. Relative 1e-11 per entry, plus an
# absolute 1e-9 (entry's unit) for entries that cancel: the column rows add
# terms up to ~1e5 rad/s^2, whose rounding is ~1e-11.
RHS_TRANSCRIPTION_RTOL = 1e-11
RHS_TRANSCRIPTION_ATOL = 1e-9
# ZOH vs the continuous response at the sample instants (model.md; brief ~1e-9):
# one expm of a block matrix vs forced_response / quadrature, rounding only.
ZOH_CONTINUOUS_RTOL = 1e-9
# Closed-form steady states vs the DC solution of the column block: one 4x4
# solve, cond <= ~1e6 for the random parameter sets.
STEADY_STATE_RTOL = 1e-10
# model.md's quoted poles: half a unit in the last quoted digit (rad/s).
TORSION_POLE_ATOL = 0.05     # rad/s, vs -22.7 +- 426.1j
VEHICLE_POLE_ATOL = 0.005    # rad/s, vs -8.10 +- 5.78j
EULER_RADIUS_ATOL = 0.005    # -, vs 1.28
# CVODES vs SciPy Radau, both at rtol 1e-8 / atol 1e-10: global errors of a few
# 1e-9 rad in the angles; lateral position to 1e-5 m (1e3 rtol), tau_T (a
# difference of two angles times K_T = 1e3) to 1e-4 N m (1e4 rtol).
INTEGRATOR_Y_ATOL = 1e-5      # m
INTEGRATOR_TAU_ATOL = 1e-4    # N m
# NonlinearStepper blocks vs one CVODES run over the same grid: restarts every
# block add local errors ~rtol |x| each; 1e-5 m over a few seconds.
STEPPER_Y_ATOL = 1e-5         # m
# Order of max |y_nl - y_lin| in the intent amplitude (model.md: 2 +- 0.2).
ORDER_ATOL = 0.2

# --- iterated best response and C/GMRES (test_ibr.py, test_cgmres.py) ----------
# IBR run to convergence vs the exact equilibrium, rad: each best response is a
# Clarabel solve at tol 1e-12, accurate to ~2e-9 rad (the plateau seen in
# ibr_study); 50x margin for the accumulated sweeps.
IBR_VS_EXACT_ATOL = 1e-7
# Fitted IBR contraction (unbounded game) vs the spectral radius of the
# Gauss-Seidel iteration matrix M_AA^-1 M_AH M_HH^-1 M_HA: the fit is over a
# geometric tail, whose subdominant modes bias it by a few 1e-3.
IBR_RATE_RTOL = 2e-2
# One C/GMRES update with exact GMRES (k_max = number of unknowns) on the
# linear (unbounded) residual gives F_k = (1 - zeta dt) F_{k-1} up to GMRES's
# stopping residual and rounding of M U - b (|b| ~ 1e3): relative to the norm
# of the update's right-hand side.
CGMRES_RATE_RTOL = 1e-8
# C/GMRES after its Newton-GMRES initial solve vs the stacked solve (unbounded
# game): Newton stops at |F| <= 1e-12 |b| and cond(M) <= ~30.
CGMRES_UNBOUNDED_RTOL = 1e-8
# C/GMRES's Newton-GMRES barrier solve vs an independent dense Newton on the
# same barrier problem, rad: both stop at |F_bar| ~ 1e-12 |b|; the barrier
# Hessian (up to ~1e6) amplifies that to ~1e-10 near the bounds.
CGMRES_BARRIER_ATOL = 1e-8
# Forward-difference (literal) vs split Jacobian-vector products: the literal
# form loses ~eps |F| / h ~ 1e-16 * 1e3 / 1e-6 = 1e-7 relative per product;
# after Newton and a few continuation updates the solutions agree to ~1e-7 rad.
CGMRES_JVP_ATOL = 1e-6
# The brief's closed-loop acceptance of C/GMRES against the exact solver on the
# linear plant: |delta y_at_obstacle| <= 0.05 m, mean_J_H and mean_J_A within 2 %.
CGMRES_Y_ATOL = 0.05       # m
CGMRES_COST_RTOL = 0.02

# --- convention maps (test_maps.py, test_conventions.py) -------------------------
# A map point against `simulate --json` at the same weights: the same run code;
# points filled in by mirror symmetry are runs at 1 - w, which differs from the
# grid's w by an ulp (see MIRROR_RTOL); relative to max(1, |value|).
MAP_VS_SIMULATE_RTOL = 1e-9
# Extremum comparisons on a map ("smallest at the matched corners"): the two
# matched (or opposite) corners are mirror images, equal to MIRROR_RTOL; a
# relative slack of 1e-9 keeps a rounding tie from deciding the verdict.
MAP_EXTREMUM_RTOL = 1e-9
# conventions.md property 4: in the neutral mode the opposite corners lie
# within 2 % of the map's maximum J_coop (the spec's number).
NEUTRAL_FLAT_FRACTION = 0.02
# Property 6: the role-swap asymmetry comes from the column's compliance, so it
# scales like 1/K_T (measured: x0.10 per decade, 3.4e-2 -> 3.4e-3 -> 3.4e-4 for
# J_coop). Required: at least x1/5 per decade of K_T.
ROLE_SWAP_DECADE_FACTOR = 0.2
# Property 7: assistive vs active-safety maps with roles swapped, relative to
# max J_coop (measured 6e-5 on the default parameters; 15x margin).
DUALITY_RTOL = 1e-3
# Property 8 / Figs 5-7: "follows a path" = |y - path| at the obstacle within
# 0.5 m (m; the clearance margin is 1.7 m, the cases measured are < 0.1 m off).
PATH_FOLLOW_ATOL = 0.5     # m
# "Several times": conflict / agreement ratio of max |tau_T| (measured 5.5).
SEVERAL_TIMES = 3.0

# --- the solver contract (solvers/test_base.py) ----------------------------------
# Nash gap of an approximate solver's answer (``exact = False``: the paper's 5
# IBR sweeps, C/GMRES's barrier) on one bounded update, relative to max(1, |J_i|):
# measured 2e-5 for C/GMRES (its barrier price, ~2 q_i mu per component held at
# a bound, 24 such components) and 4e-14 for IBR on the neutral (0.2, 0.8) update
# of the test; 50x margin. Exact solvers are held to NASH_GAP_RTOL.
APPROX_NASH_GAP_RTOL = 1e-3

# --- road disturbances (conflicts.md form iv; plant/test_*.py, sim/test_steppers.py)
# A disturbance's effect on the right-hand side, rhs(u + d) - rhs(u) vs its
# closed form (tau_V/J2, F_w/m, lever F_w/I_z): one rounding of the sum in each
# row, relative to the largest right-hand-side entry (~1e4 rad/s^2 in omega_S').
DISTURBANCE_RHS_RTOL = 1e-13
# err(a) / err(a/2) of max |y_nl - y_lin| for a 1 s disturbance pulse (fiala
# tyre, zero intents): the a^2 law gives 4; measured 4.04 (torque 0.5 N m) and
# 3.99 (crosswind 500 N). The bounds allow the a^3 term and CVODES's error.
DISTURBANCE_A2_RATIO_LO = 3.0
DISTURBANCE_A2_RATIO_HI = 5.0
# LinearStepper's disturbance matrix W vs a continuous DOP853 integration
# restarted at every plant step (rtol 1e-12): the ZOH is exact, so only the
# reference's integration error remains, relative to max(1, |x|) per state.
DISTURBANCE_ZOH_RTOL = 1e-9

# --- conflicts (test_perception.py, test_conflicts.py) ----------------------------
# A perception's shifted shape sigma(X - x_shift) vs the scenario's shape with its
# ramps moved by hand (sigma on a + x_shift): (X - s) - a and X - (a + s) differ by a
# few ulps of |X| + |s| <= ~600 m (~1e-13 m) and |d sigma / dX| <= pi / (2 * 50 m),
# so ~1e-15; 1e-12 leaves room for the cosine's own rounding.
SHAPE_SHIFT_ATOL = 1e-12
# An agent that plans to the centre line (offset_scale 0, or blind all run) has a
# path term of zero, so its w_R enters only through q = w_R + (1 - w_R), which is 1 up
# to an ulp: runs at different w_R differ by that ulp in one Hessian block (measured:
# bit-identical for the weights tested); relative to max(1, max |x|).
OFFSET_ZERO_RTOL = 1e-12
# An agent's cost recomputed here (its own UpdateData from the spec, X0 from the
# plant's samples) vs the run's batched cost (X0 on the grid v_x sim_dt spu j): the
# positions differ by ulps and the sums are ordered differently; measured 7e-15
# relative over random conflicts; relative to max(1, |J|).
PERCEIVED_COST_RTOL = 1e-10
# Property 5: shared perception vs the scenario with that geometry: sigma((X - s) - a)
# vs sigma(X - (a + s)) and the amplitude per entry of b vs one scalar round
# differently; the closed loop carries ~ulp differences (measured 2.4e-14 relative
# on x, U and J over random modes, weights and geometries).
SHARED_PERCEPTION_RTOL = 1e-10
# A disturbed run re-stepped with an independent ZOH (one expm of the 4-input block
# matrix; the plant splits off F_w's column) with the run's applied intents: 4500 steps
# of a stable plant with the inputs replayed (no feedback), measured 2.4e-14 relative
# to max(1, max |x|).
ZOH_RECONSTRUCTION_RTOL = 1e-10

# --- DAQP, the third exact solver (solvers/test_daqp.py; issue 13 item 5) -------
# DAQP (dual active set) vs the project's BoxQP / ExactSolver (primal active
# set), relative to max(1, |x|): both end on a working set and one dense solve
# of the same reduced system (DAQP through the Cholesky factor of M, BoxQP
# through the cached reduced inverse), so only rounding differs, ~cond(M) eps
# (cond <= 1e4 for the random problems and ~5e3 for the random games: measured
# 2e-13 and 4e-14). 1e-10 is the claim, where Clarabel's interior point
# stops near 1e-8 (QP_VS_CLARABEL_RTOL).
DAQP_VS_EXACT_RTOL = 1e-10
# A whole closed loop with DAQP vs with the exact solver, relative to the run's
# max |U|: per-update agreement DAQP_VS_EXACT_RTOL, and the stable plant
# contracts the differences (measured 4e-14 on the reference runs).
DAQP_CLOSED_LOOP_RTOL = 1e-10

# --- general stability and passivity checks (analysis/test_lti_*.py) ----------
# An index (input-feedforward ν, output-feedback ρ) against its closed form
# (1/(s+1): ν = 0, ρ = 1; (s+2)/(s+1): ν = 1; dt·z/(z-1): ν = dt/2), units of G
# (resp. 1/G): the LMI's optimum is accepted within INDEX_ATOL = 1e-6 of |G| of the
# sweep's exact minimum; measured <= 3e-7 (an optimum reached only as P grows).
GENERAL_INDEX_ATOL = 1e-6
# python-control's index tests (control/tests/passivity_test.py) step 1e-6
# (continuous) and 1e-2 (discrete) past the index: the oracle's own data.
PC_INDEX_STEP_CONTINUOUS = 1e-6
PC_INDEX_STEP_DISCRETE = 1e-2
# A KYP solution re-checked by the test itself in the original coordinates:
# λ_max L(P) over the size of L's terms (2|A||P|, |P||B|, |C|, |D + D'|; discrete
# |A|²|P|, |P|, |A||P||B|, |B|²|P|): the code accepts 1e-7 (kyp.NONSTRICT_RTOL) in
# scaled coordinates; measured <= 4e-10 on generic random port-Hamiltonian systems,
# 4e-8 on degenerate ones (B = C = 0 around a lossless A: any small P is a storage).
KYP_ORIGINAL_RTOL = 1e-7
# A witness's λ_min((G + Gᴴ)/2) against python-control's own evaluation sys(s):
# two solves of the same sI - A, relative to max |G| at the point (measured 1e-16).
WITNESS_RECOMPUTE_RTOL = 1e-10
# The marginal certificate's non-strict decrease re-checked by the test: λ_max of
# A'P + PA (discrete A'PA - P) over |A|²|P| + |P| (P normalised): zero on the
# lossless block up to the block-diagonalisation's rounding (eps·cond(V)²).
MARGINAL_DECREASE_RTOL = 1e-9
# An eigenpair (unstable mode, Jordan chain) re-checked by the test: |Av − λv| and
# |(A − μI)w − v| relative to max(1, |A|₂); LAPACK's eig is backward stable (a few
# n eps; measured <= 1e-15 on the test systems).
EIGENPAIR_RTOL = 1e-12
# "Observable" in the test's own re-check of an unstable-mode witness: |Cv| above this
# × |C|₂ (the code's decision threshold is 1e-8; a clearly observable mode is O(1)).
OBSERVABLE_CHECK_RTOL = 1e-6

# --- the game with nonlinear prediction (game/nl_*.py, solvers/nl_*.py) ----------
# ETD2RK prediction vs CVODES at rtol 1e-12 over the 2 s horizon from scenario
# states, m: measured 1e-6 (mu = 1) .. 4e-6 (mu = 0.3); the linear ZOH model errs
# by 1e-2 .. 4e-2 m on the same cases.
NL_PREDICTION_ATOL = 1e-4
# A fitted log-log order (issue 15: 2 +- 0.2); measured 2.00 on the game's
# amplitude study and 1.96 .. 1.98 for ETD2RK's order in the step.
NL_ORDER_ATOL = 0.2
# Two tight solvers of the same local equilibrium (IBR-IPOPT at a 1e-9 rad step,
# Newton at 1e-10 rad natural residual), rad: IBR's distance to its fixed point is
# <= step rho / (1 - rho) with rho <= 0.8; measured <= 1e-9.
NL_SOLVER_AGREEMENT_ATOL = 1e-6
# Natural residual of a Newton or IBR solution, rad (their stopping tolerances:
# 1e-10 and a 1e-9 step, IBR's residual reaches 3e-8 in the neutral agreement case).
NL_KKT_ATOL = 1e-7
# C/GMRES vs the tight solvers per update, rad: the barrier (mu = 1e-4) sits
# ~mu / lambda inside an active bound and one Newton step per update lags fast
# changes; measured <= 4e-3 on the default cases.
NL_CGMRES_ATOL = 2e-2
# Mirror symmetry of the nonlinear game (x, U, w -> -x, -U, 1 - w): the model is odd
# in (x, u); Newton to 1e-10 rad on both sides.
NL_MIRROR_ATOL = 1e-8
# CasADi's JVP against its own dense Jacobian times v: two AD evaluations of the
# same derivative (rounding, |J| ~ 1e2).
NL_JVP_RTOL = 1e-10
# Central differences of the costs J_i (h = 1e-5 rad) vs the AD residual F: error
# h^2 |J'''| + eps |J| / h ~ 1e-7 relative to max(1, |F|).
NL_FD_RTOL = 1e-5
