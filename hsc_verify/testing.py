"""Hypothesis strategies for property-testing controllers against this toolkit.

The suite's own property tests draw from these; a user can draw from them to
test a controller of their own against the same invariants::

    from hypothesis import given
    from hsc_verify.testing import plant_params, impedances, weights

    @given(plant_params(), impedances(), weights(), weights())
    def test_my_controller(p, z, w_H, w_A): ...

Every strategy yields objects that pass the configuration rules (physically
valid values, in SI units).

For convention maps (``hsc_verify.maps.sweep``)::

    from hsc_verify.testing import map_overrides, symmetric_weight_axes, weight_axes

    @given(map_overrides(), weight_axes(), weight_axes())
    def test_identity(overrides, w_hr, w_ar):
        ds = compute_map(cfg.with_values(overrides), ("neutral",), w_hr=w_hr, w_ar=w_ar,
                         backend="sequential")
        ...

``weight_axes`` gives random (strictly increasing) grids on [0, 1],
``symmetric_weight_axes`` grids symmetric about 1/2 (so that mirror and
role-swap comparisons fall on grid points), ``map_overrides`` a dict of
random valid ``Config.with_values`` overrides of the parameters a map depends
on, and ``interaction_thresholds`` the three ``map.eps_*`` thresholds.
"""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from .params import MODES, Impedances, PlantParams, Weights

__all__ = [
    "conventions",
    "impedances",
    "intents",
    "interaction_thresholds",
    "map_overrides",
    "modes",
    "plant_params",
    "states",
    "symmetric_weight_axes",
    "weight_axes",
    "weights",
]


def _around(nominal: float, factor: float) -> st.SearchStrategy[float]:
    """Log-uniform within [nominal/factor, nominal*factor]."""
    lo, hi = np.log(nominal / factor), np.log(nominal * factor)
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False).map(lambda v: float(np.exp(v)))


@st.composite
def plant_params(draw: st.DrawFn, speed: tuple[float, float] = (5.0, 40.0),
                 road_torque: bool = False) -> PlantParams:
    """Physically valid plant parameters around Table 1 (inertias, stiffness, speed 5-40 m/s)."""
    return PlantParams(
        J_H=draw(_around(1e-3, 3.0)),
        J_SW=draw(_around(1e-2, 3.0)),
        J_S=draw(_around(1e-2, 3.0)),
        J_M=draw(_around(1e-3, 3.0)),
        K_T=draw(_around(1000.0, 5.0)),
        belt_ratio=draw(st.sampled_from([1.0, 1.0, 0.5, 2.0])),
        m=draw(_around(1385.0, 1.5)),
        I_z=draw(_around(2065.0, 1.5)),
        l_f=draw(_around(1.114, 1.3)),
        l_r=draw(_around(1.436, 1.3)),
        steering_ratio=draw(_around(15.0, 1.3)),
        C_f=draw(_around(85000.0, 1.5)),
        C_r=draw(_around(123000.0, 1.5)),
        v_x=draw(st.floats(*speed)),
        road_torque=draw(st.sampled_from(["none", "trail"])) if road_torque else "none",
    )


@st.composite
def impedances(draw: st.DrawFn, ratio: tuple[float, float] = (0.05, 20.0)) -> Impedances:
    """Human impedance around (3, 0.5) and automation z_A = rho z_H, rho log-uniform."""
    k = draw(_around(3.0, 3.0))
    b = draw(_around(0.5, 3.0))
    lr = draw(st.floats(np.log(ratio[0]), np.log(ratio[1])))
    return Impedances.from_ratio(k, b, float(np.exp(lr)))


def weights(convention: bool = False) -> st.SearchStrategy[Weights]:
    """Cost weights; with ``convention`` the maps' (w_R, 1 - w_R, 1)."""
    if convention:
        return st.floats(0.0, 1.0).map(Weights.convention)
    return st.builds(Weights, st.floats(0.0, 2.0), st.floats(0.0, 2.0),
                     st.floats(0.05, 5.0)).filter(lambda w: w.q > 1e-3)


