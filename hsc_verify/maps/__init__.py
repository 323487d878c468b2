"""Convention maps (conventions.md): interaction classes, the sweep, its data set, properties.

- :mod:`~hsc_verify.maps.conventions`: the interaction classes of the paper's §3.1;
- :mod:`~hsc_verify.maps.sweep`: the weight grid, one run per map point, the backends;
- :mod:`~hsc_verify.maps.dataset`: the :class:`xarray.Dataset` and its NetCDF file;
- :mod:`~hsc_verify.maps.properties`: corners, role-swap asymmetry, duality.

Nothing here draws: the figures and ``hsc-verify map`` are in
:mod:`hsc_verify.reports.maps`.
"""

from __future__ import annotations

from .conventions import CLASSES as CLASSES
from .conventions import interaction_class as interaction_class
from .conventions import interaction_classes as interaction_classes
from .conventions import thresholds as thresholds
from .dataset import MAP_VARIABLES as MAP_VARIABLES
from .dataset import MIRRORED_SIGN as MIRRORED_SIGN
from .dataset import build_dataset as build_dataset
from .dataset import config_attrs as config_attrs
from .dataset import config_toml as config_toml
from .dataset import open_map as open_map
from .dataset import write_netcdf as write_netcdf
from .properties import corner_values as corner_values
from .properties import duality_size as duality_size
from .properties import role_swap_asymmetry as role_swap_asymmetry
from .sweep import compute_map as compute_map
from .sweep import run_row as run_row
from .sweep import weight_grid as weight_grid

__all__ = [
    "CLASSES",
    "MAP_VARIABLES",
    "MIRRORED_SIGN",
    "build_dataset",
    "compute_map",
    "config_attrs",
    "config_toml",
    "corner_values",
    "duality_size",
    "interaction_class",
    "interaction_classes",
    "open_map",
    "role_swap_asymmetry",
    "run_row",
    "thresholds",
    "weight_grid",
    "write_netcdf",
]
