"""The conflict forms of conflicts.md as data, the study's metrics and its settings.

:data:`FORMS` is the table of conflicts.md: one :class:`Form` per conflict (the
agent in conflict, the configuration key its severity sets, the severities,
the first of them "no conflict"). :data:`METRICS` names the per-run metrics
the data set stores, with units. :class:`StudySettings` says what a study
runs (forms, severities, modes, policies) and where (the sweep engine's
backend). Nothing here runs anything: :mod:`~hsc_verify.studies.conflicts`
does.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..config import ConfigError
from ..params import MODES
from ..util.parallel import BACKENDS
from .tables import variables

__all__ = ["FORMS", "MAX_SEVERITIES", "METRICS", "STUDY_POLICIES", "Form", "StudySettings",
           "form_by_name"]


@dataclass(frozen=True)
class Form:
    """One conflict form of conflicts.md and its severities.

    Attributes
    ----------
    name
        Label of the ``conflict`` coordinate (``--forms``).
    title
        Human-readable name.
    agent
        ``"human"``, ``"automation"`` or ``"road"``.
    key
        The configuration key the severity sets.
    severities
        Its values, the first one "no conflict" (None: ``none``).
    unit
        Unit of the severity values (``""``: dimensionless).
    extra
        (key, value) pairs also set for every severity but the first (the
        disturbance's kind and window).
    """

    name: str
    title: str
    agent: str
    key: str
    severities: tuple[float | None, ...]
    unit: str = ""
    extra: tuple[tuple[str, Any], ...] = ()

    def overrides(self, i: int) -> dict[str, Any]:
        """The configuration keys of severity ``i``; ``{}`` (the base run) for ``i = 0``."""
        if i == 0:
            return {}
        return {self.key: self.severities[i], **dict(self.extra)}

    def value(self, i: int) -> float:
        """Severity ``i`` as a number (``none`` detection distance: inf; no such severity: NaN)."""
        if i >= len(self.severities):
            return math.nan
        v = self.severities[i]
        return math.inf if v is None else float(v)

    def label(self, i: int) -> str:
        """``"none"`` for severity 0, else its value and unit (``""``: no such severity)."""
        if i >= len(self.severities):
            return ""
        if i == 0:
            return "none"
        v = float(self.severities[i])  # type: ignore[arg-type]
        return f"{v:g} {self.unit}".strip()


FORMS: tuple[Form, ...] = (
    Form("narrow_perception", "narrow perception (too little input)", "automation",
         "perception.automation.offset_scale", (1.0, 0.75, 0.5, 0.25)),
    Form("wide_perception", "wide perception (too much input)", "automation",
         "perception.automation.offset_scale", (1.0, 1.25, 1.5)),
    Form("late_swerve", "late swerve", "automation", "perception.automation.x_shift",
         (0.0, 10.0, 20.0, 30.0), "m"),
    Form("early_swerve", "early swerve", "automation", "perception.automation.x_shift",
         (0.0, -10.0, -20.0, -30.0), "m"),
    Form("late_detection_automation", "late detection (automation)", "automation",
         "perception.automation.detect_distance", (None, 60.0, 40.0, 25.0), "m"),
    Form("late_detection_human", "late detection (human)", "human",
         "perception.human.detect_distance", (None, 60.0, 40.0, 25.0), "m"),
    Form("reaction_delay_human", "reaction delay (human)", "human", "perception.human.delay",
         (0.0, 0.2, 0.4, 0.8), "s"),
    Form("kick_back", "kick-back (shaft torque 0.3 s from t = 4 s)", "road",
         "disturbance.amplitude", (0.0, 2.0, 5.0, 10.0), "N m",
         (("disturbance.kind", "torque"), ("disturbance.start", 4.0),
          ("disturbance.duration", 0.3))),
    Form("crosswind_gust", "crosswind gust (1 s from t = 3.5 s)", "road",
         "disturbance.amplitude", (0.0, 1000.0, 2000.0, 4000.0), "N",
         (("disturbance.kind", "crosswind"), ("disturbance.start", 3.5),
          ("disturbance.duration", 1.0))),
)
#: Severities of the longest form (the ``severity`` dimension's full length).
MAX_SEVERITIES = max(len(f.severities) for f in FORMS)
#: The study's policies (adaptation.md, estimation.md).
STUDY_POLICIES: tuple[str, ...] = ("fixed", "rule", "ddpg", "infer", "robust")
#: Data variable -> (units, long name); the metric of the run of the same name.
METRICS: Mapping[str, tuple[str, str]] = variables("""
collision                [1]     1: a plant step overlaps the true obstacle, 0: none (NaN: no
                                 such severity)
min_clearance            [m]     min |y| - (W_obs + W_ego)/2 alongside the true obstacle
int_abs_tau_t            [N m s] integral of |tau_T| dt, torque-sensor (differential) torque
max_abs_tau_t            [N m]   max |tau_T|
rms_lat_err_human        [m]     RMS of y - r_H-bar, the human's preferred path as the human
                                 perceives it
final_w_AR               [1]     automation weight on the right path in force at the end
max_nash_gap             [1]     max over the updates of the Nash gap of the game as solved
detected_at_X_human      [m]     X at which the human first sees the obstacle (NaN: never or
                                 not reported)
detected_at_X_automation [m]     X at which the automation first sees the obstacle (NaN: never
                                 or not reported)
""")



def form_by_name(name: str) -> Form:
    """The form called ``name``.

    Raises
    ------
    ConfigError
        For an unknown name.
    """
    for f in FORMS:
        if f.name == name:
            return f
    raise ConfigError("--forms", name, "must be one of " + ", ".join(f.name for f in FORMS))


@dataclass(frozen=True)
class StudySettings:
    """What a conflict study runs, and where.

    Attributes
    ----------
    forms
        Form names (:data:`FORMS`), in order.
    severities
        Severity indices 0 .. 3 (0: no conflict), in order.
    modes
        Interaction modes.
    policies
        Policy names of :func:`hsc_verify.adapt.policies.make_policy`.
    w_hr
        The human's (and the automation's initial) weight on the right path.
    checkpoint
        DDPG checkpoint directory (None: ``models/ddpg_default``).
    backend, n_jobs, scheduler
        The sweep engine's backend, workers and Dask scheduler.
    """

    forms: tuple[str, ...] = tuple(f.name for f in FORMS)
    severities: tuple[int, ...] = tuple(range(MAX_SEVERITIES))
    modes: tuple[str, ...] = MODES
    policies: tuple[str, ...] = STUDY_POLICIES
    w_hr: float = 0.2
    checkpoint: str | None = None
    backend: str = "loky"
    n_jobs: int = -1
    scheduler: str | None = None

    def __post_init__(self) -> None:
        from ..adapt.policies import POLICY_NAMES

        for name, got, allowed in (("--forms", self.forms, [f.name for f in FORMS]),
                                   ("--modes", self.modes, MODES),
                                   ("--policies", self.policies, POLICY_NAMES),
                                   ("--severities", self.severities,
                                    range(MAX_SEVERITIES))):
            if not got:
                raise ConfigError(name, "", "must name at least one")
            for v in got:
                if v not in allowed:
                    raise ConfigError(name, v, "must be one of "
                                      + ", ".join(str(a) for a in allowed))
            if len(set(got)) != len(got):
                raise ConfigError(name, ",".join(map(str, got)), "must not repeat a value")
        if self.backend not in BACKENDS:
            raise ConfigError("--backend", self.backend,
                              "must be 'loky', 'dask' or 'sequential'")
        if not 0.0 <= self.w_hr <= 1.0:
            raise ConfigError("w_hr", self.w_hr, "must lie in [0, 1]")

    @property
    def form_objects(self) -> tuple[Form, ...]:
        """The selected :class:`Form` objects."""
        return tuple(form_by_name(n) for n in self.forms)
