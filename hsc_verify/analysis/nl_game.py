"""Analyses of the game with nonlinear prediction (nonlinear_game.md): results, no figures.

- :func:`discretisation_study`: the ETD2RK prediction of
  :mod:`hsc_verify.game.nl_prediction` against CVODES at tight tolerance, from
  the states of the scenario's closed loops with the moves the agents held there.
- :func:`amplitude_study`: the small-amplitude limit. With the path offset
  scaled by a, the linear game's equilibrium and closed loop scale exactly
  with a (bounds inactive), and the nonlinear game's differ from them by the
  model's nonlinearity. Which power of a: the Fiala tyre's first nonlinear
  term, -C^2 / (3 mu F_z) |tan alpha| tan alpha, is of second order in the
  slip (positively homogeneous of degree 2), while the kinematics (sin psi,
  cos psi), the atan2 slips, cos delta and tan alpha - alpha are of third
  order. So with the default Fiala tyre the *absolute* differences of the
  equilibrium moves, max |U_nl - U_lin| (rad), and of the closed-loop lateral
  position, max_t |y_nl - y_lin| (m), shrink like a^2 (relative to the
  signal, divided by a: like a) -- the same quantity and order as model.md's
  open-loop check; with ``plant.tyre = linear`` only the kinematic terms are
  left and the *relative* difference max |U_nl - U_lin| / a shrinks like a^2
  (absolute: a^3). Both games are solved to tight tolerance (the exact box QP;
  semismooth Newton at 1e-13), so nothing of a solver's error enters.
- :func:`solver_study`: C/GMRES against the IBR-IPOPT reference (and Newton)
  at sampled updates and over whole closed loops, with every solver's time
  per update and the time of one IPOPT best response, measured in one process.
- :func:`nl_studies`: amplitude studies and the solver study as one set of
  tasks on the cores (the cross-check's).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Config
from ..game.nl_prediction import NonlinearPrediction, PredictionError, prediction_error
from ..plant.linear import NX
from ..sim import RunResult, Setup, run
from ..solvers import make_solver
from ..solvers.exact import ExactSolver
from ..solvers.nl_newton import NLNewtonSettings, NLNewtonSolver
from ..solvers.recording import RecordingSolver

if TYPE_CHECKING:
    from ..game.nl_game import NonlinearWeightedGame

__all__ = ["AmplitudeRequest", "AmplitudeStudy", "DiscretisationStudy", "SolverStudy",
           "amplitude_study", "discretisation_study", "fit_order", "nl_studies", "share_nl_game",
           "solver_study"]

#: Newton's tolerance in the amplitude study, rad (the differences go down to ~1e-9).
AMPLITUDE_NEWTON_TOL = 1e-13


def fit_order(a: np.ndarray, err: np.ndarray) -> tuple[float, float]:
    """Least-squares slope and intercept of log(err) against log(a) (the fitted order)."""
    a, err = np.asarray(a, float), np.asarray(err, float)
    p = np.polyfit(np.log(a), np.log(err), 1)
    return float(p[0]), float(p[1])


def share_nl_game(setup: Setup, base: Setup) -> Setup:
    """Give ``setup`` the nonlinear game (CasADi functions, IPOPT problems) of ``base``.

    The game depends on the plant, the impedances, the MPC settings and the
    ``nlgame.*`` numerics only, not on the scenario; sharing it saves its
    build (seconds) across setups that differ in the scenario alone.

    Raises
    ------
    ValueError
        When the two models differ in anything the game depends on.
    """
    same = (setup.params == base.params and setup.impedances == base.impedances
            and setup.mpc == base.mpc and setup.cfg.section("nlgame") == base.cfg.section("nlgame"))
    if not same:
        raise ValueError("share_nl_game: the two setups differ in the game's model")
    setup.derived("nl_game", lambda: base.nl_game)
    return setup


def _state(r: RunResult, setup: Setup, j: int) -> tuple[np.ndarray, float]:
    """(lateral state (NX,), X m) at update j of a finished run."""
    k = j * setup.mpc.steps_per_update
    if k == 0:
        return np.zeros(NX), 0.0
    return r.x[k - 1].copy(), float(r.X[k - 1])


# ------------------------------------------------------------------ discretisation
@dataclass
class DiscretisationStudy:
    """The ETD2RK prediction against CVODES on the scenario's trajectories.

    Attributes
    ----------
    cases
        (mode, w_HR, w_AR, mu) of each closed loop the states came from (the
        linear game's exact closed loop on the nonlinear plant at friction mu).
    substeps
        The ETD2RK substeps compared.
    errors
        errors[(case index, substeps)]: the :class:`PredictionError` of every
        sampled update of that case.
    rtol
        CVODES tolerance of the reference.
    tyre_use
        Per case, the largest |F_y| / (mu F_z) of either axle along its closed
        loop (1: a tyre saturates, where the Fiala force has a kink and the
        right-hand side is only Lipschitz, so no scheme keeps its order there).
    """

    cases: list[tuple[str, float, float, float]]
    substeps: tuple[int, ...]
    errors: dict[tuple[int, int], PredictionError]
    rtol: float
    tyre_use: list[float] = field(default_factory=list)

    def order(self, case: int) -> float:
        """log2 of the y error with 1 vs 2 substeps at ``case`` (the order in the step)."""
        return float(np.log2(self.errors[(case, 1)].y_error.max()
                             / self.errors[(case, 2)].y_error.max()))

    def worst(self, substeps: int) -> tuple[float, float]:
        """(max y error of the nonlinear prediction, of the linear one) over all cases, m."""
        es = [e for (_, s), e in self.errors.items() if s == substeps]
        return (float(max(e.y_error.max() for e in es)),
                float(max(e.y_error_linear.max() for e in es)))


def discretisation_study(cfg: Config, cases: Sequence[tuple[str, float, float, float]],
                         every: int = 25, substeps: Sequence[int] = (1, 2),
                         rtol: float = 1e-12) -> DiscretisationStudy:
    """ETD2RK vs CVODES (rtol) from the states of each case's closed loop, every ``every`` updates.

    Parameters
    ----------
    cfg
        The base configuration.
    cases
        (mode, w_HR, w_AR, mu) per closed loop (linear game, nonlinear plant).
    every
        Sample every ``every``-th update.
    substeps
        ETD2RK substeps to compare (1 is the game's default).
    rtol
        CVODES relative tolerance (atol = rtol / 100).
    """
    from ..plant.nonlinear import tyre_states

    errors: dict[tuple[int, int], PredictionError] = {}
    use = []
    for c, (mode, whr, war, mu) in enumerate(cases):
        st = Setup.build(cfg.with_values({"plant.mu": mu, "mpc.prediction": "linear"}), mode)
        r = run(st, whr, war, ExactSolver(), "nonlinear", certify=False)
        use.append(float(tyre_states(st.params, r.x)[:, 4:].max()))
        rows = range(0, len(r.t_update), every)
        x9 = np.array([np.append(*_state(r, st, j)) for j in rows])
        Us = r.U[list(rows)]
        for s in substeps:
            pred = NonlinearPrediction.build(st.plant, st.mpc, s)
            errors[(c, s)] = prediction_error(pred, x9, Us, rtol=rtol, atol=rtol / 100)
    return DiscretisationStudy(list(cases), tuple(substeps), errors, float(rtol), use)


# ---------------------------------------------------------------------- amplitude
@dataclass
class AmplitudeStudy:
    """The nonlinear game against the linear one as the path offset is scaled by a.

    Attributes
    ----------
    mode, w_hr, w_ar, tyre
        The case.
    amplitudes
        (K,) the scale factors a of ``scenario.offset``.
    du
        (K,) max over the sampled updates of |U_nl - U_lin|_inf, rad (both games
        at the same states: those of the linear game's closed loop on the linear
        plant at amplitude a, which scale exactly with a).
    dy
        (K,) max_t |y_nl - y_lin| of the two closed loops on the nonlinear plant
        (nonlinear game by Newton, linear game by the exact QP), m; NaN when not run.
    u_peak
        (K,) max |U_lin| (rad): the bound is inactive while below theta_max.
    n_updates
        Sampled updates per amplitude.
    seconds
        Wall time of the study, s.
    """

    mode: str
    w_hr: float
    w_ar: float
    tyre: str
    amplitudes: np.ndarray
    du: np.ndarray
    dy: np.ndarray
    u_peak: np.ndarray
    n_updates: int
    seconds: float

    def order(self, which: str = "du", relative: bool = False) -> tuple[float, float]:
        """Fitted log-log (order, intercept) of ``du`` or ``dy`` (divided by a if ``relative``)."""
        e = getattr(self, which)
        if relative:
            e = e / self.amplitudes
        return fit_order(self.amplitudes, e)


def amplitude_study(cfg: Config, mode: str, w_hr: float, w_ar: float,
                    amplitudes: Sequence[float], every: int = 25, closed_loop: bool = True,
                    tyre: str | None = None, duration: float | None = None) -> AmplitudeStudy:
    """The a-scaling of the difference between the nonlinear and the linear game.

    Parameters
    ----------
    cfg
        The base configuration (its ``scenario.offset`` is scaled by each a).
    mode, w_hr, w_ar
        The case.
    amplitudes
        Scale factors a (> 0).
    every
        Sample every ``every``-th update of the linear closed loop.
    closed_loop
        Also run both closed loops on the nonlinear plant (``dy``).
    tyre
        ``plant.tyre`` override (None: the configured one).
    duration
        ``scenario.duration`` override, s (None: the configured one).
    """
    t0 = time.perf_counter()
    over: dict[str, Any] = {"mpc.prediction": "nonlinear"}
    if tyre is not None:
        over["plant.tyre"] = tyre
    if duration is not None:
        over["scenario.duration"] = duration
    cfg_nl = cfg.with_values(over)
    A0 = cfg["scenario.offset"]
    base = Setup.build(cfg_nl, mode)
    wg = base.nl_weighted(base.human(w_hr), base.automation(w_ar))
    newton = NLNewtonSolver(NLNewtonSettings(max_iter=50, tol=AMPLITUDE_NEWTON_TOL))
    amps = np.asarray(amplitudes, float)
    du, dy, up = np.zeros(amps.size), np.full(amps.size, np.nan), np.zeros(amps.size)
    n_upd = 0
    for k, a in enumerate(amps):
        ca = cfg_nl.with_values({"scenario.offset": a * A0})
        lin = Setup.build(ca.with_values({"mpc.prediction": "linear"}), mode)
        r = run(lin, w_hr, w_ar, ExactSolver(), "linear", certify=False)
        lwg = lin.weighted(lin.human(w_hr), lin.automation(w_ar))
        rows = list(range(0, len(r.t_update), every))
        n_upd = len(rows)
        newton.reset()
        for j in rows:
            x, X = _state(r, lin, j)
            U_lin = lwg.qp.solve(lwg.rhs(lin.update_data(x, X))).x
            U_nl = newton.solve(wg, lin.nl_update_data(x, X)).U
            du[k] = max(du[k], float(np.max(np.abs(U_nl - U_lin))))
            up[k] = max(up[k], float(np.max(np.abs(U_lin))))
        if closed_loop:
            st = share_nl_game(Setup.build(ca, mode), base)
            r_lin = run(lin, w_hr, w_ar, ExactSolver(), "nonlinear", certify=False)
            r_nl = run(st, w_hr, w_ar, NLNewtonSolver(NLNewtonSettings(50, AMPLITUDE_NEWTON_TOL)),
                       "nonlinear", certify=False)
            dy[k] = float(np.max(np.abs(r_nl.y - r_lin.y)))
    return AmplitudeStudy(mode, float(w_hr), float(w_ar), cfg_nl["plant.tyre"], amps, du, dy,
                          up, n_upd, time.perf_counter() - t0)


# ------------------------------------------------------------------------ solvers
@dataclass
class SolverCase:
    """One case of :func:`solver_study`.

    Attributes
    ----------
    mode, w_hr, w_ar
        The case.
    runs
        Closed loop of each solver (nonlinear plant), by solver name.
    du
        Per sampled update of the C/GMRES run: |U_solver - U_ibr|_inf (rad) by
        solver name (``cgmres``, ``newton``), IBR-IPOPT solved afresh there.
    dJ
        The same for max_i |J_i - J_i^ibr| / max(1, |J_i^ibr|).
    kkt, gap
        Per sampled update: the C/GMRES candidate's natural residual (rad) and
        local Nash gap; ``gap_rel`` the gap / max(1, |J|).
    ibr_sweeps
        Sweeps of the fresh IBR solves (from U = 0).
    br_seconds
        Times of single IPOPT best responses, s: ``first`` (each IBR update's
        first best response in the IBR closed loop, started from the previous
        update's solution), ``warm`` and ``cold`` (the human's best response at
        a sampled update from the C/GMRES run's previous moves: IPOPT's warm
        start with multiplier estimates, as IBR and the certificates call it,
        and IPOPT's cold start).
    reference
        The solver the closed loops are compared with: ``ibr`` when its closed
        loop was run, else ``newton``.
    """

    mode: str
    w_hr: float
    w_ar: float
    runs: dict[str, RunResult] = field(default_factory=dict)
    du: dict[str, np.ndarray] = field(default_factory=dict)
    dJ: dict[str, np.ndarray] = field(default_factory=dict)
    kkt: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gap: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gap_rel: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ibr_sweeps: np.ndarray = field(default_factory=lambda: np.zeros(0))
    br_seconds: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def reference(self) -> str:
        return "ibr" if "ibr" in self.runs else "newton"


@dataclass
class SolverStudy:
    """C/GMRES vs IBR-IPOPT vs Newton on the nonlinear game (see :func:`solver_study`)."""

    cases: list[SolverCase]
    duration: float
    every: int
    seconds: float

    def update_seconds(self, solver: str) -> np.ndarray:
        """Closed-loop solve times of ``solver`` over all cases (first updates left out), s."""
        return np.concatenate([np.zeros(0)] + [c.runs[solver].solve_time[1:]
                                               for c in self.cases if solver in c.runs])

    def br_seconds(self, kind: str = "first") -> np.ndarray:
        """The single-best-response times of ``kind`` over all cases, s."""
        return np.concatenate([np.zeros(0)] + [c.br_seconds.get(kind, np.zeros(0))
                                               for c in self.cases])


def solver_study(cfg: Config, cases: Sequence[tuple[str, float, float]],
                 solvers: Sequence[str] = ("cgmres", "newton", "ibr"), duration: float = 5.0,
                 every: int = 25, plant: str = "nonlinear", backend: str = "sequential",
                 n_jobs: int = -1) -> SolverStudy:
    """C/GMRES against the IBR-IPOPT reference, per update and in closed loop, with timings.

    Parameters
    ----------
    cfg
        The base configuration (``mpc.prediction`` is set to nonlinear).
    cases
        (mode, w_HR, w_AR) of each case.
    solvers
        Closed loops to run (``cgmres`` is needed for the per-update samples;
        ``ibr`` for the first-best-response times).
    duration
        ``scenario.duration`` of the closed loops, s (5 s covers the obstacle
        at X = 90 m at 20 m/s, where clearance is measured).
    every
        Sample every ``every``-th update of the C/GMRES run for the per-update
        comparison (IBR-IPOPT and Newton afresh from U = 0 at its states).
    plant
        The closed loops' plant.
    backend, n_jobs
        The sweep engine's (:func:`hsc_verify.util.parallel.execute`): each case's
        closed loop of each solver is one task (:func:`nl_studies`); ``"loky"`` runs
        them side by side (their timings then share the
        cores: they are reported findings, not checks). The results do not depend
        on it.
    """
    return nl_studies(cfg, (), cases, solvers, duration, every, plant, backend, n_jobs)[1]


@dataclass(frozen=True)
class AmplitudeRequest:
    """The arguments of one :func:`amplitude_study` run as a task of :func:`nl_studies`."""

    mode: str
    w_hr: float
    w_ar: float
    amplitudes: tuple[float, ...]
    every: int = 25
    closed_loop: bool = True
    tyre: str | None = None
    duration: float | None = None


def nl_studies(cfg: Config, amplitude: Sequence[AmplitudeRequest],
               cases: Sequence[tuple[str, float, float]],
               solvers: Sequence[str] = ("cgmres", "newton", "ibr"), duration: float = 5.0,
               every: int = 25, plant: str = "nonlinear", backend: str = "sequential",
               n_jobs: int = -1) -> tuple[list[AmplitudeStudy], SolverStudy]:
    """The amplitude studies and the solver study, as one set of tasks on the cores.

    As :func:`amplitude_study` for each request and :func:`solver_study` for
    the cases (the same parameters), with every amplitude study and every
    (case, solver) closed loop one task, the longest first (IBR, C/GMRES with
    its per-update samples, the amplitude studies with closed loops, Newton,
    the others): no core waits while another runs a section alone. The
    results do not depend on the backend or on the order.

    Returns
    -------
    (amplitude_studies, solver_study)
        The amplitude studies in the order of ``amplitude``.
    """
    import joblib

    from ..util.parallel import execute

    t0 = time.perf_counter()
    cfg_nl = cfg.with_values({"mpc.prediction": "nonlinear", "scenario.duration": duration})
    values, base = dict(cfg_nl.values), dict(cfg.values)
    # each loop is independent of the others, so the results are those of one task per
    # case (and of the amplitude studies run before it)
    heavy = {"ibr": 0, "cgmres": 1, "newton": 3}
    tasks: list[tuple[int, Any]] = [
        (heavy.get(name, 3), joblib.delayed(_tagged)(
            ("solver", i), _indexed_case, i, values, cases[i][0], float(cases[i][1]),
            float(cases[i][2]), (name,), plant, every))
        for name in solvers for i in range(len(cases))]
    tasks += [(2 if req.closed_loop else 4, joblib.delayed(_tagged)(
        ("amplitude", k), _amplitude_task, base, req)) for k, req in enumerate(amplitude)]
    tasks.sort(key=lambda t: t[0])  # stable: the solvers' and cases' order within a rank
    parts: list[dict[str, SolverCase]] = [{} for _ in cases]
    studies: list[AmplitudeStudy | None] = [None] * len(amplitude)
    for (kind, k), res in execute((c for _, c in tasks), backend, n_jobs, None, None,
                                  len(tasks)):
        if kind == "amplitude":
            studies[k] = res
        else:
            part = res[1]
            parts[k].update({name: part for name in part.runs})
    out = [_merged(p, solvers) for p in parts if p]
    return ([st for st in studies if st is not None],
            SolverStudy(out, float(duration), int(every), time.perf_counter() - t0))


def _tagged(tag: Any, fn: Any, *args: Any) -> tuple[Any, Any]:
    """``(tag, fn(*args))``: a task of :func:`nl_studies` that says what it computed."""
    return tag, fn(*args)


def _amplitude_task(cfg_values: dict[str, Any], req: AmplitudeRequest) -> AmplitudeStudy:
    """One :func:`amplitude_study` (a task of :func:`nl_studies`)."""
    from ..config import validate

    return amplitude_study(validate(cfg_values), req.mode, req.w_hr, req.w_ar,
                           list(req.amplitudes), every=req.every,
                           closed_loop=req.closed_loop, tyre=req.tyre,
                           duration=req.duration)


def _merged(parts: dict[str, SolverCase], solvers: Sequence[str]) -> SolverCase:
    """One case from its one-solver tasks: the runs in ``solvers``' order, the samples
    of the C/GMRES task, the best-response times (``first`` of IBR's, ``warm``,
    ``cold`` of the samples), as one task of all solvers fills them."""
    any_part = next(iter(parts.values()))
    case = SolverCase(any_part.mode, any_part.w_hr, any_part.w_ar)
    case.runs = {name: parts[name].runs[name] for name in solvers if name in parts}
    if "ibr" in parts:
        case.br_seconds["first"] = parts["ibr"].br_seconds["first"]
    cg = parts.get("cgmres")
    if cg is not None:
        case.du, case.dJ, case.kkt, case.gap = cg.du, cg.dJ, cg.kkt, cg.gap
        case.gap_rel, case.ibr_sweeps = cg.gap_rel, cg.ibr_sweeps
        case.br_seconds.update(cg.br_seconds)
    return case


def _indexed_case(i: int, cfg_values: dict[str, Any], mode: str, whr: float, war: float,
                  solvers: tuple[str, ...], plant: str, every: int) -> tuple[int, SolverCase]:
    """One case of :func:`solver_study` (the unit of parallel work), with its index."""
    from ..config import validate

    cfg_nl = validate(cfg_values)
    st = Setup.build(cfg_nl, mode)
    wg = st.nl_weighted(st.human(whr), st.automation(war))
    case = SolverCase(mode, whr, war)
    for name in solvers:
        rec = RecordingSolver(make_solver(name, cfg_nl))  # type: ignore[arg-type]
        case.runs[name] = run(st, whr, war, rec, plant, certify=False)
        if name == "ibr":
            case.br_seconds["first"] = np.array(
                [s.first_br_seconds for s in rec.records[1:] if s is not None])
    if "cgmres" in case.runs:
        _sample_updates(st, wg, case, cfg_nl, every)
    return i, case


def _sample_updates(st: Setup, wg: NonlinearWeightedGame, case: SolverCase, cfg: Config,
                    every: int) -> None:
    """Fill the per-update comparisons of ``case`` at its C/GMRES run's states."""
    rc = case.runs["cgmres"]
    ibr, newton = make_solver("ibr", cfg), make_solver("newton", cfg)
    rows = list(range(every, len(rc.t_update), every))
    du = {"cgmres": [], "newton": []}
    dJ = {"cgmres": [], "newton": []}
    kkt, gap, gap_rel, sweeps, warm, cold = [], [], [], [], [], []
    nc = st.mpc.n_control
    for j in rows:
        x, X = _state(rc, st, j)
        d = st.nl_update_data(x, X)
        ibr.reset()
        newton.reset()
        r_ref = ibr.solve(wg, d)
        sweeps.append(r_ref.iterations)
        J_ref = np.array(wg.costs(r_ref.U, d))
        cands = {"cgmres": rc.U[j], "newton": newton.solve(wg, d).U}
        for name, U in cands.items():
            du[name].append(float(np.max(np.abs(U - r_ref.U))))
            J = np.array(wg.costs(U, d))
            dJ[name].append(float(np.max(np.abs(J - J_ref) / np.maximum(1.0, np.abs(J_ref)))))
        cert = wg.certificate(rc.U[j], d)
        kkt.append(cert.kkt_residual)
        gap.append(cert.nash_gap)
        gap_rel.append(cert.nash_gap / max(1.0, *map(abs, cert.costs)))
        # one IPOPT best response from the previous update's moves: warm, then cold
        warm.append(wg.best_response(0, rc.U[j - 1], d).seconds)
        solver = wg.game.best_response_solver(0, warm=False)
        p = np.concatenate([rc.U[j - 1][nc:], d.x0, wg.rbar(d)[:, 0], wg.eps[:1]])
        tm = math.inf if wg.theta_max is None else wg.theta_max
        t = time.perf_counter()
        solver(x0=rc.U[j - 1][:nc], p=p, lbx=-tm, ubx=tm)
        cold.append(time.perf_counter() - t)
    case.du = {k: np.array(v) for k, v in du.items()}
    case.dJ = {k: np.array(v) for k, v in dJ.items()}
    case.kkt, case.gap, case.gap_rel = np.array(kkt), np.array(gap), np.array(gap_rel)
    case.ibr_sweeps = np.array(sweeps, float)
    case.br_seconds["warm"], case.br_seconds["cold"] = np.array(warm), np.array(cold)
