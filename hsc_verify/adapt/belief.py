"""The intent filter run on the closed loop's decision windows (estimation.md).

One piece of code for every user of the belief about the human's w_HR: the
``infer`` policy (:class:`~hsc_verify.adapt.policies.InferPolicy`), the
learning environment (:class:`~hsc_verify.adapt.env.AdaptationEnv`, whose
observation carries the belief's summary) and the learned policy at
evaluation time (:class:`~hsc_verify.adapt.policies.DDPGPolicy`, which runs
its own filter).

At each decision :meth:`WindowBelief.update` assimilates the window just
measured (a :class:`~hsc_verify.sim.result.Window`): from the automation's
state estimate at the window's start (its twist from the torque sensor), the
window's path terms, the measured tau_T, the automation's weights in force
and, in the ``belief`` game, its applied moves theta_A. Only what the
automation measures and did is read (never the human's weights). With
estimation disabled the window carries the exact state and tau_T (the
likelihood still uses the nominal sigma_tau).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from ..estimate.intent import IntentEstimate, IntentFilter
from ..estimate.settings import IntentSettings
from ..estimate.window import WindowModel

__all__ = ["WindowBelief", "window_model"]


def window_model(setup: Any) -> WindowModel:
    """The :class:`~hsc_verify.estimate.window.WindowModel` of a Setup, built once."""
    return setup.derived("window_model", lambda: WindowModel.from_setup(setup))


class WindowBelief:
    """The intent filter of one automation, fed one decision window at a time.

    Parameters
    ----------
    settings
        The intent filter's settings (grid, pruning, drift, ``point``,
        sigma_tau); its ``automation_game`` is taken from each window (the
        window tells whether the automation played its belief).

    Attributes
    ----------
    estimates
        The :class:`~hsc_verify.estimate.intent.IntentEstimate` after every
        window of the current run.
    """

    def __init__(self, settings: IntentSettings | None = None) -> None:
        self.settings = IntentSettings() if settings is None else settings
        self._filter: IntentFilter | None = None
        self._key: tuple[int, str] | None = None
        self.estimates: list[IntentEstimate] = []

    def reset(self) -> None:
        """Back to the uniform prior; forget the estimates."""
        if self._filter is not None:
            self._filter.reset()
        self.estimates = []

    @property
    def estimate(self) -> IntentEstimate | None:
        """The last window's estimate (None before the first)."""
        return self.estimates[-1] if self.estimates else None

    def _filter_for(self, setup: Any, belief: bool) -> IntentFilter:
        game = "belief" if belief else "true"
        key = (id(setup), game)
        if self._filter is None or self._key != key:
            st = dataclasses.replace(self.settings, automation_game=game)
            self._filter, self._key = IntentFilter(window_model(setup), st), key
        return self._filter

    def update(self, win: Any, setup: Any) -> IntentEstimate:
        """Assimilate one window of a run of ``setup``; the first window of a run
        (``win.k0 == 0``) starts from the uniform prior.

        Parameters
        ----------
        win
            The :class:`~hsc_verify.sim.result.Window` just measured.
        setup
            The mode's :class:`~hsc_verify.sim.setup.Setup`.
        """
        filt = self._filter_for(setup, win.w_HR_belief is not None)
        if win.k0 == 0:
            self.reset()
        est = filt.update(win.x_start, win.tau_start, win.SG, win.tau_meas,
                          setup.automation(win.w_AR), win.moves[:, 1])
        self.estimates.append(est)
        return est
