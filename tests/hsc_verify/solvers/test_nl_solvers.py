"""Tests of the nonlinear-game solvers (solvers/nl_ibr.py, nl_newton.py, nl_cgmres.py).

Oracles: each other (IBR with IPOPT best responses to convergence, the
reference, against semismooth Newton and C/GMRES on the same updates), the
solver-independent certificate of :mod:`hsc_verify.game.nl_game`, and the
statuses and refusals the modules document.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from hsc_verify.config import ConfigError, load_config
from hsc_verify.solvers import (
    ACCEPT_DEFAULT,
    ACCEPT_ITERATION_LIMIT,
    SOLVERS,
    AbstractNonlinearNashSolver,
    NLCGMRESSolver,
    NLIBRSolver,
    NLNewtonSolver,
    RecordingSolver,
    SolverError,
    Status,
    make_solver,
    paper_accept,
)
from hsc_verify.solvers.nl_cgmres import NLCGMRESSettings
from hsc_verify.solvers.nl_ibr import NLIBRSettings
from hsc_verify.solvers.nl_newton import NLNewtonSettings
from tests.hsc_verify.game.nl_cases import linear_run, nl_setup, nl_weighted, update_at
from tests.tolerances import (
    NASH_GAP_RTOL,
    NL_CGMRES_ATOL,
    NL_KKT_ATOL,
    NL_SOLVER_AGREEMENT_ATOL,
)

#: The solvers of the nonlinear game by name.
NL_SOLVERS = {e.name: e.cls for e in SOLVERS if e.prediction == "nonlinear"}
#: (w_HR, w_AR, update) of the per-update checks: the default conflict (bounds active).
UPDATES = [(0.2, 0.8, 60), (0.2, 0.8, 150)]


def _data(w_hr: float, w_ar: float, j: int):
    return nl_weighted(w_hr, w_ar), update_at(nl_setup(), linear_run("neutral", w_hr, w_ar), j)


def test_registry_and_make_solver() -> None:
    nl = load_config(sets=["mpc.prediction=nonlinear"])
    assert set(NL_SOLVERS) == {"ibr", "newton", "cgmres"}
    for name, cls in NL_SOLVERS.items():
        s = make_solver(name, nl)
        assert type(s) is cls and isinstance(s, AbstractNonlinearNashSolver) and s.name == name
    with pytest.raises(ConfigError) as ei:
        make_solver("newton", load_config())
    assert "mpc.prediction = nonlinear" in str(ei.value) and "\n" not in str(ei.value)
    with pytest.raises(ConfigError, match="linear game's QP only"):
        make_solver("exact", nl)
    with pytest.raises(ValueError, match="solver = 'simplex'"):
        make_solver("simplex", load_config())
    assert paper_accept("ibr") == ACCEPT_ITERATION_LIMIT
    assert paper_accept("ibr", nl) == ACCEPT_DEFAULT  # IPOPT IBR runs to convergence


@pytest.mark.parametrize(("w_hr", "w_ar", "j"), UPDATES)
def test_the_three_solvers_agree_and_are_certified(w_hr: float, w_ar: float, j: int) -> None:
    wg, d = _data(w_hr, w_ar, j)
    res = {}
    for name, cls in NL_SOLVERS.items():
        s = cls()
        res[name] = s.solve(wg, d, certify=name != "cgmres")
        assert res[name].status is Status.SOLVED, (name, res[name].stats)
    ref = res["ibr"].U
    assert np.abs(res["newton"].U - ref).max() <= NL_SOLVER_AGREEMENT_ATOL
    assert np.abs(res["cgmres"].U - ref).max() <= NL_CGMRES_ATOL
    for name in ("ibr", "newton"):
        c = res[name].stats.certificate
        assert c is not None and c.kkt_residual <= NL_KKT_ATOL, name
        assert c.is_nash(NASH_GAP_RTOL), (name, c)
        assert res[name].stats.certify_time > 0.0
    assert res["cgmres"].stats.certificate is None
    assert res["ibr"].stats.converged and res["ibr"].stats.best_responses >= 2


def test_cgmres_tracks_the_equilibrium_along_a_trajectory() -> None:
    """Warm-started continuation over consecutive updates stays near Newton's equilibrium."""
    s = nl_setup()
    wg = nl_weighted(0.2, 0.8)
    r = linear_run("neutral", 0.2, 0.8)
    cg, nw = NLCGMRESSolver(), NLNewtonSolver()
    worst = 0.0
    for j in range(100, 115):
        d = update_at(s, r, j)
        rc = cg.solve(wg, d)
        assert rc.status is Status.SOLVED and rc.stats.newton == (j == 100)
        if j > 100:  # one continuation step: at most k_max GMRES iterations
            assert rc.stats.gmres_iterations <= 10
        worst = max(worst, float(np.abs(rc.U - nw.solve(wg, d).U).max()))
        assert np.all(np.abs(rc.U) < 1.0)  # the barrier keeps C/GMRES strictly inside
    assert worst <= NL_CGMRES_ATOL
    assert cg.update_index == 15
    cg.reset()
    assert cg.update_index == 0


