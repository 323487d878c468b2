"""A recorded intent played back open loop (drivers.md, ``replay``).

``driver.file`` names a CSV with a header and the columns ``t`` (s,
increasing) and ``theta_H`` (rad); the intent applied over update j is the
trace linearly interpolated at t_j = j mpc.dt (held over the update like any
intent). It does not react to the vehicle. A file that is missing,
unreadable, not increasing in t, shorter than the run, or holds a non-finite
value is refused in one line naming the file and the row.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import ConfigError
from ..params import Weights
from .driver import Driver, DriverMove

__all__ = ["ReplayDriver", "ReplayTrace"]

#: The key that names the file in a refusal.
KEY = "driver.file"


@dataclass(frozen=True, eq=False)
class ReplayTrace:
    """A recorded intent trace: times t (s, increasing) and intents theta_H (rad)."""

    t: np.ndarray
    theta_H: np.ndarray
    source: str = ""

    @classmethod
    def read(cls, path: str | os.PathLike[str]) -> ReplayTrace:
        """The trace of a CSV file (module docstring).

        Raises
        ------
        ConfigError
            One line naming the file and, where one is at fault, the row (the
            header is row 1).
        """
        name = str(path)
        try:
            with open(path, newline="", encoding="utf-8") as fh:
                rows = list(csv.reader(fh))
        except FileNotFoundError:
            raise ConfigError(KEY, name, "no such file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(KEY, name, f"cannot be read ({type(exc).__name__})") from None
        except csv.Error as exc:
            raise ConfigError(KEY, name, f"is not a CSV file ({exc})") from None
        if not rows:
            raise ConfigError(KEY, name, "is empty: it needs a header t,theta_H and rows")
        head = [h.strip() for h in rows[0]]
        if "t" not in head or "theta_H" not in head:
            raise ConfigError(KEY, name, f"row 1: the header {','.join(head)!r} must name the "
                              "columns t and theta_H")
        it, ih = head.index("t"), head.index("theta_H")
        t, th = [], []
        for n, row in enumerate(rows[1:], start=2):
            if not row or all(not c.strip() for c in row):
                continue
            try:
                tv, hv = float(row[it]), float(row[ih])
            except (IndexError, ValueError):
                raise ConfigError(KEY, name, f"row {n}: {','.join(row)[:60]!r} is not two "
                                  "numbers t, theta_H") from None
            if not (math.isfinite(tv) and math.isfinite(hv)):
                raise ConfigError(KEY, name, f"row {n}: a non-finite value")
            if t and tv <= t[-1]:
                raise ConfigError(KEY, name, f"row {n}: t = {tv:g} s is not after the "
                                  f"previous row's {t[-1]:g} s (t must increase)")
            t.append(tv)
            th.append(hv)
        if len(t) < 2:
            raise ConfigError(KEY, name, "needs at least two rows of t, theta_H")
        return cls(np.array(t), np.array(th), name)

    def at(self, times: np.ndarray) -> np.ndarray:
        """The intent at ``times`` (s), linearly interpolated, rad.

        Raises
        ------
        ConfigError
            When a time lies outside the trace (it is shorter than the run).
        """
        times = np.asarray(times, float)
        lo, hi = float(times.min()), float(times.max())
        if lo < self.t[0] or hi > self.t[-1]:
            raise ConfigError(KEY, self.source or "trace", f"covers t = {self.t[0]:g} .. "
                              f"{self.t[-1]:g} s, shorter than the run's {lo:g} .. {hi:g} s")
        return np.interp(times, self.t, self.theta_H)


class ReplayDriver(Driver):
    """Plays a :class:`ReplayTrace` back at the updates t_j = j dt (module docstring).

    Parameters
    ----------
    trace
        The recorded intent.
    dt
        The game update period ``mpc.dt``, s.
    n_updates
        Updates of the run (the trace must cover t_j for all of them).
    """

    plays_game = False

    def __init__(self, trace: ReplayTrace, dt: float, n_updates: int) -> None:
        self.trace = trace
        self.dt = float(dt)
        self._theta = trace.at(np.arange(n_updates) * self.dt)

    @classmethod
    def from_file(cls, path: str | os.PathLike[str] | Path, dt: float,
                  n_updates: int) -> ReplayDriver:
        """The driver of a CSV file (refused in one line, :meth:`ReplayTrace.read`)."""
        return cls(ReplayTrace.read(path), dt, n_updates)

    def reset(self, n_updates: int, w_H: Weights) -> None:
        if n_updates > self._theta.size:
            self._theta = self.trace.at(np.arange(n_updates) * self.dt)

    def move(self, j: int, x: np.ndarray, X: float) -> DriverMove:
        return DriverMove(float(self._theta[j]))
