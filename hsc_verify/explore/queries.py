"""The explorer's query strings: parsed and checked with the command line's rules.

``/api/simulate`` takes the options of ``hsc-verify simulate`` (``mode``,
``w_hr``, ``w_ar``, ``solver``, ``plant``, ``policy``, ``seed``) and any key of
the parameter panel under its configuration name
(:data:`~hsc_verify.explore.panel.PANEL_KEYS`, e.g. ``plant.v_x=15``,
``driver.model=two_point``), read and checked as ``--set`` reads and checks it
(:mod:`hsc_verify.explore.panel`); ``/api/map`` takes those of ``hsc-verify
map`` (``mode``, ``grid``) and the same panel keys. A value the command line
refuses is refused here with the same rule, as one line that names the
parameter and the value (e.g. ``w_hr = 2: must lie in [0, 1]``,
``plant.v_x = -1: must lie in [0.1, 100]``); so is an unknown or repeated
parameter. The server answers a refusal with HTTP 400 and that line.

A number is ASCII: Python's :func:`float` and :func:`int` also read other
scripts' digits (fullwidth ``０.５``, Arabic-Indic ``٠.٥``), which the command
line's ``--set`` (TOML) refuses; a query does too, naming the rule (``w_hr =
'０.５': must be a number (ASCII digits only)``), so that a link means the same
run to every reader.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qsl

from ..adapt.policies import POLICY_NAMES
from ..api import PLANTS
from ..config import MAX_GRID, Config, ConfigError
from ..maps.sweep import check_map_config
from ..params import MODES
from ..solvers.registry import solver_names
from .panel import PANEL, parse_value

__all__ = [
    "MapQuery",
    "QueryError",
    "Sets",
    "SimulateQuery",
    "parse_map",
    "parse_progress",
    "parse_simulate",
]

#: Panel keys a query changes, as sorted (key, typed value) pairs (hashable: a cache key).
Sets = tuple[tuple[str, Any], ...]


class QueryError(ValueError):
    """A refused query; the message is one line naming parameter, value and rule."""


@dataclass(frozen=True)
class SimulateQuery:
    """One run as ``hsc-verify simulate`` takes it (None: the configuration's default).

    Attributes
    ----------
    mode
        Interaction mode.
    w_hr, w_ar
        Human's and automation's (initial) weights on the right path, in [0, 1].
    solver, plant
        Names of :func:`hsc_verify.solvers.registry.solver_names` and
        :data:`hsc_verify.api.PLANTS`.
    policy
        A name of :data:`hsc_verify.adapt.policies.POLICY_NAMES` (None: ``adapt.policy``).
    seed
        Sensor-noise seed (``estimation.enabled`` only; ``simulate --seed``).
    sets
        The panel keys the run changes (:data:`Sets`; empty: the server's configuration).
    """

    mode: str = "neutral"
    w_hr: float | None = None
    w_ar: float | None = None
    solver: str = "exact"
    plant: str = "linear"
    policy: str | None = None
    seed: int | None = None
    sets: Sets = ()


@dataclass(frozen=True)
class MapQuery:
    """A convention map as ``hsc-verify map`` takes it: one mode, ``grid`` points per
    axis, with the panel keys ``sets`` changed."""

    mode: str
    grid: int
    sets: Sets = ()


def _show(text: str) -> str:
    return repr(text)


def _pairs(qs: str, allowed: tuple[str, ...]) -> dict[str, str]:
    """The query's parameters; an unknown or repeated one is refused."""
    try:
        pairs = parse_qsl(qs, keep_blank_values=True, strict_parsing=False,
                          errors="strict", max_num_fields=2 * len(allowed))
    except (ValueError, UnicodeDecodeError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise QueryError(f"malformed query string: {reason}") from None
    out: dict[str, str] = {}
    for key, value in pairs:
        if key not in allowed:
            raise QueryError(f"{_show(key)}: unknown parameter (expected "
                             + ", ".join(allowed) + ")")
        if key in out:
            raise QueryError(f"{key}: given more than once")
        out[key] = value
    return out


def _choice(name: str, text: str, options: tuple[str, ...]) -> str:
    if text not in options:
        raise QueryError(f"{name} = {_show(text)}: must be one of "
                         + ", ".join(map(repr, options)))
    return text


def _ascii(name: str, text: str, what: str) -> None:
    """Refuse a number written with non-ASCII characters (module docstring)."""
    if not text.isascii():
        raise QueryError(f"{name} = {_show(text)}: must be {what} (ASCII digits only)")


def _number(name: str, text: str, lo: float, hi: float) -> float:
    """A number in [lo, hi]."""
    _ascii(name, text, "a number")
    try:
        v = float(text)
    except ValueError:
        raise QueryError(f"{name} = {_show(text)}: must be a number") from None
    if not (lo <= v <= hi):  # also refuses nan
        raise QueryError(f"{name} = {text}: must lie in [{lo:g}, {hi:g}]")
    return v


def _unit_interval(name: str, text: str) -> float:
    """A weight in [0, 1] (the rule of ``simulate --w-hr``)."""
    return _number(name, text, 0.0, 1.0)


def _int_range(name: str, text: str, lo: int, hi: int) -> int:
    """An integer in [lo, hi] (the rule of ``map --grid``)."""
    _ascii(name, text, "an integer")
    try:
        v = int(text)
    except ValueError:
        raise QueryError(f"{name} = {_show(text)}: must be an integer") from None
    if not lo <= v <= hi:
        raise QueryError(f"{name} = {text}: must lie in [{lo}, {hi}]")
    return v


def _seed(name: str, text: str) -> int:
    """A sensor-noise seed in [0, 2^32) (the rule of ``simulate --seed``)."""
    _ascii(name, text, "an integer")
    try:
        v = int(text)
    except ValueError:
        raise QueryError(f"{name} = {_show(text)}: must be an integer") from None
    if not 0 <= v < 2**32:
        raise QueryError(f"{name} = {text}: must lie in [0, 2^32)")
    return v


def _sets(p: dict[str, str], cfg: Config | None) -> Sets:
    """The panel keys of query ``p``, read as ``--set`` reads them and (``cfg`` given) checked
    by the configuration with all of them applied; sorted by key."""
    sets: dict[str, Any] = {}
    for key in (pk.key for pk in PANEL):  # the panel's order: the first refusal is the first
        if key in p:
            if key == "driver.model" and p[key] == "replay":
                raise QueryError("driver.model = 'replay': needs a recording file, which the "
                                 "explorer does not take (hsc-verify simulate --set "
                                 "driver.model=replay --set driver.file=F)")
            try:
                value = parse_value(key, p[key])
            except ConfigError as exc:
                raise QueryError(str(exc)) from None
            sets[key] = tuple(value) if isinstance(value, list) else value  # hashable
    if sets and cfg is not None:
        try:
            cfg.with_values(sets)
        except ConfigError as exc:
            raise QueryError(str(exc).splitlines()[0]) from None
    return tuple(sorted(sets.items()))


#: The parameters of ``/api/simulate`` and ``/api/map`` (and any key of the panel).
SIMULATE_PARAMS: tuple[str, ...] = ("mode", "w_hr", "w_ar", "solver", "plant", "policy", "seed")
MAP_PARAMS: tuple[str, ...] = ("mode", "grid")
_PANEL_PARAMS: tuple[str, ...] = tuple(pk.key for pk in PANEL)


def parse_simulate(qs: str, cfg: Config | None = None) -> SimulateQuery:
    """The run of a ``/api/simulate`` query string (without the leading ``?``).

    Parameters
    ----------
    qs
        ``mode=M&w_hr=X&w_ar=Y[&solver=S][&plant=P][&policy=Q][&seed=N]``
        ``[&KEY=VALUE...]`` with KEY a panel key
        (:data:`~hsc_verify.explore.panel.PANEL_KEYS`); an omitted parameter
        takes the command line's default (the configuration's value).
    cfg
        The server's configuration: the panel keys are checked against it
        (the rules of ``--set``, the cross-key ones included); None: each is
        only read (the worker checks them when it builds the run).

    Raises
    ------
    QueryError
        An unknown, repeated or refused parameter (one line).
    """
    p = _pairs(qs, SIMULATE_PARAMS + _PANEL_PARAMS)
    return SimulateQuery(
        mode=_choice("mode", p.get("mode", "neutral"), MODES),
        w_hr=None if "w_hr" not in p else _unit_interval("w_hr", p["w_hr"]),
        w_ar=None if "w_ar" not in p else _unit_interval("w_ar", p["w_ar"]),
        solver=_choice("solver", p.get("solver", "exact"), solver_names()),
        plant=_choice("plant", p.get("plant", "linear"), PLANTS),
        policy=None if "policy" not in p else _choice("policy", p["policy"], POLICY_NAMES),
        seed=None if "seed" not in p else _seed("seed", p["seed"]),
        sets=_sets(p, cfg),
    )


def parse_map(qs: str, cfg: Config | None = None) -> MapQuery:
    """The map of a ``/api/map`` query string: ``mode=M&grid=N`` (both required) and any
    panel keys (as :func:`parse_simulate`).

    Raises
    ------
    QueryError
        A missing, unknown, repeated or refused parameter (one line); the grid
        must lie in [2, :data:`hsc_verify.config.MAX_GRID`] as for ``map --grid``,
        and the configuration one a map runs
        (:func:`~hsc_verify.maps.sweep.check_map_config`).
    """
    p = _pairs(qs, MAP_PARAMS + _PANEL_PARAMS)
    for name in MAP_PARAMS:
        if name not in p:
            raise QueryError(f"{name}: missing (expected mode=M&grid=N)")
    q = MapQuery(mode=_choice("mode", p["mode"], MODES),
                 grid=_int_range("grid", p["grid"], 2, MAX_GRID), sets=_sets(p, cfg))
    if cfg is not None:
        try:
            check_map_config(cfg.with_values(dict(q.sets)))
        except ConfigError as exc:
            raise QueryError(str(exc)) from None
    return q


def parse_progress(qs: str, cfg: Config | None = None) -> MapQuery:
    """The map whose progress ``/api/map/progress`` reports (as :func:`parse_map`)."""
    return parse_map(qs, cfg)
