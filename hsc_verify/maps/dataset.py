"""The convention-map data set (conventions.md): variables, attributes and NetCDF files.

:func:`build_dataset` assembles the :class:`xarray.Dataset` of a sweep (dims
``mode``, ``w_HR``, ``w_AR``; the variables of :data:`MAP_VARIABLES`, the
interaction classes as CF flags) with the whole configuration in its
attributes (:func:`config_toml`, :func:`config_attrs`); :func:`write_netcdf`
writes it atomically and :func:`open_map` loads it back. The sweep that fills
it is :mod:`hsc_verify.maps.sweep`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Config
from ..util.atomic import atomic_path
from .conventions import CLASSES, interaction_classes, thresholds

if TYPE_CHECKING:  # xarray is imported lazily: sweep workers do not need it
    import xarray as xr

__all__ = [
    "MAP_VARIABLES",
    "MIRRORED_SIGN",
    "SYMMETRY_ATOL",
    "build_dataset",
    "config_attrs",
    "config_toml",
    "open_map",
    "write_netcdf",
]

#: Data-set variable -> (run metric, units, long name).
MAP_VARIABLES: Mapping[str, tuple[str, str, str]] = MappingProxyType({
    "J_H": ("mean_J_H", "1",
            "human's equilibrium horizon cost J_H*, mean over the updates (m^2 and rad^2 "
            "terms with dimensionless weights)"),
    "J_A": ("mean_J_A", "1", "automation's equilibrium horizon cost J_A*, mean over the updates"),
    "J_coop": ("mean_J_coop", "1", "cooperative cost (J_H + J_A)/2, mean over the updates"),
    "J_comp": ("mean_J_comp", "1", "competitive cost (J_H - J_A)/2, mean over the updates"),
    "min_clearance": ("min_clearance", "m",
                      "min |y| - (W_obs + W_ego)/2 alongside the obstacle (negative: collision)"),
    "collision": ("collision", "1", "a plant step overlaps the obstacle"),
    "max_abs_tau_t": ("max_abs_tau_t", "N m", "max |tau_T|, torque-sensor torque"),
    "rms_tau_t": ("rms_tau_t", "N m", "RMS of tau_T over the run"),
    "max_nash_gap": ("max_nash_gap", "1",
                     "max over the updates of the Nash gap max_i [J_i(U) - min_V J_i(V, U_-i)]"),
    "y_at_obstacle": ("y_at_obstacle", "m", "lateral position y at the plant step nearest X_obs"),
    "certified": ("certified", "1",
                  "1 when every update is certified (Nash gap <= 1e-6 max(1, |J|), KKT "
                  "residual <= 1e-6 rad; hsc_verify.sim.result.CERTIFY_TOLERANCE), else 0"),
})

#: Sign a variable takes at the mirror point (1 - w_HR, 1 - w_AR).
MIRRORED_SIGN: Mapping[str, float] = MappingProxyType(
    {k: (-1.0 if k == "y_at_obstacle" else 1.0) for k in MAP_VARIABLES})

_NAMES = tuple(MAP_VARIABLES)
#: Weight axes agree (with each other, or an axis with its mirror 1 - w) within this.
SYMMETRY_ATOL = 1e-12


def config_toml(cfg: Config) -> str:
    """The whole configuration as a TOML document (``None`` written as ``"none"``)."""
    lines: list[str] = []
    for sec, table in cfg.to_toml_dict().items():
        lines.append(f"[{sec}]")
        for k, v in table.items():
            lines.append(f"{k} = {_toml_value(v)}")
        lines.append("")
    return "\n".join(lines)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf") if v == v else "nan"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def config_attrs(cfg: Config) -> dict[str, Any]:
    """Flattened ``config.<key>`` attributes (NetCDF-safe: no None, no bool)."""
    out: dict[str, Any] = {}
    for k, v in cfg.values.items():
        if v is None:
            v = "none"
        elif isinstance(v, bool):
            v = "true" if v else "false"
        elif isinstance(v, tuple):
            v = np.asarray(v, dtype=float)
        out[f"config.{k}"] = v
    return out


def build_dataset(cfg: Config, modes: Sequence[str], w_hr: np.ndarray, w_ar: np.ndarray,
                  values: np.ndarray, meta: Mapping[str, Any] | None = None) -> xr.Dataset:
    """Assemble the map data set.

    Parameters
    ----------
    cfg
        The configuration of the runs (stored as ``config_toml`` and
        ``config.<key>`` attributes).
    modes, w_hr, w_ar
        Coordinates.
    values
        (mode, w_HR, w_AR, variable) in the order of :data:`MAP_VARIABLES`.
    meta
        Extra attributes (timing, backend, mirror use).

    Returns
    -------
    xarray.Dataset
        Variables of :data:`MAP_VARIABLES` on (``mode``, ``w_HR``, ``w_AR``)
        (``collision`` boolean), ``interaction_class`` on (``w_HR``, ``w_AR``)
        as int8 codes with CF ``flag_values``/``flag_meanings``.
    """
    import xarray as xr

    from .._version import __version__

    dims = ("mode", "w_HR", "w_AR")
    data_vars: dict[str, Any] = {}
    for k, name in enumerate(_NAMES):
        metric, units, long_name = MAP_VARIABLES[name]
        v = values[..., k]
        if name == "collision":
            v = v > 0.5
        data_vars[name] = xr.Variable(dims, v, {"units": units, "long_name": long_name,
                                                "metric": metric})
    eps = thresholds(cfg)
    codes = interaction_classes(w_hr, w_ar, **eps)
    data_vars["interaction_class"] = xr.Variable(
        ("w_HR", "w_AR"), codes,
        {"long_name": "interaction class of the paper's §3.1 (hsc_verify.maps.conventions)",
         "flag_values": np.arange(len(CLASSES), dtype=np.int8),
         "flag_meanings": " ".join(c.replace(" ", "_") for c in CLASSES),
         **{k: v for k, v in eps.items()}})
    coords = {
        "mode": ("mode", np.array(list(modes), dtype=object),
                 {"long_name": "interaction mode (automation impedance z_A = rho z_H)"}),
        "w_HR": ("w_HR", np.asarray(w_hr, float),
                 {"units": "1", "long_name": "human weight on the right path (w_HL = 1 - w_HR)"}),
        "w_AR": ("w_AR", np.asarray(w_ar, float),
                 {"units": "1",
                  "long_name": "automation weight on the right path (w_AL = 1 - w_AR)"}),
        "rho": ("mode", np.array([cfg[f"modes.{m}"] for m in modes], float),
                {"units": "1", "long_name": "impedance ratio k_A/k_H = b_A/b_H"}),
    }
    attrs: dict[str, Any] = {
        "title": "hsc_verify convention map",
        "Conventions": "CF-1.8",
        "hsc_verify_version": __version__,
        "description": ("One exact closed-loop run of the obstacle scenario per (mode, w_HR, "
                        "w_AR); w_iL = 1 - w_iR, w_itheta from the configuration. Costs, not "
                        "values: the paper's Fig. 4 plots V = -J."),
        "plant": "linear",
        "config_toml": config_toml(cfg),
    }
    attrs.update({k: v for k, v in (meta or {}).items()})
    attrs.update(config_attrs(cfg))
    return xr.Dataset(data_vars, coords, attrs)


def write_netcdf(ds: xr.Dataset, path: str | os.PathLike[str], engine: str | None = None
                 ) -> Path:
    """Write ``ds`` to ``path`` atomically (temporary file in the same directory, then rename).

    An interrupt or error leaves any previous file at ``path`` untouched and no
    temporary file behind. ``engine`` defaults to ``h5netcdf`` (else ``netcdf4``).

    Raises
    ------
    OSError
        The write failed; the HDF5 libraries' opaque ``RuntimeError`` ("NetCDF:
        HDF error") is turned into an :class:`OSError` naming the file, with
        ENOSPC when the file system has no space left.
    """
    if engine is None:
        engine = _default_engine()
    with atomic_path(path) as tmp:
        try:
            ds.to_netcdf(tmp, engine=engine)
        except RuntimeError as exc:
            raise _write_error(Path(path), exc) from exc
    return Path(path)


def _write_error(path: Path, exc: BaseException) -> OSError:
    import errno

    try:
        st = os.statvfs(path.parent)
        full = st.f_bavail * st.f_frsize < 1 << 20
    except OSError:
        full = False
    if full:
        return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
    return OSError(errno.EIO, f"NetCDF write failed ({str(exc)[:100]})", str(path))


def _default_engine() -> str:
    """``h5netcdf`` when it and h5py import, else ``netcdf4``."""
    try:
        import h5netcdf  # noqa: F401
        import h5py  # noqa: F401
    except ImportError:
        return "netcdf4"
    return "h5netcdf"


def open_map(path: str | os.PathLike[str]) -> xr.Dataset:
    """Load a map written by :func:`write_netcdf` into memory (file closed on return)."""
    import xarray as xr

    with xr.open_dataset(path) as ds:
        return ds.load()

