"""A run's time histories as plain data: what the explorer plots and what is exported.

:func:`run_series` gives the samples of a :class:`~hsc_verify.sim.result.RunResult`
at every plant step (``max_points=None``, the export: ``simulate --json
--series``, ``simulate --csv``, the explorer's CSV and JSON downloads) or
min-max decimated for a plot (:func:`series_indices`: no peak is lost);
:func:`series_csv` writes the per-step columns as CSV. Floats are written with
Python's shortest round-trip repr, so a CSV and a JSON of the same run agree
to the last digit.

Units: t s, X and y m, tau_T N m, theta_H and theta_A rad, r_L and r_R m.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["SAMPLE_COLUMNS", "json_floats", "run_series", "series_csv", "series_indices"]

#: The per-plant-step columns of a series: (key, CSV header with the unit).
SAMPLE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("t", "t [s]"), ("X", "X [m]"), ("y", "y [m]"), ("tau_T", "tau_T [N m]"),
    ("theta_H", "theta_H [rad]"), ("theta_A", "theta_A [rad]"), ("r_L", "r_L [m]"),
    ("r_R", "r_R [m]"))


def json_floats(a: np.ndarray) -> list[float | None]:
    """A float array as a JSON-safe list (non-finite values become None)."""
    return [float(v) if math.isfinite(v) else None for v in np.asarray(a, float).tolist()]


def series_indices(n: int, spiky: np.ndarray, max_points: int | None) -> np.ndarray:
    """Samples to keep of ``n``: all (``max_points`` None), or min-max decimation.

    The samples are cut into buckets of ``step`` (about ``max_points / 3`` of
    them); of each the first sample and those where ``spiky`` (n,) is
    smallest and largest are kept, and the last sample of all.
    """
    if max_points is None:
        return np.arange(n)
    step = max(1, math.ceil(3 * n / max_points))
    if step == 1 or n == 0:
        return np.arange(n)
    starts = np.arange(0, n, step)
    pad = np.full(starts.size * step, np.nan)
    pad[:n] = spiky
    buckets = pad.reshape(starts.size, step)
    keep = np.concatenate([starts, starts + np.nanargmin(buckets, axis=1),
                           starts + np.nanargmax(buckets, axis=1), [n - 1]])
    return np.unique(keep)


def run_series(setup: Any, r: Any, max_points: int | None = None) -> dict[str, Any]:
    """The run's time histories: every plant step, or at most ``max_points`` samples.

    Returns ``samples`` and ``of`` (kept and all plant steps), the samples'
    columns of :data:`SAMPLE_COLUMNS` (the decimation of
    :func:`series_indices` on tau_T keeps its extremes), and per update
    ``t_update`` (s), ``w_AR``, ``J_H``, ``J_A``, ``nash_gap`` and ``kkt``
    (rad; None when not certified).
    """
    from ..scenario.obstacle import paths

    idx = series_indices(len(r.t), r.tau_T, max_points)
    X = r.X[idx]
    r_R, r_L = paths(setup.scenario, X)
    return {
        "samples": int(idx.size), "of": len(r.t),
        "t": json_floats(r.t[idx]), "X": json_floats(X), "y": json_floats(r.y[idx]),
        "tau_T": json_floats(r.tau_T[idx]),
        "theta_H": json_floats(r.intents[idx, 0]), "theta_A": json_floats(r.intents[idx, 1]),
        "r_L": json_floats(r_L), "r_R": json_floats(r_R),
        "t_update": json_floats(r.t_update), "w_AR": json_floats(r.w_AR),
        "J_H": json_floats(r.J[:, 0]), "J_A": json_floats(r.J[:, 1]),
        "nash_gap": json_floats(r.gap), "kkt": json_floats(r.kkt),
    }


def series_csv(series: dict[str, Any]) -> str:
    """The per-step columns of a series (:func:`run_series`) as CSV text.

    One header row (names with units), one row per sample; an empty field is
    a non-finite value (None in the JSON).
    """
    cols = [series[k] for k, _ in SAMPLE_COLUMNS]
    lines = [",".join(h for _, h in SAMPLE_COLUMNS)]
    for row in zip(*cols, strict=True):
        lines.append(",".join("" if v is None else repr(float(v)) for v in row))
    return "\n".join(lines) + "\n"
