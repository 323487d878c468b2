"""The explorer's query strings: parsed and checked with the command line's rules.

``/api/simulate`` takes the options of ``hsc-verify simulate`` (``mode``,
``w_hr``, ``w_ar``, ``solver``, ``plant``, ``policy``, ``seed``), the
simulated driver's family and main deviations (``driver``, ``delay``,
``driver_k``, ``lag``: the ``--set`` keys of :data:`DRIVER_KEYS`; absent, the
configuration's, so that a query without them is today's run bit for bit) and
``/api/map`` those of ``hsc-verify map`` (``mode``, ``grid``). A value the
command line refuses is refused here with the same rule, as one line that
names the parameter and the value (e.g. ``w_hr = 2: must lie in [0, 1]``);
so is an unknown or repeated parameter. The server answers a refusal with
HTTP 400 and that line.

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
from ..config import MAX_GRID
from ..params import MODES
from ..sim.families import DriverFamily
from ..solvers.registry import solver_names

__all__ = [
    "DELAY_RANGE",
    "DRIVERS",
    "DRIVER_KEYS",
    "DRIVER_K_RANGE",
    "LAG_RANGE",
    "MapQuery",
    "QueryError",
    "SimulateQuery",
    "parse_map",
    "parse_progress",
    "parse_simulate",
]


class QueryError(ValueError):
    """A refused query; the message is one line naming parameter, value and rule."""


#: The driver families a query may pick (``replay`` needs a recording file: not offered).
DRIVERS: tuple[str, ...] = tuple(f.value for f in DriverFamily if f is not DriverFamily.REPLAY)
#: The configuration key each driver parameter of a query sets.
DRIVER_KEYS: dict[str, str] = {"driver": "driver.model", "delay": "perception.human.delay",
                               "driver_k": "driver.k", "lag": "driver.lag"}
#: ``delay``: the driver's reaction delay, s (a whole number of ``mpc.dt``).
DELAY_RANGE: tuple[float, float] = (0.0, 0.3)
#: ``driver_k``: the driver's arm stiffness in the plant, N m/rad.
DRIVER_K_RANGE: tuple[float, float] = (1.5, 4.5)
#: ``lag``: the two-point driver's neuromuscular lag, s.
LAG_RANGE: tuple[float, float] = (0.0, 0.3)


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
        Sensor-noise seed (``estimation.enabled`` only).
    driver
        A family of :data:`DRIVERS` (None: ``driver.model``).
    delay
        The driver's reaction delay ``perception.human.delay``, s.
    driver_k
        The driver's arm stiffness ``driver.k``, N m/rad.
    lag
        The two-point driver's lag ``driver.lag``, s (only with ``driver = two_point``).
    """

    mode: str = "neutral"
    w_hr: float | None = None
    w_ar: float | None = None
    solver: str = "exact"
    plant: str = "linear"
    policy: str | None = None
    seed: int | None = None
    driver: str | None = None
    delay: float | None = None
    driver_k: float | None = None
    lag: float | None = None

    def overrides(self) -> dict[str, Any]:
        """The configuration keys this run sets (:data:`DRIVER_KEYS`; none: the configuration's)."""
        return {key: getattr(self, name) for name, key in DRIVER_KEYS.items()
                if getattr(self, name) is not None}


@dataclass(frozen=True)
class MapQuery:
    """A convention map as ``hsc-verify map`` takes it: one mode, ``grid`` points per axis."""

    mode: str
    grid: int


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


def _delay(name: str, text: str, dt: float) -> float:
    """A delay in :data:`DELAY_RANGE`, a whole number of ``dt`` (the configuration's rule)."""
    v = _number(name, text, *DELAY_RANGE)
    d = v / dt
    if abs(d - round(d)) > 1e-9 * max(1.0, d):
        raise QueryError(f"{name} = {text}: must be a whole number of mpc.dt = {dt:g}")
    return v


def _driver(text: str) -> str:
    if text == DriverFamily.REPLAY:
        raise QueryError("driver = 'replay': needs a recording file, which the explorer does "
                         "not take (hsc-verify simulate --set driver.model=replay "
                         "--set driver.file=F)")
    return _choice("driver", text, DRIVERS)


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


#: The parameters of ``/api/simulate`` and ``/api/map``.
SIMULATE_PARAMS: tuple[str, ...] = ("mode", "w_hr", "w_ar", "solver", "plant", "policy", "seed",
                                    *DRIVER_KEYS)
MAP_PARAMS: tuple[str, ...] = ("mode", "grid")


def parse_simulate(qs: str, dt: float = 0.02) -> SimulateQuery:
    """The run of a ``/api/simulate`` query string (without the leading ``?``).

    Parameters
    ----------
    qs
        ``mode=M&w_hr=X&w_ar=Y[&solver=S][&plant=P][&policy=Q][&seed=N]``
        ``[&driver=D][&delay=S][&driver_k=K][&lag=S]``; an omitted parameter
        takes the command line's default (the configuration's driver).
    dt
        The configuration's ``mpc.dt``, s: ``delay`` is a whole number of it.

    Raises
    ------
    QueryError
        An unknown, repeated or refused parameter (one line).
    """
    p = _pairs(qs, SIMULATE_PARAMS)
    driver = None if "driver" not in p else _driver(p["driver"])
    if "lag" in p and driver != DriverFamily.TWO_POINT:
        raise QueryError(f"lag = {_show(p['lag'])}: only with driver=two_point")
    return SimulateQuery(
        mode=_choice("mode", p.get("mode", "neutral"), MODES),
        w_hr=None if "w_hr" not in p else _unit_interval("w_hr", p["w_hr"]),
        w_ar=None if "w_ar" not in p else _unit_interval("w_ar", p["w_ar"]),
        solver=_choice("solver", p.get("solver", "exact"), solver_names()),
        plant=_choice("plant", p.get("plant", "linear"), PLANTS),
        policy=None if "policy" not in p else _choice("policy", p["policy"], POLICY_NAMES),
        seed=None if "seed" not in p else _seed("seed", p["seed"]),
        driver=driver,
        delay=None if "delay" not in p else _delay("delay", p["delay"], dt),
        driver_k=None if "driver_k" not in p else _number("driver_k", p["driver_k"],
                                                          *DRIVER_K_RANGE),
        lag=None if "lag" not in p else _number("lag", p["lag"], *LAG_RANGE),
    )


def parse_map(qs: str) -> MapQuery:
    """The map of a ``/api/map`` query string: ``mode=M&grid=N`` (both required).

    Raises
    ------
    QueryError
        A missing, unknown, repeated or refused parameter (one line); the grid
        must lie in [2, :data:`hsc_verify.config.MAX_GRID`] as for ``map --grid``.
    """
    p = _pairs(qs, MAP_PARAMS)
    for name in MAP_PARAMS:
        if name not in p:
            raise QueryError(f"{name}: missing (expected mode=M&grid=N)")
    return MapQuery(mode=_choice("mode", p["mode"], MODES),
                    grid=_int_range("grid", p["grid"], 2, MAX_GRID))


def parse_progress(qs: str) -> MapQuery:
    """The map whose progress ``/api/map/progress`` reports (as :func:`parse_map`)."""
    return parse_map(qs)
