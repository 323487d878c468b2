"""Closed-loop tests of conflicts.md: per-agent perception, actuation delay, road disturbances.

Oracles:

- the public reference runs (../shared/reference/cases_conflicts.json, by an
  independent implementation, within their stated tolerance), through the
  library and through the real ``hsc-verify simulate --json``;
- the five "properties that must hold" of conflicts.md, as hypothesis
  properties over random severities, weights and modes: (1) no-conflict
  settings are the game.md run bit for bit; (2) mirror symmetry under mirrored
  weights and a negated disturbance; (3) every update is a Nash equilibrium
  of the game as the agents perceive it (the run's own certificates, and an
  independent certificate per agent built here from the spec's paths with
  :meth:`WeightedGame.certificate`); (4) a perception not in force changes
  nothing; (5) a shared perception is the base run of the scenario with that
  geometry;
- the spec's rules typed in here: detection at X_j = v_x j mpc.dt; the delay
  FIFO (the intent applied at update j is the first move of update j - d); an
  agent with offset_scale 0 plans to the centre line (its w_R then cannot
  matter); the disturbance window round(start/sim_dt) <= k <
  round((start + duration)/sim_dt), checked against an independent ZOH
  (scipy's expm of the 4-input model) over a whole closed-loop run and against
  the continuous step response;
- linear vs nonlinear plant under small disturbances: the difference of the
  two plants' y, minus the difference without disturbance, is second order
  in the amplitude about the centre line; about the obstacle swerve its
  part even in the amplitude is second order and its odd part first order
  (the nonlinear plant's slope differs from the linear one's along the swerve).
"""

from __future__ import annotations

import json
import math
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from hsc_verify.config import Config, load_config
from hsc_verify.game.potential import UpdateData
from hsc_verify.plant.linear import IY, NX
from hsc_verify.scenario.obstacle import Scenario, path_shape
from hsc_verify.sim import RunResult, Setup, run
from hsc_verify.solvers import ExactSolver
from hsc_verify.testing import modes
from tests import reference
from tests.processes import run_process
from tests.tolerances import (
    KKT_ATOL,
    MIRROR_RTOL,
    NASH_GAP_RTOL,
    OFFSET_ZERO_RTOL,
    ORDER_ATOL,
    PERCEIVED_COST_RTOL,
    SHARED_PERCEPTION_RTOL,
    ZOH_CONTINUOUS_RTOL,
    ZOH_RECONSTRUCTION_RTOL,
)

CASES = reference.conflict_cases()
needs_reference = pytest.mark.skipif(not CASES, reason=reference.CONFLICT_SKIP_REASON)
AGENTS = ("human", "automation")
DEFAULT = load_config()
DT, SIM_DT = DEFAULT["mpc.dt"], DEFAULT["mpc.sim_dt"]
SPU = round(DT / SIM_DT)
NC = DEFAULT["mpc.n_control"]


