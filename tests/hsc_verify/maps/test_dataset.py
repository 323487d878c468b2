"""Tests of :mod:`hsc_verify.maps.dataset`: layout, attributes, the NetCDF file.

Oracles: the interaction class of every grid point recomputed from its
weights; the configuration read back from the ``config_toml`` attribute; an
interrupted write that leaves the previous file intact.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from hsc_verify._version import __version__
from hsc_verify.config import load_config, validate
from hsc_verify.maps import (
    CLASSES,
    MAP_VARIABLES,
    interaction_class,
    open_map,
    weight_grid,
    write_netcdf,
)
from hsc_verify.params import MODES


def _cfg(overrides: dict | None = None):
    return load_config(overrides=overrides or {})


def test_dataset_layout_and_attributes(default_map5: xr.Dataset) -> None:
    ds = default_map5
    assert tuple(ds["J_coop"].dims) == ("mode", "w_HR", "w_AR")
    assert list(ds["mode"].values) == list(MODES)
    np.testing.assert_array_equal(ds["w_HR"].values, weight_grid(5))
    for name in (*MAP_VARIABLES, "interaction_class"):
        assert name in ds
    assert ds["collision"].dtype == bool
    assert ds.attrs["hsc_verify_version"] == __version__
    assert ds.attrs["config.plant.K_T"] == 1000.0
    assert ds.attrs["config.mpc.theta_max"] == 1.0
    codes = ds["interaction_class"].values
    a = ds["interaction_class"].attrs
    for i, wh in enumerate(ds["w_HR"].values):
        for j, wa in enumerate(ds["w_AR"].values):
            assert CLASSES[codes[i, j]] == interaction_class(
                wh, wa, a["eps_undecided"], a["eps_comp"], a["eps_coop"])


def test_config_toml_attribute_round_trips(default_map5: xr.Dataset) -> None:
    cfg = _cfg()
    doc = tomllib.loads(default_map5.attrs["config_toml"])
    def flat(table: dict, prefix: str = "") -> dict:  # nested tables: perception.human.*
        out: dict = {}
        for k, v in table.items():
            out.update(flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
        return out

    assert dict(validate(flat(doc)).values) == dict(cfg.values)


def test_write_is_atomic_under_interrupt(tmp_path: Path, default_map5: xr.Dataset,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "maps.nc"
    write_netcdf(default_map5, target)
    before = target.read_bytes()
    umask = os.umask(0o022)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0o600

    def half_written(self, path, *args, **kwargs):
        Path(path).write_bytes(b"CDF\x01 partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(xr.Dataset, "to_netcdf", half_written)
    with pytest.raises(KeyboardInterrupt):
        write_netcdf(default_map5, target)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps.nc"]
    monkeypatch.undo()
    again = open_map(target)
    np.testing.assert_array_equal(again["J_coop"].values, default_map5["J_coop"].values)
