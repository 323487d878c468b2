"""Interaction classes of the paper's §3.1 (conventions.md).

With the maps' convention w_iL = 1 - w_iR, a human is *decided* when
|w_HR - w_HL| > eps_undecided; for a decided human the automation is

- **uncooperative** when |w_HR - w_AL| <= eps_comp (equivalently
  |w_HL - w_AR| <= eps_comp: both are |w_HR + w_AR - 1|);
- **undecided** when |w_AR - w_AL| <= eps_undecided;
- **cooperative** when |w_HR - w_AR| <= eps_coop (equivalently
  |w_HL - w_AL| <= eps_coop);
- **unclassified** otherwise.

An undecided human is its own class, ``"undecided human"``.

Precedence
----------
The three conditions can hold together when the thresholds are wide or the
human is only weakly decided (e.g. uncooperative and cooperative both hold
when |2 w_HR - 1| <= eps_comp + eps_coop). The first match in the order
uncooperative, undecided, cooperative wins. This is the order of the paper
and of conventions.md, and it is the conservative one: a point that is
within eps_comp of the opposite path is a potential conflict (the neutral
mode collides there), so it is never reported as benign; an automation that
is nearly indifferent between the paths is not reported as following the
human, because it does not commit to the human's path.

Boundaries: a distance within ``BOUNDARY_TOL`` (1e-9) of its threshold counts
as within it, so that grid points such as w_AR = 0.1 with eps = 0.1 are
classified as the exact arithmetic would classify them, not by rounding.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ..config import Config

__all__ = [
    "BOUNDARY_TOL",
    "CLASSES",
    "class_code",
    "interaction_class",
    "interaction_classes",
    "thresholds",
]

#: Every class, in precedence order after the human's own class; the index is
#: the integer code stored in the map data sets.
CLASSES: tuple[str, ...] = ("undecided human", "uncooperative", "undecided", "cooperative",
                            "unclassified")

#: Slack on every threshold comparison (dimensionless weights).
BOUNDARY_TOL = 1e-9


def _check(name: str, v: float, lo: float, hi: float | None) -> float:
    v = float(v)
    if not math.isfinite(v) or v < lo or (hi is not None and v > hi):
        rng = f"[{lo:g}, {hi:g}]" if hi is not None else f">= {lo:g}"
        raise ValueError(f"{name} = {v}: must be finite and {rng}")
    return v


def interaction_class(w_HR: float, w_AR: float, eps_undecided: float, eps_comp: float,
                      eps_coop: float) -> str:
    """The interaction class of a weight pair under the maps' convention.

    Parameters
    ----------
    w_HR, w_AR
        Human's and automation's weights on the right path, in [0, 1]
        (w_HL = 1 - w_HR, w_AL = 1 - w_AR); dimensionless.
    eps_undecided, eps_comp, eps_coop
        Design thresholds (>= 0, dimensionless), config keys
        ``map.eps_undecided``, ``map.eps_comp``, ``map.eps_coop``.

    Returns
    -------
    str
        One of :data:`CLASSES`: ``"undecided human"``, ``"uncooperative"``,
        ``"undecided"``, ``"cooperative"`` or ``"unclassified"`` (first match in
        this order, see the module docstring for why).

    Raises
    ------
    ValueError
        A weight outside [0, 1] or a negative or non-finite threshold.
    """
    w_HR = _check("w_HR", w_HR, 0.0, 1.0)
    w_AR = _check("w_AR", w_AR, 0.0, 1.0)
    e_u = _check("eps_undecided", eps_undecided, 0.0, None) + BOUNDARY_TOL
    e_comp = _check("eps_comp", eps_comp, 0.0, None) + BOUNDARY_TOL
    e_coop = _check("eps_coop", eps_coop, 0.0, None) + BOUNDARY_TOL
    w_HL, w_AL = 1.0 - w_HR, 1.0 - w_AR
    if abs(w_HR - w_HL) <= e_u:
        return "undecided human"
    if abs(w_HR - w_AL) <= e_comp or abs(w_HL - w_AR) <= e_comp:
        return "uncooperative"
    if abs(w_AR - w_AL) <= e_u:
        return "undecided"
    if abs(w_HR - w_AR) <= e_coop or abs(w_HL - w_AL) <= e_coop:
        return "cooperative"
    return "unclassified"


def class_code(name: str) -> int:
    """Integer code of a class name (its index in :data:`CLASSES`)."""
    return CLASSES.index(name)


def interaction_classes(w_HR: np.ndarray, w_AR: np.ndarray, eps_undecided: float,
                        eps_comp: float, eps_coop: float) -> np.ndarray:
    """Class codes (int8, indices into :data:`CLASSES`) on the grid w_HR x w_AR.

    Parameters
    ----------
    w_HR, w_AR
        1-D weight axes in [0, 1]; the result has shape (len(w_HR), len(w_AR)).
    eps_undecided, eps_comp, eps_coop
        As in :func:`interaction_class`.
    """
    out = np.empty((len(w_HR), len(w_AR)), dtype=np.int8)
    for i, a in enumerate(np.asarray(w_HR, float)):
        for j, b in enumerate(np.asarray(w_AR, float)):
            out[i, j] = class_code(interaction_class(a, b, eps_undecided, eps_comp, eps_coop))
    return out


def thresholds(cfg: Config | Mapping[str, Any]) -> dict[str, float]:
    """A configuration's thresholds ``map.eps_*`` as keywords of :func:`interaction_class`."""
    return {"eps_undecided": float(cfg["map.eps_undecided"]),
            "eps_comp": float(cfg["map.eps_comp"]),
            "eps_coop": float(cfg["map.eps_coop"])}