def test_preconditioners_give_the_same_step_and_the_linear_one_needs_fewer_iterations() -> None:
    """P only changes how far GMRES gets: converged, every choice solves the same dU equation."""
    s = nl_setup()
    wg = nl_weighted(0.2, 0.8)
    r = linear_run("neutral", 0.2, 0.8)
    np.testing.assert_array_equal(wg.M, wg.M.T)  # a potential game: M is symmetric
    steps, iters = {}, {}
    for kind in ("linear", "jacobi", "none"):
        cg = NLCGMRESSolver(NLCGMRESSettings(k_max=40, gmres_rtol=1e-12, preconditioner=kind))
        cg.solve(wg, update_at(s, r, 100))  # the initial Newton-GMRES solve
        U0 = cg.continuation.U.copy()
        rc = cg.solve(wg, update_at(s, r, 101))  # one continuation step
        steps[kind], iters[kind] = rc.U - U0, rc.stats.gmres_iterations
    scale = np.abs(steps["linear"]).max()
    assert scale > 1e-6  # a real step
    for kind in ("jacobi", "none"):
        assert np.abs(steps[kind] - steps["linear"]).max() <= 1e-9 * scale, kind  # 4e-15 seen
    assert iters["linear"] < iters["jacobi"]


def test_iteration_limits_are_statuses_not_solutions() -> None:
    wg, d = _data(0.2, 0.8, 150)
    r = NLIBRSolver(NLIBRSettings(max_sweeps=1)).solve(wg, d)
    assert r.status is Status.MAX_ITER and not r.stats.converged and r.iterations == 1
    r = NLNewtonSolver(NLNewtonSettings(max_iter=1, tol=1e-14)).solve(wg, d)
    assert r.status is Status.MAX_ITER and r.stats.iterations == 1


def test_cgmres_guard_raises_or_falls_back_to_newton() -> None:
    wg, d = _data(0.2, 0.8, 150)
    with pytest.raises(SolverError) as ei:
        NLCGMRESSolver(NLCGMRESSettings(residual_bound=1e-12)).solve(wg, d)
    assert ei.value.status is Status.RESIDUAL_GROWTH and ei.value.update == 0
    fb = NLCGMRESSolver(NLCGMRESSettings(residual_bound=1e-12, fallback=True))
    r = fb.solve(wg, d)
    assert r.status is Status.FALLBACK and "residual" in r.stats.fallback_reason
    np.testing.assert_allclose(r.U, NLNewtonSolver().solve(wg, d).U, atol=1e-9)


def test_reset_forgets_the_warm_start_and_recording_keeps_statuses() -> None:
    wg, d = _data(0.2, 0.8, 150)
    rec = RecordingSolver(NLNewtonSolver())
    a = rec.solve(wg, d).U
    rec.solve(wg, d)
    assert rec.records[-1].iterations == 0  # warm: already converged
    assert rec.statuses == [Status.SOLVED, Status.SOLVED] and rec.name == "newton"
    rec.reset()
    assert rec.statuses == [] and rec.solve(wg, d).stats.iterations > 0
    np.testing.assert_allclose(rec.solve(wg, d).U, a, atol=1e-12)


@pytest.mark.parametrize(("make", "key"), [
    (lambda: NLCGMRESSettings(k_max=0), "cgmres.k_max"),
    (lambda: NLCGMRESSettings(barrier=0.0), "nlgame.barrier"),
    (lambda: NLCGMRESSettings(zeta_dt=2.0), "cgmres.zeta_dt"),
    (lambda: NLCGMRESSettings(preconditioner="ilu"), "preconditioner"),
    (lambda: NLIBRSettings(tol=0.0), "nlgame.ibr_tol"),
    (lambda: NLIBRSettings(max_sweeps=0), "nlgame.ibr_max_sweeps"),
    (lambda: NLNewtonSettings(max_iter=0), "nlgame.newton_iters"),
])
def test_settings_refuse_in_one_line(make, key: str) -> None:
    with pytest.raises(ConfigError) as ei:
        make()
    assert ei.value.key == key and "\n" not in str(ei.value)


@pytest.mark.slow
def test_ibr_reference_in_the_slow_neutral_agreement_case() -> None:
    """Neutral agreement: the Gauss-Seidel sweep contracts by ~0.78, IBR needs ~70 sweeps."""
    wg, d = _data(0.2, 0.2, 200)
    r = NLIBRSolver().solve(wg, d, certify=True)
    assert r.status is Status.SOLVED and r.stats.sweeps > 20
    n = NLNewtonSolver().solve(wg, d)
    assert np.abs(n.U - r.U).max() <= NL_SOLVER_AGREEMENT_ATOL
    assert r.stats.certificate.is_nash(NASH_GAP_RTOL)


@pytest.mark.skipif(not (shutil.which("gcc") or shutil.which("cc")),
                    reason="no C compiler (gcc or cc)")
def test_compiled_residual_gives_the_vms_closed_loop_bit_for_bit(
        tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    """nlgame.compiled: the same C/GMRES run, state for state, as CasADi's virtual machine.

    At N_p = 3, N_c = 1 (the C of N_p = 100 takes about 90 s to compile); the
    products are the same instructions, so every number must be equal.
    """
    from hsc_verify.sim import Setup, run

    monkeypatch.setenv("HSC_VERIFY_CACHE", str(tmp_path))
    sets = ["mpc.prediction=nonlinear", "mpc.n_predict=3", "mpc.n_control=1",
            "scenario.duration=1.0"]
    runs = {}
    for compiled in (False, True):
        cfg = load_config(sets=[*sets, f"nlgame.compiled={str(compiled).lower()}"])
        s = Setup.build(cfg, "neutral")
        runs[compiled] = run(s, 0.2, 0.8, make_solver("cgmres", cfg), certify=False,
                             accept=paper_accept("cgmres"))
        assert bool(s.nl_game.compile_records) is compiled
    np.testing.assert_array_equal(runs[True].x, runs[False].x)
    np.testing.assert_array_equal(runs[True].U, runs[False].U)
    assert list(tmp_path.glob("casadi/hsc_nl_jvp-*.so"))
