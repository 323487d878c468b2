"""Properties of a convention map (conventions.md properties 6 and 7, and its corners).

Each function reads a map data set (:func:`hsc_verify.maps.sweep.compute_map`)
and returns numbers; the report that judges them is
:mod:`hsc_verify.reports.reproduce`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .dataset import SYMMETRY_ATOL

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["corner_values", "duality_size", "role_swap_asymmetry"]


def _square(ds: xr.Dataset) -> None:
    a, b = ds["w_HR"].values, ds["w_AR"].values
    if a.shape != b.shape or not np.allclose(a, b, rtol=0.0, atol=SYMMETRY_ATOL):
        raise ValueError("role swaps need the same w_HR and w_AR axes")


def corner_values(ds: xr.Dataset, mode: str, var: str) -> dict[str, float]:
    """``var`` at the four corners, keyed ``"00"``, ``"11"`` (matched), ``"01"``, ``"10"``.

    The key is w_HR then w_AR; the axes must contain 0 and 1.
    """
    d = ds[var].sel(mode=mode)
    return {f"{a}{b}": float(d.sel(w_HR=float(a), w_AR=float(b), method="nearest"))
            for a, b in ((0, 0), (1, 1), (0, 1), (1, 0))}


def role_swap_asymmetry(ds: xr.Dataset, mode: str = "neutral") -> dict[str, float]:
    """Size of the role-swap asymmetry of one mode's map (conventions.md property 6).

    Returns
    -------
    dict
        ``coop`` = max |J_coop(a, b) - J_coop(b, a)| and ``comp`` =
        max |J_comp(a, b) + J_comp(b, a)|, both divided by max |J_coop| of the
        map (the cost scale; J_comp itself passes through zero), and ``scale``.
    """
    _square(ds)
    d = ds.sel(mode=mode)
    c, p = d["J_coop"].values, d["J_comp"].values
    s = float(np.nanmax(np.abs(c))) or 1.0
    return {"coop": float(np.nanmax(np.abs(c - c.T))) / s,
            "comp": float(np.nanmax(np.abs(p + p.T))) / s, "scale": s}


def duality_size(ds: xr.Dataset, first: str = "assistive", second: str = "active_safety"
                 ) -> dict[str, float]:
    """Size of the duality of two modes' maps with roles swapped (property 7).

    ``coop`` = max |J_coop(a, b) - J_coop'(b, a)|, ``comp`` =
    max |J_comp(a, b) + J_comp'(b, a)|, both divided by max |J_coop| of ``first``.
    """
    _square(ds)
    a, b = ds.sel(mode=first), ds.sel(mode=second)
    s = float(np.nanmax(np.abs(a["J_coop"].values))) or 1.0
    return {"coop": float(np.nanmax(np.abs(a["J_coop"].values - b["J_coop"].values.T))) / s,
            "comp": float(np.nanmax(np.abs(a["J_comp"].values + b["J_comp"].values.T))) / s,
            "scale": s}
