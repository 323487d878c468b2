"""Tests of :mod:`hsc_verify.maps.properties`: conventions.md properties 4-7.

Oracles: the statements of conventions.md properties 4-7 on the default
parameters (small grids containing the corners here; the full 21 x 21 map
under ``-m slow``), and the role-swap asymmetry shrinking as K_T grows.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from hsc_verify.config import load_config
from hsc_verify.maps import compute_map, corner_values, duality_size, role_swap_asymmetry
from hsc_verify.params import MODES
from tests.tolerances import (
    DUALITY_RTOL,
    MAP_EXTREMUM_RTOL,
    NASH_GAP_RTOL,
    NEUTRAL_FLAT_FRACTION,
    ROLE_SWAP_DECADE_FACTOR,
)


def _cfg(overrides: dict | None = None):
    return load_config(overrides=overrides or {})


def _sweep(cfg, mds, w_hr=None, w_ar=None, grid=None, mirror=False) -> xr.Dataset:
    return compute_map(cfg, mds, grid, w_hr=w_hr, w_ar=w_ar, backend="sequential",
                       mirror=mirror)


# ------------------------------------------------------------ properties 4, 5
def _check_p4(ds: xr.Dataset) -> None:
    for mode in MODES:
        J = ds["J_coop"].sel(mode=mode).values
        c = corner_values(ds, mode, "J_coop")
        lo, hi = J.min(), J.max()
        assert max(c["00"], c["11"]) <= lo * (1 + MAP_EXTREMUM_RTOL), mode
        if mode == "neutral":
            assert min(c["01"], c["10"]) >= (1 - NEUTRAL_FLAT_FRACTION) * hi
        else:
            assert min(c["01"], c["10"]) >= hi * (1 - MAP_EXTREMUM_RTOL), mode


def _check_p5(ds: xr.Dataset) -> None:
    for mode, sign in (("assistive", -1.0), ("active_safety", 1.0)):
        c = corner_values(ds, mode, "J_comp")
        amax = float(np.abs(ds["J_comp"].sel(mode=mode)).max())
        for k in ("01", "10"):
            assert sign * c[k] > 0, (mode, k, c[k])
            assert abs(c[k]) >= amax * (1 - MAP_EXTREMUM_RTOL), (mode, k)


def test_p4_coop_extremes_on_the_default_map(default_map5: xr.Dataset) -> None:
    _check_p4(default_map5)


def test_p5_comp_sign_and_extremes_on_the_default_map(default_map5: xr.Dataset) -> None:
    _check_p5(default_map5)


# ------------------------------------------------------------ property 6
def test_p6_role_swap_asymmetry_vanishes_as_the_column_stiffens(
        default_map5: xr.Dataset, record_property: pytest.RecordProperty) -> None:
    sizes = {1e3: role_swap_asymmetry(default_map5, "neutral")}
    for kt in (1e4, 1e5):
        sizes[kt] = role_swap_asymmetry(_sweep(_cfg({"plant.K_T": kt}), ("neutral",), grid=5,
                                               mirror=True), "neutral")
    for kt, s in sizes.items():
        record_property(f"role_swap_K_T_{kt:g}", {"coop": s["coop"], "comp": s["comp"]})
        print(f"K_T = {kt:g}: role-swap asymmetry coop {s['coop']:.3g}, comp {s['comp']:.3g}")
    # approximately symmetric at the default K_T (sizes reported above) ...
    assert sizes[1e3]["coop"] < 0.1 and sizes[1e3]["comp"] < 0.3
    # ... and decreasing monotonically, like 1/K_T
    for part in ("coop", "comp"):
        seq = [sizes[k][part] for k in (1e3, 1e4, 1e5)]
        assert seq[1] <= ROLE_SWAP_DECADE_FACTOR * seq[0], (part, seq)
        assert seq[2] <= ROLE_SWAP_DECADE_FACTOR * seq[1], (part, seq)


# ------------------------------------------------------------ property 7
def test_p7_assistive_is_active_safety_with_roles_swapped(
        default_map5: xr.Dataset, record_property: pytest.RecordProperty) -> None:
    d = duality_size(default_map5)
    record_property("duality", {"coop": d["coop"], "comp": d["comp"]})
    print(f"duality size: coop {d['coop']:.3g}, comp {d['comp']:.3g}")
    assert d["coop"] <= DUALITY_RTOL and d["comp"] <= DUALITY_RTOL


# ------------------------------------------------------------ slow: the full default map
@pytest.mark.slow
def test_full_default_map_properties_1_to_7() -> None:
    ds = compute_map(_cfg(), MODES, 21, backend="loky")
    ident = np.abs(ds["J_H"] - ds["J_coop"] - ds["J_comp"]).max()
    assert float(ident) <= 1e-12 * float(ds["J_H"].max())
    assert float(ds["max_nash_gap"].max()) <= NASH_GAP_RTOL * max(1.0, float(ds["J_H"].max()))
    _check_p4(ds)
    _check_p5(ds)
    assert role_swap_asymmetry(ds, "neutral")["coop"] < 0.1
    d = duality_size(ds)
    assert d["coop"] <= DUALITY_RTOL and d["comp"] <= DUALITY_RTOL