def examples(n: int) -> Any:
    """``settings`` with n examples under the default profile (25), scaled with the
    profile (``slow``: 12 x more), so that each test's cost stays modest by default."""
    return settings(max_examples=max(2, n * settings.default.max_examples // 25))


@cache
def _setup(mode: str, items: tuple[tuple[str, Any], ...]) -> Setup:
    return Setup.build(DEFAULT.with_values(dict(items)), mode)


def setup(mode: str, values: dict[str, Any] | None = None) -> Setup:
    """The mode's model under the defaults and ``values`` (built through Setup.build)."""
    return _setup(mode, tuple(sorted((values or {}).items())))


def go(mode: str, values: dict[str, Any], w_hr: float, w_ar: float, certify: bool = False,
       plant: str = "linear") -> RunResult:
    return run(setup(mode, values), w_hr, w_ar, ExactSolver(), plant=plant, certify=certify)


# ------------------------------------------------------------------------ strategies
def _perception(agent: str) -> st.SearchStrategy[dict[str, Any]]:
    p = f"perception.{agent}."
    return st.fixed_dictionaries({
        p + "offset_scale": st.one_of(st.just(1.0), st.floats(0.0, 2.0)),
        p + "x_shift": st.one_of(st.just(0.0), st.floats(-40.0, 40.0)),
        p + "detect_distance": st.one_of(st.none(), st.floats(0.0, 100.0)),
        p + "delay": st.integers(0, 15).map(lambda d: d * DT),
    })


@st.composite
def perceptions(draw: st.DrawFn) -> dict[str, Any]:
    """Random perceptions of both agents (each key often at its no-conflict value)."""
    return {**draw(_perception("human")), **draw(_perception("automation"))}


@st.composite
def disturbances(draw: st.DrawFn) -> dict[str, Any]:
    """A random road disturbance: kick-backs up to 10 N m, gusts up to 4000 N."""
    kind = draw(st.sampled_from(["none", "torque", "crosswind"]))
    amp = draw(st.floats(-10.0, 10.0) if kind != "crosswind" else st.floats(-4000.0, 4000.0))
    return {"disturbance.kind": kind, "disturbance.amplitude": amp,
            "disturbance.start": draw(st.floats(0.0, 8.0)),
            "disturbance.duration": draw(st.floats(0.0, 1.5)),
            "disturbance.lever": draw(st.one_of(st.just(0.3), st.floats(-1.0, 1.0)))}


weights = st.floats(0.0, 1.0)


def conflicts() -> st.SearchStrategy[dict[str, Any]]:
    return st.tuples(perceptions(), disturbances()).map(lambda pd: {**pd[0], **pd[1]})


# ------------------------------------------------------------------------- helpers
def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| over max(1, max |a|)."""
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(a)))))


def _assert_identical(a: RunResult, b: RunResult) -> None:
    """Bit for bit: every history and every metric."""
    for name in ("x", "X", "U", "J", "intents", "tau_T", "gap", "kkt", "w_AR"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert a.metrics == b.metrics
    assert a.detected_at_X == b.detected_at_X and a.detect_update == b.detect_update


def _X_updates(s: Setup) -> np.ndarray:
    """conflicts.md: X_j = v_x j mpc.dt on the linear plant (the product, not a sum)."""
    M = s.n_steps // s.mpc.steps_per_update
    return np.array([s.params.v_x * j * s.mpc.dt for j in range(M)])


def _detect_update(s: Setup, D: float | None) -> int | None:
    """The first update j with obstacle_x - X_j <= D (0 when D is none), by a loop."""
    if D is None:
        return 0
    for j, Xj in enumerate(_X_updates(s)):
        if s.scenario.obstacle_x - Xj <= D:
            return j
    return None


def _update_state(r: RunResult, j: int) -> tuple[np.ndarray, float]:
    """The true lateral state and position at update j (plant step j spu)."""
    k = j * SPU
    return (np.zeros(NX), 0.0) if k == 0 else (r.x[k - 1], float(r.X[k - 1]))


def _agent_data(s: Setup, agent: int, j: int, x0: np.ndarray, X0: float) -> UpdateData:
    """Agent i's game data at update j from conflicts.md: r_L,i = +A_i sigma(X - x_shift)
    (zero before detection), r_R,i = -r_L,i; built here from the scenario's path shape."""
    p, sc = s.perceptions[agent], s.scenario
    jd = _detect_update(s, p.detect_distance)
    Xp = X0 + s.prediction_X
    r_L = p.offset_scale * sc.offset * path_shape(sc, Xp - p.x_shift)
    if jd is None or j < jd:
        r_L = np.zeros_like(Xp)
    return UpdateData(s.game.Phi @ x0, -r_L, r_L)


# -------------------------------------------------------------------- reference cases
@cache
def _reference_run(i: int) -> RunResult:
    mode, w_hr, w_ar, sets = reference.parse_full(CASES[i])
    s = Setup.build(load_config(sets=sets), mode)
    return run(s, w_hr, w_ar, ExactSolver(), certify=True)


@needs_reference
@pytest.mark.parametrize("i", range(len(CASES)), ids=[reference.case_id(c) for c in CASES])
def test_conflict_reference_case(i: int) -> None:
    case = CASES[i]
    r = _reference_run(i)
    bad = reference.mismatches(r.metrics, case["expected"], reference.conflict_tolerance())
    assert not bad, "; ".join(bad)
    assert r.metrics["max_nash_gap"] <= NASH_GAP_RTOL * max(1.0, float(np.max(np.abs(r.J))))
    assert r.metrics["max_kkt_residual"] <= KKT_ATOL


@needs_reference
def test_conflict_reference_cases_are_conflicts() -> None:
    """Each case sets at least one conflicts.md key and is not the default run."""
    for c in CASES:
        sets = reference.parse_full(c)[3]
        assert sets and all(s.startswith(("perception.", "disturbance.")) for s in sets), sets


@needs_reference
def test_conflict_reference_case_through_console_script(cli: Path) -> None:
    """One case through ``hsc-verify simulate --json`` (a late-detection case when there
    is one: its JSON also carries detected_at_X per agent)."""
    pick = next((c for c in CASES if any("detect_distance" in s
                                         for s in reference.parse_full(c)[3])), CASES[0])
    mode, w_hr, w_ar, sets = reference.parse_full(pick)
    p = run_process([str(cli), "simulate", *pick["args"], "--json"], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    assert p.stdout.endswith("\n") and p.stdout.count("\n") == 1
    obj = json.loads(p.stdout)
    assert (obj["mode"], obj["w_hr"], obj["w_ar"]) == (mode, w_hr, w_ar)
    bad = reference.mismatches(obj, pick["expected"], reference.conflict_tolerance())
    assert not bad, "; ".join(bad)
    s = Setup.build(load_config(sets=sets), mode)
    for i, agent in enumerate(AGENTS):
        jd = _detect_update(s, s.perceptions[i].detect_distance)
        want = None if jd is None else s.params.v_x * jd * s.mpc.dt
        assert obj[f"detected_at_X_{agent}"] == want


# ------------------------------------------------- property 1: no conflict, bit for bit
@st.composite
def no_conflict(draw: st.DrawFn) -> dict[str, Any]:
    """Settings that all mean "no conflict" (conflicts.md: every key's default, and each
    severity of the study that is no conflict), written in different ways."""
    v: dict[str, Any] = {}
    obstacle_x = DEFAULT["scenario.obstacle_x"]
    for a in AGENTS:
        p = f"perception.{a}."
        if draw(st.booleans()):
            v[p + "offset_scale"] = draw(st.sampled_from([1.0, 1]))
        if draw(st.booleans()):
            v[p + "x_shift"] = draw(st.sampled_from([0.0, -0.0, 0]))
        if draw(st.booleans()):  # none, or so far that it sees the obstacle at update 0
            v[p + "detect_distance"] = draw(st.one_of(
                st.sampled_from([None, "none"]), st.floats(obstacle_x, 1e4)))
        if draw(st.booleans()):
            v[p + "delay"] = draw(st.sampled_from([0.0, 0]))
    which = draw(st.sampled_from(["none", "amplitude 0", "duration 0", "after the run",
                                  "default"]))
    if which != "default":
        kind = draw(st.sampled_from(["torque", "crosswind"]))
        amp = draw(st.floats(-4000.0, 4000.0))
        start = draw(st.floats(0.0, 8.0))
        dur = draw(st.floats(0.0, 2.0))
        if which == "none":
            kind = "none"
        elif which == "amplitude 0":
            amp = draw(st.sampled_from([0.0, -0.0]))
        elif which == "duration 0":
            dur = 0.0
        else:  # starts at or after the run's last plant step
            start = draw(st.floats(DEFAULT["scenario.duration"], 100.0))
        v.update({"disturbance.kind": kind, "disturbance.amplitude": amp,
                  "disturbance.start": start, "disturbance.duration": dur,
                  "disturbance.lever": draw(st.floats(-1.0, 1.0))})
    return v


@examples(8)
@given(modes(), weights, weights, no_conflict())
def test_no_conflict_is_the_base_run_bit_for_bit(mode: str, w_hr: float, w_ar: float,
                                                 values: dict[str, Any]) -> None:
    """conflicts.md property 1 (certified runs: the certificates are compared too)."""
    base = go(mode, {}, w_hr, w_ar, certify=True)
    r = go(mode, values, w_hr, w_ar, certify=True)
    _assert_identical(base, r)


def test_defaults_are_the_base_run(cfg: Config) -> None:
    """The defaults file sets every conflict key to "no conflict": the default Setup's
    perceptions are the truth and its disturbance is inactive."""
    s = Setup.build(cfg, "neutral")
    assert all(p.is_true and p.delay == 0.0 for p in s.perceptions)
    assert not s.disturbance.active(s.mpc.sim_dt)
    r = run(s, 0.2, 0.8, ExactSolver())
    assert r.detected_at_X == (0.0, 0.0) and r.detect_update == (0, 0)
    assert r.metrics["detected_at_X_human"] == r.metrics["detected_at_X_automation"] == 0.0


# ----------------------------------------------------------- property 2: mirror symmetry
def _assert_mirrored(a: RunResult, b: RunResult) -> None:
    assert _rel(a.x, -b.x) <= MIRROR_RTOL  # every lateral state is odd under y -> -y
    assert _rel(a.intents, -b.intents) <= MIRROR_RTOL
    assert _rel(a.tau_T, -b.tau_T) <= MIRROR_RTOL
    assert _rel(a.J, b.J) <= MIRROR_RTOL
    for k in ("mean_J_H", "mean_J_A", "mean_J_coop", "mean_J_comp", "max_abs_tau_t",
              "rms_tau_t", "min_clearance", "int_abs_tau_t", "rms_lat_err_human"):
        assert b.metrics[k] == pytest.approx(a.metrics[k], rel=MIRROR_RTOL, abs=MIRROR_RTOL), k
    assert b.metrics["y_at_obstacle"] == pytest.approx(-a.metrics["y_at_obstacle"],
                                                       rel=MIRROR_RTOL, abs=MIRROR_RTOL)
    if abs(a.metrics["min_clearance"]) > MIRROR_RTOL:
        assert b.metrics["collision"] is a.metrics["collision"]
    assert a.detected_at_X == b.detected_at_X and a.detect_update == b.detect_update


@examples(8)
@given(modes(), weights, weights, conflicts())
def test_mirror_symmetry_under_conflicts(mode: str, w_hr: float, w_ar: float,
                                         values: dict[str, Any]) -> None:
    """conflicts.md property 2: (w_HR, w_AR) -> (1 - w_HR, 1 - w_AR) with the same
    perceptions and delays and the negated disturbance mirrors the whole run."""
    a = go(mode, values, w_hr, w_ar)
    mirrored = {**values, "disturbance.amplitude": -values["disturbance.amplitude"]}
    b = go(mode, mirrored, 1.0 - w_hr, 1.0 - w_ar)
    _assert_mirrored(a, b)


def test_negated_disturbance_alone_is_not_a_mirror() -> None:
    """The test above is not vacuous: a disturbance breaks the symmetry unless it is
    negated with the weights (here by ~0.1 m)."""
    v = {"disturbance.kind": "crosswind", "disturbance.amplitude": 3000.0,
         "disturbance.start": 3.0, "disturbance.duration": 0.8}
    a = go("neutral", v, 0.2, 0.2)
    b = go("neutral", v, 0.8, 0.8)
    assert np.max(np.abs(a.y + b.y)) > 1e-2


# ---------------------------------------------------------------- property 3: Nash gap
@examples(8)
@given(modes(), weights, weights, conflicts(), st.randoms(use_true_random=False))
def test_every_update_is_a_nash_equilibrium_of_the_perceived_game(
        mode: str, w_hr: float, w_ar: float, values: dict[str, Any], rnd: Any) -> None:
    """conflicts.md property 3, with the exact solver and certify=True: the run's own
    certificates at every update, and, at a few updates, an independent certificate of
    each agent in the game with its own paths (built here from the spec)."""
    s = setup(mode, values)
    r = run(s, w_hr, w_ar, ExactSolver(), certify=True)
    scale = np.maximum(1.0, np.max(np.abs(r.J), axis=1))
    assert np.all(np.isfinite(r.gap)) and np.all(np.isfinite(r.kkt))
    assert np.all(r.gap >= 0.0)
    assert np.all(r.gap <= NASH_GAP_RTOL * scale), float(np.max(r.gap / scale))
    assert np.all(r.kkt <= KKT_ATOL), float(np.max(r.kkt))
    assert r.metrics["max_nash_gap"] == float(np.max(r.gap))
    # independent: each agent's certificate with its own UpdateData
    wg = s.weighted(s.human(w_hr), s.automation(w_ar))
    M = len(r.t_update)
    dets = [_detect_update(s, p.detect_distance) for p in s.perceptions]
    picks = {0, M // 2, M - 1, *(min(d, M - 1) for d in dets if d is not None),
             *(rnd.randrange(M) for _ in range(3))}
    for j in sorted(picks):
        x0, X0 = _update_state(r, j)
        U = r.U[j]
        d = [_agent_data(s, i, j, x0, X0) for i in range(2)]
        b = np.concatenate([wg.rhs(d[0])[:NC], wg.rhs(d[1])[NC:]])
        assert wg.qp.natural_residual(U, b) <= KKT_ATOL, j
        for i in range(2):
            cert = wg.certificate(U, d[i])
            assert cert.gaps[i] <= NASH_GAP_RTOL * max(1.0, abs(cert.costs[i])), (j, i)
            assert cert.costs[i] == pytest.approx(r.J[j, i], rel=PERCEIVED_COST_RTOL,
                                                  abs=PERCEIVED_COST_RTOL), (j, i)


# ------------------------------------------- property 4: a perception not in force
@examples(8)
@given(modes(), weights, weights, st.sampled_from(AGENTS), st.floats(5.0, 85.0),
       st.floats(0.0, 2.0), st.floats(-40.0, 40.0), st.floats(0.0, 2.0),
       st.floats(-40.0, 40.0), conflicts())
def test_perception_before_detection_changes_nothing(
        mode: str, w_hr: float, w_ar: float, agent: str, D: float, s1: float, x1: float,
        s2: float, x2: float, others: dict[str, Any]) -> None:
    """conflicts.md property 4 (before detection): with detect_distance D, the agent's
    offset_scale and x_shift leave the run bit-identical up to its detection update (the
    other agent's perception, the delays and the road being anything)."""
    p = f"perception.{agent}."
    base = {**others, p + "detect_distance": D}
    a = go(mode, {**base, p + "offset_scale": s1, p + "x_shift": x1}, w_hr, w_ar)
    b = go(mode, {**base, p + "offset_scale": s2, p + "x_shift": x2}, w_hr, w_ar)
    i = AGENTS.index(agent)
    jd = a.detect_update[i]
    assert jd == b.detect_update[i] == _detect_update(setup(mode, base), D)
    assert jd is not None and 0 < jd < len(a.t_update)
    k = jd * SPU
    assert np.array_equal(a.x[:k], b.x[:k])
    assert np.array_equal(a.intents[:k], b.intents[:k])
    assert np.array_equal(a.U[:jd], b.U[:jd])
    assert np.array_equal(a.J[:jd], b.J[:jd])


def test_perception_before_detection_is_in_force_after_it() -> None:
    """The comparison above is not vacuous: after detection the two runs part."""
    p = "perception.automation."
    a = go("neutral", {p + "detect_distance": 40.0, p + "offset_scale": 0.5}, 0.2, 0.2)
    b = go("neutral", {p + "detect_distance": 40.0, p + "offset_scale": 1.5}, 0.2, 0.2)
    k = a.detect_update[1] * SPU
    assert np.array_equal(a.x[:k], b.x[:k])
    assert np.max(np.abs(a.y[k:] - b.y[k:])) > 0.1


def _beyond_horizons(s: Setup) -> tuple[float, float]:
    """x_shift bounds that move the ramps beyond every X any horizon of a run sees:
    > X_max - ramp_up start (ramps after the road), or < -(ramp_down end) (ramps behind
    the start, sigma = 1 - 1 = 0 from X = 0 on)."""
    X_max = s.params.v_x * s.mpc.dt * (s.n_steps // s.mpc.steps_per_update) \
        + float(s.prediction_X[-1])
    return X_max - s.scenario.ramp_up[0], -s.scenario.ramp_down[1]


@examples(8)
@given(modes(), weights, weights, st.sampled_from(AGENTS), st.booleans(),
       st.floats(1.0, 1e4), st.floats(0.0, 3.0), st.floats(0.0, 3.0), conflicts())
def test_perception_outside_its_shifted_ramps_changes_nothing(
        mode: str, w_hr: float, w_ar: float, agent: str, ahead: bool, margin: float,
        s1: float, s2: float, others: dict[str, Any]) -> None:
    """conflicts.md property 4 (outside its ramps): with its ramps shifted beyond all the
    run's horizons, the agent's offset_scale changes nothing (the whole run, bit for bit)."""
    p = f"perception.{agent}."
    hi, lo = _beyond_horizons(setup(mode))
    shift = hi + margin if ahead else lo - margin
    base = {**others, p + "x_shift": shift}
    a = go(mode, {**base, p + "offset_scale": s1}, w_hr, w_ar)
    b = go(mode, {**base, p + "offset_scale": s2}, w_hr, w_ar)
    _assert_identical(a, b)


def test_shift_bounds_are_tight() -> None:
    """Just inside the bound the shifted ramp is seen and the offset_scale matters."""
    p = "perception.automation."
    hi, _ = _beyond_horizons(setup("neutral"))
    a = go("neutral", {p + "x_shift": hi - 5.0, p + "offset_scale": 0.5}, 0.2, 0.2)
    b = go("neutral", {p + "x_shift": hi - 5.0, p + "offset_scale": 2.0}, 0.2, 0.2)
    assert not np.array_equal(a.x, b.x)


# ---------------------------------------------------- property 5: shared perception
def _shared_geometry(scale: float, shift: float) -> dict[str, Any]:
    """The scenario with the shared perception's geometry: offset scaled, ramps shifted,
    the obstacle (the collision geometry) where it was."""
    (a0, a1), (b0, b1) = DEFAULT["scenario.ramp_up"], DEFAULT["scenario.ramp_down"]
    return {"scenario.offset": scale * DEFAULT["scenario.offset"],
            "scenario.ramp_up": (a0 + shift, a1 + shift),
            "scenario.ramp_down": (b0 + shift, b1 + shift)}


@examples(8)
@given(modes(), weights, weights, st.floats(0.05, 2.0), st.floats(-40.0, 40.0))
def test_shared_perception_is_the_scenario_with_that_geometry(
        mode: str, w_hr: float, w_ar: float, scale: float, shift: float) -> None:
    """conflicts.md property 5. Not bit for bit: the perceived shape is
    sigma((X - x_shift) - a) and the scenario's sigma(X - (a + x_shift)), which round
    differently (by ulps of |X|), and the amplitude multiplies b per entry instead of as
    one scalar; measured ~1e-14 relative on the whole state."""
    shared = {f"perception.{a}.{k}": v for a in AGENTS
              for k, v in (("offset_scale", scale), ("x_shift", shift))}
    a = go(mode, shared, w_hr, w_ar)
    b = go(mode, _shared_geometry(scale, shift), w_hr, w_ar)
    assert _rel(b.x, a.x) <= SHARED_PERCEPTION_RTOL
    assert _rel(b.U, a.U) <= SHARED_PERCEPTION_RTOL
    assert _rel(b.J, a.J) <= SHARED_PERCEPTION_RTOL
    for k, v in b.metrics.items():
        if isinstance(v, float) and k != "min_clearance":
            assert a.metrics[k] == pytest.approx(v, rel=SHARED_PERCEPTION_RTOL,
                                                 abs=SHARED_PERCEPTION_RTOL), k
    assert a.metrics["min_clearance"] == pytest.approx(
        b.metrics["min_clearance"], rel=SHARED_PERCEPTION_RTOL, abs=SHARED_PERCEPTION_RTOL)
    if abs(b.metrics["min_clearance"]) > SHARED_PERCEPTION_RTOL:
        assert a.metrics["collision"] is b.metrics["collision"]


def test_shared_perception_keeps_the_true_obstacle() -> None:
    """The collision geometry is the scenario's: paths 0.3 x as far out (shared by both
    agents) make the car pass too close to the true obstacle and hit it, where the
    true paths clear it."""
    shared = {f"perception.{a}.offset_scale": 0.3 for a in AGENTS}
    r = go("neutral", shared, 0.2, 0.2)
    assert r.metrics["collision"] is True
    base = go("neutral", {}, 0.2, 0.2)
    assert base.metrics["collision"] is False


# ------------------------------------------------------------------ detection
@pytest.mark.parametrize(("D_H", "D_A"), [(0.0, 90.0), (25.0, 89.9), (40.0, 55.0),
                                          (60.0, 0.0)])
def test_detection_position_follows_the_spec(D_H: float, D_A: float) -> None:
    """X_j = v_x j mpc.dt, first j with obstacle_x - X_j <= D; in the result and metrics
    (each agent its own distance, in one run)."""
    v = {"perception.human.detect_distance": D_H, "perception.automation.detect_distance": D_A}
    s = setup("neutral", v)
    r = go("neutral", v, 0.2, 0.2)
    step = s.params.v_x * s.mpc.dt
    for i, (agent, D) in enumerate(zip(AGENTS, (D_H, D_A), strict=True)):
        jd = _detect_update(s, D)
        assert jd is not None
        assert r.detect_update[i] == jd
        X = s.params.v_x * jd * s.mpc.dt
        assert r.detected_at_X[i] == X
        assert r.metrics[f"detected_at_X_{agent}"] == X
        # and by hand: the first X_j >= obstacle_x - D on the 0.4 m grid of update positions
        assert X >= s.scenario.obstacle_x - D - 1e-9
        assert jd == 0 or X - step < s.scenario.obstacle_x - D


def test_never_detected_is_none() -> None:
    """detect_distance 0 on a 4 s run (X_max = 79.6 m < obstacle_x): None everywhere, and
    the agent plans to the centre line throughout (its w_R cannot matter)."""
    v = {"scenario.duration": 4.0, "perception.human.detect_distance": 0.0}
    r = go("neutral", v, 0.2, 0.8, certify=True)
    assert r.detect_update == (None, 0)
    assert r.detected_at_X == (None, 0.0)
    assert r.metrics["detected_at_X_human"] is None
    assert r.metrics["detected_at_X_automation"] == 0.0
    r2 = go("neutral", v, 0.9, 0.8, certify=True)
    assert _rel(r.x, r2.x) <= OFFSET_ZERO_RTOL
    # the human's preferred path as it perceives it is the centre line: its RMS error is |y|
    assert r.metrics["rms_lat_err_human"] == pytest.approx(
        float(np.sqrt(np.mean(r.y ** 2))), rel=1e-12)
    assert r.metrics["max_nash_gap"] <= NASH_GAP_RTOL * max(1.0, float(np.max(np.abs(r.J))))


def test_never_detected_is_null_in_the_json(capsys: pytest.CaptureFixture[str]) -> None:
    """simulate --json carries detected_at_X per agent: null when never, a number else."""
    from hsc_verify import cli

    status = cli.main(["simulate", "--mode", "neutral", "--json",
                       "--set", "scenario.duration=4.0",
                       "--set", "perception.automation.detect_distance=0",
                       "--set", "perception.human.detect_distance=30"])
    out, err = capsys.readouterr()
    assert status == 0, err
    obj = json.loads(out)
    assert obj["detected_at_X_automation"] is None
    assert obj["detected_at_X_human"] == 20.0 * 150 * 0.02  # 90 - X_j <= 30 at j = 150


# ----------------------------------------------------------------------- delay
@pytest.mark.parametrize(("dH", "dA"), [(10, 0), (0, 3), (20, 7), (1, 1)])
def test_delay_applies_the_first_move_of_d_updates_ago(dH: int, dA: int) -> None:
    """The intent applied during update j is the first move computed at j - d (0 before);
    it is held over the update's plant steps."""
    r = go("assistive", {"perception.human.delay": dH * DT,
                         "perception.automation.delay": dA * DT}, 0.3, 0.7)
    M = len(r.t_update)
    held = r.intents.reshape(M, SPU, 2)
    assert np.array_equal(held, np.repeat(held[:, :1], SPU, axis=1))
    per_update = held[:, 0]
    for i, (d, col) in enumerate(((dH, 0), (dA, NC))):
        want = np.concatenate([np.zeros(d), r.U[:M - d, col]])
        assert np.array_equal(per_update[:, i], want), (i, d)
    if dH or dA:  # not vacuous: the first moves are not all zero before d
        assert np.any(r.U[:max(dH, dA), 0] != 0.0)


def test_delay_is_not_modelled_by_the_games() -> None:
    """Neither game knows the delay: with the same state the same game is solved, so the
    delayed run's first updates (before any delayed intent differs) equal the base run's."""
    base = go("neutral", {}, 0.2, 0.2)
    r = go("neutral", {"perception.human.delay": 0.2}, 0.2, 0.2)
    assert np.array_equal(r.U[0], base.U[0])
    assert not np.array_equal(r.intents[0], base.intents[0])
    assert r.metrics["max_abs_tau_t"] != base.metrics["max_abs_tau_t"]


# ------------------------------------------------------ offset_scale 0: centre line
def test_automation_offset_scale_zero_plans_to_the_centre_line() -> None:
    """Its paths are r = 0: its recorded cost is q_A |y|^2 + w_theta block |U_A|^2 (computed
    here from the predictions), and its w_AR cannot matter (only rounding of q = w_R + w_L)."""
    v = {"perception.automation.offset_scale": 0.0}
    s = setup("neutral", v)
    r = go("neutral", v, 0.2, 0.8, certify=True)
    g = s.game
    S = np.array([g.Phi @ _update_state(r, j)[0] for j in range(len(r.t_update))])
    Y = S + r.U @ g.G.T
    wA = s.automation(0.8)
    UA = r.U[:, NC:]
    JA = (wA.w_R + wA.w_L) * np.sum(Y ** 2, axis=1) + wA.w_theta * g.block * np.sum(UA ** 2, 1)
    np.testing.assert_allclose(r.J[:, 1], JA, rtol=PERCEIVED_COST_RTOL, atol=0)
    for w_ar in (0.0, 0.35, 1.0):
        other = go("neutral", v, 0.2, w_ar)
        assert _rel(r.x, other.x) <= OFFSET_ZERO_RTOL, w_ar
    # not vacuous: with its true paths the automation's weight matters (by metres)
    a, b = go("neutral", {}, 0.2, 0.0), go("neutral", {}, 0.2, 1.0)
    assert np.max(np.abs(a.y - b.y)) > 1.0


# ------------------------------------------- disturbance: independent ZOH of the plant
def _zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = B.shape
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * h)
    return E[:n, :n], E[:n, n:]


def _window(v: dict[str, Any], n: int) -> np.ndarray:
    """(n, 2) per-step [tau_V, F_w] from conflicts.md's rule (typed here)."""
    d = np.zeros((n, 2))
    k0 = round(v["disturbance.start"] / SIM_DT)
    k1 = round((v["disturbance.start"] + v["disturbance.duration"]) / SIM_DT)
    col = {"torque": 0, "crosswind": 1}[v["disturbance.kind"]]
    d[k0:k1, col] = v["disturbance.amplitude"]
    return d


@pytest.mark.parametrize(("kind", "amp", "start", "dur"),
                         [("torque", 5.0, 4.0, 0.3), ("crosswind", -2500.0, 3.5, 1.0),
                          ("torque", -2.0, 0.0033, 0.0107)])
def test_disturbed_run_is_the_zoh_of_its_inputs(kind: str, amp: float, start: float,
                                                dur: float) -> None:
    """Stepping an independent ZOH (expm of the 4-input model) with the run's applied
    intents and the disturbance window of the spec reproduces the run's states."""
    v = {"disturbance.kind": kind, "disturbance.amplitude": amp, "disturbance.start": start,
         "disturbance.duration": dur}
    s = setup("neutral", v)
    r = go("neutral", v, 0.2, 0.2)
    Ad, Bd = _zoh(s.plant.A, s.plant.B, SIM_DT)
    u = np.hstack([r.intents, _window(v, len(r.t))])
    x, xs = np.zeros(NX), np.empty_like(r.x)
    for k in range(len(r.t)):
        x = Ad @ x + Bd @ u[k]
        xs[k] = x
    assert _rel(xs, r.x) <= ZOH_RECONSTRUCTION_RTOL
    # not vacuous: the disturbance moved the car
    base = go("neutral", {}, 0.2, 0.2)
    assert np.max(np.abs(base.x - r.x)) > 1e-6


@pytest.mark.parametrize(("kind", "amp"), [("torque", 3.0), ("crosswind", 1500.0)])
def test_disturbance_before_any_move_is_the_continuous_step_response(kind: str,
                                                                     amp: float) -> None:
    """Both agents blind to the obstacle (offset_scale 0) and the car at rest: a step
    disturbance from t = 0 meets zero intents until the second update, so the state
    after step k is the continuous response int_0^t e^{As} ds B_w amp at t = k sim_dt."""
    v = {"perception.human.offset_scale": 0.0, "perception.automation.offset_scale": 0.0,
         "disturbance.kind": kind, "disturbance.amplitude": amp,
         "disturbance.start": 0.0, "disturbance.duration": 1.0,
         "scenario.duration": 0.5}
    s = setup("neutral", v)
    r = go("neutral", v, 0.2, 0.2)
    assert np.all(r.U[0] == 0.0) and np.all(r.intents[:SPU] == 0.0)
    col = 2 if kind == "torque" else 3
    Bw = s.plant.B[:, col:col + 1]
    for k in range(1, SPU + 1):
        _, Bk = _zoh(s.plant.A, Bw, k * SIM_DT)
        want = Bk[:, 0] * amp
        np.testing.assert_allclose(r.x[k - 1], want, rtol=ZOH_CONTINUOUS_RTOL,
                                   atol=ZOH_CONTINUOUS_RTOL * float(np.max(np.abs(want))))
    assert np.any(r.U[1] != 0.0)  # the agents answer the disturbance at the next update


# --------------------------------------------- linear vs nonlinear plant, small amplitudes
@cache
def _y_lin_nl_cached(items: tuple[tuple[str, Any], ...]) -> tuple[np.ndarray, np.ndarray]:
    v = dict(items)
    return tuple(go("neutral", v, 0.2, 0.2, plant=p).y for p in ("linear", "nonlinear"))


def _y_lin_nl(values: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """y of the linear and of the nonlinear plant, neutral mode, weights in agreement."""
    return _y_lin_nl_cached(tuple(sorted(values.items())))


def _gust(kind: str, amp: float, start: float) -> dict[str, Any]:
    return {"disturbance.kind": kind, "disturbance.amplitude": amp,
            "disturbance.start": start, "disturbance.duration": 0.5}


#: the amplitudes of the order test: small enough for the second-order term to
#: dominate its neighbours (measured ratios 4.03-4.06 over a = 0.5..4 N m, 250..2000 N
#: about the centre line)
SMALL = {"torque": 1.0, "crosswind": 500.0}


def test_nonlinear_plant_agrees_to_second_order_about_the_centre_line() -> None:
    """Both agents plan to the centre line (offset_scale 0, weights in agreement), so a
    small torque or crosswind is the only excitation: max |(y_nl - y_lin)(a) -
    (y_nl - y_lin)(0)| is O(a^2) (halving a divides it by ~4; measured 4.03 for 1 N m,
    4.02 for 500 N)."""
    blind = {"perception.human.offset_scale": 0.0, "perception.automation.offset_scale": 0.0,
             "scenario.duration": 4.0}
    yl0, yn0 = _y_lin_nl(blind)
    base = yn0 - yl0
    for kind in ("torque", "crosswind"):
        D = []
        for a in (SMALL[kind], SMALL[kind] / 2):
            yl, yn = _y_lin_nl({**blind, **_gust(kind, a, 1.0)})
            assert np.max(np.abs(yl - yl0)) > 1e-2  # the disturbance moves the car
            D.append(float(np.max(np.abs(yn - yl - base))))
        order = math.log2(D[0] / D[1])
        assert abs(order - 2.0) <= ORDER_ATOL, (kind, D, order)


@pytest.mark.parametrize("kind", [pytest.param("torque", marks=pytest.mark.slow),
                                  "crosswind"])
def test_nonlinear_plant_agreement_about_the_swerve(kind: str) -> None:
    """With the obstacle (weights in agreement, 0.2/0.2, no other conflict) the base
    trajectory is a 2 m swerve along which the nonlinear plant's slope differs from the
    linear one's, so the change e(a) of y_nl - y_lin with the amplitude a has a
    first-order part: halving a divides max |e| by only 1.73 (torque 1 N m) or 2.21
    (crosswind 500 N), not by 4. Split by the sign of a: the even part e(a) + e(-a) is
    O(a^2) and the odd part e(a) - e(-a) O(a) (measured orders 1.99 / 1.00 for torque,
    2.00 / 1.00 for crosswind). 6 s runs: the gust (3-3.5 s) and the obstacle (4.5 s)."""
    short = {"scenario.duration": 6.0}
    yl0, yn0 = _y_lin_nl(short)
    base = yn0 - yl0
    even, odd = [], []
    for a in (SMALL[kind], SMALL[kind] / 2):
        e = []
        for sgn in (1.0, -1.0):
            yl, yn = _y_lin_nl({**short, **_gust(kind, sgn * a, 3.0)})
            e.append(yn - yl - base)
        even.append(float(np.max(np.abs(e[0] + e[1]))))
        odd.append(float(np.max(np.abs(e[0] - e[1]))))
    assert abs(math.log2(even[0] / even[1]) - 2.0) <= ORDER_ATOL, even
    assert abs(math.log2(odd[0] / odd[1]) - 1.0) <= ORDER_ATOL, odd


# ---------------------------------------------------------- the scenario stays the truth
def test_clearance_is_measured_against_the_true_obstacle() -> None:
    """A perception moves the agents' paths, never the obstacle: the metrics of a
    perceived run are the scenario's clearance of its own trajectory."""
    from hsc_verify.scenario.obstacle import clearance_metrics

    v = {"perception.automation.x_shift": 25.0, "perception.human.offset_scale": 0.6}
    r = go("neutral", v, 0.2, 0.2)
    m = clearance_metrics(Scenario.from_config(DEFAULT), r.X, r.y)
    for k, want in m.items():
        assert r.metrics[k] == want, k
    assert r.y[np.argmin(np.abs(r.X - DEFAULT["scenario.obstacle_x"]))] == \
        r.metrics["y_at_obstacle"]
    assert r.x[:, IY].shape == r.X.shape