def conventions() -> st.SearchStrategy[tuple[float, float]]:
    """(w_HR, w_AR) pairs on [0, 1]^2."""
    return st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0))


def modes() -> st.SearchStrategy[str]:
    """One of the interaction modes."""
    return st.sampled_from(MODES)


def states(scale: float = 1.0) -> st.SearchStrategy[np.ndarray]:
    """Lateral states [theta_SW, omega_SW, theta_S, omega_S, v_y, r, psi, y] of plausible size."""
    s = np.array([0.5, 2.0, 0.5, 2.0, 1.0, 0.3, 0.1, 3.0]) * scale
    return st.lists(st.floats(-1.0, 1.0), min_size=8, max_size=8).map(
        lambda v: np.asarray(v) * s)


def intents(theta_max: float = 1.0) -> st.SearchStrategy[tuple[float, float]]:
    """(theta_H, theta_A) within the bound, rad."""
    return st.tuples(st.floats(-theta_max, theta_max), st.floats(-theta_max, theta_max))


def weight_axes(min_size: int = 2, max_size: int = 4, corners: bool = False
                ) -> st.SearchStrategy[np.ndarray]:
    """A strictly increasing grid axis of weights in [0, 1] (spacing >= 0.01).

    With ``corners`` the axis always contains 0 and 1.
    """
    pts = st.lists(st.integers(0, 100), min_size=min_size, max_size=max_size, unique=True)

    def build(v: list[int]) -> np.ndarray:
        s = set(v) | ({0, 100} if corners else set())
        return np.array(sorted(s), dtype=float) / 100.0

    return pts.map(build).filter(lambda a: a.size >= min_size)


def symmetric_weight_axes(min_size: int = 2, max_size: int = 5) -> st.SearchStrategy[np.ndarray]:
    """A grid axis symmetric about 1/2 (w in the axis iff 1 - w is), exactly in floating point."""
    half = st.lists(st.integers(0, 49), min_size=1, max_size=max(1, max_size // 2), unique=True)

    def build(v: tuple[list[int], bool]) -> np.ndarray:
        lo = np.array(sorted(v[0]), dtype=float) / 100.0
        mid = np.array([0.5]) if v[1] else np.empty(0)
        return np.concatenate([lo, mid, (1.0 - lo)[::-1]])

    return st.tuples(half, st.booleans()).map(build).filter(
        lambda a: min_size <= a.size <= max_size)


@st.composite
def map_overrides(draw: st.DrawFn, bounds: bool = True) -> dict:
    """Random valid configuration overrides of what a convention map depends on.

    Column stiffness K_T (200-5000 N m/rad), speed (12-30 m/s), human impedance
    around (3, 0.5), the three modes' impedance ratios (log-uniform 0.05-20),
    both effort weights (0.2-5) and the intent bound (0.5-2 rad, or none when
    ``bounds`` is False or drawn so). Keys are ``Config`` keys.
    """
    out = {
        "plant.K_T": draw(_around(1000.0, 5.0)),
        "plant.v_x": draw(st.floats(12.0, 30.0)),
        "human.k": draw(_around(3.0, 2.0)),
        "human.b": draw(_around(0.5, 2.0)),
        "human.w_theta": draw(_around(1.0, 5.0)),
        "automation.w_theta": draw(_around(1.0, 5.0)),
    }
    for mode in MODES:
        out[f"modes.{mode}"] = float(np.exp(draw(st.floats(np.log(0.05), np.log(20.0)))))
    out["mpc.theta_max"] = draw(st.sampled_from([1.0, 0.5, 2.0, None])) if bounds else None
    return out


def interaction_thresholds(max_eps: float = 0.5) -> st.SearchStrategy[dict]:
    """``eps_undecided``, ``eps_comp``, ``eps_coop`` keyword arguments in [0, max_eps]."""
    e = st.floats(0.0, max_eps)
    return st.fixed_dictionaries({"eps_undecided": e, "eps_comp": e, "eps_coop": e})
