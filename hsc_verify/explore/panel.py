"""The explorer's parameter panel: the configuration keys a researcher changes from the page.

Each :class:`PanelKey` is one key of the configuration, named as ``--set``
names it (``plant.v_x``), with the page's label, its unit and its group. A
query carries a changed key under that very name (``plant.v_x=15``); its
value is read as ``--set`` reads it (:func:`hsc_verify.config.parse_set`: a
TOML value, a bare word taken as a string) and checked by the configuration
itself (:meth:`hsc_verify.config.Config.with_values`: every key's rule and
the cross-key rules), so that the page refuses exactly what ``hsc-verify
simulate --set KEY=VALUE`` refuses, with the same line. The page's copy
command writes each changed key as ``--set KEY=VALUE``.

:func:`panel_info` describes the panel for ``/api/info``: per key its label,
unit, group, the configuration's description and current value, and the
options of a choice (a select on the page; numbers are typed).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any

from ..config import Config, ConfigError, parse_set
from ..config.rules import boolean
from ..config.schema import SCHEMA

__all__ = ["PANEL", "PANEL_KEYS", "PanelGroup", "PanelKey", "panel_info", "parse_value",
           "value_text"]


class PanelGroup(Enum):
    """The panel's groups; the value is the group's legend on the page."""

    SCENARIO = "Scenario"
    PERCEPTION = "Perception and delays"
    DISTURBANCE = "Road disturbance"
    ESTIMATION = "Sensors and estimation"
    DRIVER = "Simulated driver"


@dataclass(frozen=True)
class PanelKey:
    """One key of the panel.

    Attributes
    ----------
    key
        The configuration key (``--set`` form).
    label
        The page's name of it.
    unit
        Its unit as the page writes it ("" for none).
    group
        Its group.
    options
        The values a choice offers on the page (None: the rule's own options,
        or a typed value).
    labels
        The page's names of ``options`` (None: the values themselves).
    """

    key: str
    label: str
    unit: str
    group: PanelGroup
    options: tuple[str, ...] | None = None
    labels: tuple[str, ...] | None = None


_S, _P, _D, _E, _R = (PanelGroup.SCENARIO, PanelGroup.PERCEPTION, PanelGroup.DISTURBANCE,
                      PanelGroup.ESTIMATION, PanelGroup.DRIVER)

#: The panel, in the page's order.
PANEL: tuple[PanelKey, ...] = (
    PanelKey("plant.v_x", "speed", "m/s", _S),
    PanelKey("scenario.duration", "duration", "s", _S),
    PanelKey("mpc.prediction", "agents' prediction", "", _S),
    PanelKey("perception.human.delay", "human's reaction delay", "s, steps of mpc.dt", _P),
    PanelKey("perception.automation.delay", "automation's latency", "s, steps of mpc.dt", _P),
    PanelKey("perception.human.detect_distance", "human detects at", "m ahead, or none", _P),
    PanelKey("perception.automation.detect_distance", "automation detects at",
             "m ahead, or none", _P),
    PanelKey("perception.human.x_shift", "human's ramps shifted", "m (< 0: early)", _P),
    PanelKey("perception.automation.x_shift", "automation's ramps shifted", "m (< 0: early)",
             _P),
    PanelKey("disturbance.kind", "kind", "", _D),
    PanelKey("disturbance.amplitude", "amplitude", "N·m (torque) or N (crosswind)", _D),
    PanelKey("disturbance.start", "start", "s", _D),
    PanelKey("disturbance.duration", "duration", "s", _D),
    PanelKey("estimation.enabled", "sensors and filters", "", _E),
    PanelKey("sensors.sigma_tau", "torque-sensor noise σ", "N·m", _E),
    PanelKey("sensors.noise", "add the noise", "", _E),
    PanelKey("sensors.seed", "noise seed", "", _E),
    # replay needs a recording file, which a page does not take (the CLI does)
    PanelKey("driver.model", "family", "", _R, options=("game", "two_point"),
             labels=("game player (MPC)", "two-point (Salvucci & Gray)")),
    PanelKey("driver.k", "arm stiffness k", "N·m/rad, none: human.k", _R),
    PanelKey("driver.lag", "neuromuscular lag", "s, two-point only", _R),
    PanelKey("driver.intent_noise", "intent noise σ", "rad, game only", _R),
)
#: The keys of :data:`PANEL`.
PANEL_KEYS: frozenset[str] = frozenset(k.key for k in PANEL)


def value_text(value: Any) -> str:
    """A configuration value as ``--set`` writes it (``none``, ``true``, ``20``, ``0.1``)."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return format(value, ".12g")
    return str(value)


def parse_value(key: str, text: str) -> Any:
    """The value of ``key=text`` as ``--set`` reads it (not yet checked by the key's rule).

    Raises
    ------
    ConfigError
        Empty, or written with non-ASCII characters (TOML's numbers are ASCII;
        Python's :func:`float` would also read other scripts' digits).
    """
    if not text.isascii():
        raise ConfigError(key, text, "must be written in ASCII (as --set reads it)")
    return parse_set(f"{key}={text}")[1]


def _options(pk: PanelKey) -> list[str] | None:
    rule = SCHEMA[pk.key][0]
    if pk.options is not None:
        return list(pk.options)
    if rule is boolean:
        return ["true", "false"]
    opts = getattr(rule, "options", None)
    return None if opts is None else list(opts)


def panel_info(cfg: Config) -> list[Mapping[str, Any]]:
    """The panel for ``/api/info``: one object per key of :data:`PANEL`, in order."""
    return [{"key": pk.key, "label": pk.label, "unit": pk.unit, "group": pk.group.value,
             "help": SCHEMA[pk.key][1], "value": value_text(cfg[pk.key]),
             "options": _options(pk),
             "labels": None if pk.labels is None else list(pk.labels)} for pk in PANEL]
