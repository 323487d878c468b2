"""Fixtures of the map tests: one BLAS thread, the default 5 x 5 map (computed once)."""

from __future__ import annotations

import pytest
import xarray as xr

from hsc_verify.config import load_config
from hsc_verify.maps import compute_map
from hsc_verify.params import MODES
from hsc_verify.util.blas import blas_threads


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread():
    """Runs in this process with one BLAS thread (4x faster on 2 loaded cores)."""
    with blas_threads(1):
        yield


@pytest.fixture(scope="session")
def default_map5() -> xr.Dataset:
    """All modes, default parameters, 5 x 5 grid (0, 1/4, 1/2, 3/4, 1); mirror used."""
    with blas_threads(1):
        return compute_map(load_config(), MODES, 5, backend="sequential", mirror=True)
