"""Configuration: the key schema, TOML loading, ``--set`` overrides, validation.

Every parameter has a dotted key (``plant.m``, ``mpc.theta_max``...) named as in
the specification (:mod:`.schema`, with the rules of :mod:`.rules`). A
configuration is built from ``models/default.toml``, optionally a user file
over it, then ``--set KEY=VALUE`` overrides, and is validated as a whole
before any computation. A refusal raises :class:`ConfigError` (:mod:`.errors`),
whose message is one line naming key, value and rule.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

from .errors import MAX_SHOWN, ConfigError
from .schema import MAX_GRID, SCHEMA

__all__ = [
    "MAX_GRID",
    "MAX_SHOWN",
    "RUN_MEMORY_BUDGET",
    "SCHEMA",
    "Config",
    "ConfigError",
    "load_config",
    "models_dir",
    "parse_set",
    "run_memory_bytes",
    "shown_path",
]


def models_dir() -> Path:
    """Directory holding ``default.toml`` and the presets.

    ``HSC_VERIFY_MODELS`` overrides; otherwise ``models/`` beside the package.
    """
    env = os.environ.get("HSC_VERIFY_MODELS")
    if env:
        if not Path(env).is_dir():
            raise ConfigError("HSC_VERIFY_MODELS", env, "is not a directory (it must hold "
                              "default.toml and the presets; unset it for the package's models/)")
        return Path(env)
    return Path(__file__).resolve().parent.parent.parent / "models"


def shown_path(path: str | os.PathLike[str]) -> str:
    """A checkpoint or model path as a report shows it: relative to the repository when it
    lies under the directory holding ``models/`` (no machine paths in committed reports),
    else as given."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(models_dir().resolve().parent))
    except ValueError:
        return str(path)


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


#: The largest configuration file read, bytes (the defaults file is about
#: 10 kB): a larger one is refused before it is read, so that ``--config
#: /dev/zero`` or a huge file cannot exhaust memory.
MAX_CONFIG_BYTES = 1 << 20

_BOM = b"\xef\xbb\xbf"


def _read_toml(path: Path, key: str = "--config") -> dict[str, Any]:
    import stat

    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ConfigError(key, str(path), "file not found") from None
    except OSError as exc:
        raise ConfigError(key, str(path), f"cannot be read ({exc.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise ConfigError(key, str(path), "is a directory, not a TOML file")
    if not stat.S_ISREG(st.st_mode):  # a FIFO would block, a device never end
        kind = next((name for test, name in ((stat.S_ISFIFO, "a FIFO"),
                                             (stat.S_ISCHR, "a character device"),
                                             (stat.S_ISBLK, "a block device"),
                                             (stat.S_ISSOCK, "a socket"))
                     if test(st.st_mode)), "not a regular file")
        raise ConfigError(key, str(path), f"is {kind}, not a TOML file (only regular files "
                          "are read)")
    if st.st_size > MAX_CONFIG_BYTES:
        raise ConfigError(key, str(path), f"is {st.st_size} bytes, above the limit of "
                          f"{MAX_CONFIG_BYTES} bytes for a configuration file")
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(key, str(path), f"cannot be read ({exc.strerror})") from None
    if len(data) > MAX_CONFIG_BYTES:  # it grew while being read
        raise ConfigError(key, str(path), f"is above the limit of {MAX_CONFIG_BYTES} bytes "
                          "for a configuration file")
    if data.startswith(_BOM):
        raise ConfigError(key, str(path), "starts with a UTF-8 byte-order mark (BOM), which "
                          "TOML does not allow: save it as UTF-8 without BOM")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(key, str(path), "not UTF-8 text (TOML must be UTF-8)") from None
    try:
        return _flatten(tomllib.loads(text))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(key, str(path), f"not valid TOML ({exc})") from None
    except ValueError as exc:  # e.g. an integer beyond Python's digit limit
        raise ConfigError(key, str(path), f"not readable as TOML ({str(exc)[:120]})") from None


def parse_set(item: str) -> tuple[str, Any]:
    """Parse one ``KEY=VALUE`` override; the value is read as a TOML value.

    A value that is not valid TOML (``none``, ``trail``) is taken as a string.
    """
    if "=" not in item:
        raise ConfigError("--set", item, "must have the form KEY=VALUE")
    key, text = item.split("=", 1)
    key = key.strip()
    text = text.strip()
    if not key:
        raise ConfigError("--set", item, "a key is required before '='")
    if not text:
        raise ConfigError(key, text, "a value is required after '='")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    except ValueError:  # an integer of more digits than Python converts (4300)
        raise ConfigError(key, text, "is not a number in range (too many digits)") from None
    return key, value


@dataclass(frozen=True)
class Config:
    """A validated, immutable configuration: dotted key -> value."""

    values: Mapping[str, Any]

    def __getitem__(self, key: str) -> Any:
        return self.values[key]

    def section(self, name: str) -> dict[str, Any]:
        """The keys of one section without the prefix."""
        p = name + "."
        return {k[len(p):]: v for k, v in self.values.items() if k.startswith(p)}

    def replace(self, **updates: Any) -> Config:
        """A new validated configuration with keys given as ``plant__m=...``."""
        return self.with_values({k.replace("__", "."): v for k, v in updates.items()})

    def with_values(self, updates: Mapping[str, Any]) -> Config:
        merged = dict(self.values)
        for k, v in updates.items():
            if k not in SCHEMA:
                raise ConfigError(k, v, "unknown key")
            merged[k] = v
        return validate(merged)

    def to_toml_dict(self) -> dict[str, dict[str, Any]]:
        """Nested dict for writing back as TOML or attributes (None -> 'none')."""
        out: dict[str, dict[str, Any]] = {}
        for k, v in self.values.items():
            sec, name = k.split(".", 1)
            out.setdefault(sec, {})[name] = "none" if v is None else (
                list(v) if isinstance(v, tuple) else v)
        return out


def validate(raw: Mapping[str, Any]) -> Config:
    """Check every key and value and the cross-key rules; return a :class:`Config`."""
    values: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in SCHEMA:
            raise ConfigError(key, value, "unknown key")
        values[key] = SCHEMA[key][0](key, value)
    missing = [k for k in SCHEMA if k not in values]
    if missing:
        raise ConfigError(missing[0], None, "missing (the defaults file is incomplete)")
    _cross_checks(values)
    return Config(MappingProxyType(values))


#: Memory budget of one run, bytes. Its arrays (time histories, per-update
#: data, the horizon game, the plant's block matrices; :func:`run_memory_bytes`)
#: must fit: 4 GiB, so that a map or study with one run per core of this
#: 2-core, 24 GiB machine stays well inside it.
RUN_MEMORY_BUDGET = 4 * 2**30

#: Lateral states of the plant (``plant.linear.NX``; the configuration sits
#: below the plant, a test checks that they agree).
_NX = 8


def run_memory_bytes(v: Mapping[str, Any]) -> tuple[int, str]:
    """Estimated peak memory of one run from its sizes, bytes, and the key that dominates it.

    Counts 8-byte floats: per plant step the states, position, torque,
    intents and times (about three copies: the run, its result, the metrics);
    per update the state, right-hand side, solution, path terms and shapes
    (two copies); the horizon game's impulse-response stack (N_p^2 x 2) and
    matrices; and the plant's block matrices over one update (including the
    disturbance response, steps_per_update^2 x 2 NX).
    """
    n_steps = round(v["scenario.duration"] / v["mpc.sim_dt"])
    spu = max(1, round(v["mpc.dt"] / v["mpc.sim_dt"]))
    n_upd = n_steps // spu
    Np, Nc = v["mpc.n_predict"], v["mpc.n_control"]
    parts = {
        "scenario.duration": 3 * n_steps * (_NX + 6) + 2 * n_upd * (2 * _NX + 12 * Nc + 3 * Np + 8),
        "mpc.n_predict": 2 * Np * Np + Np * (_NX + 6 * Nc) + 8 * Nc * Nc,
        "mpc.dt": 3 * spu * _NX * (_NX + 4) + 2 * spu * spu * _NX,
    }
    key = max(parts, key=lambda k: parts[k])
    return 8 * sum(parts.values()), key


#: The impedance-ratio keys, and the physical ranges of the impedances they
#: derive (those of ``human.k`` and ``human.b``, which the automation's obey too).
MODE_KEYS = ("modes.assistive", "modes.neutral", "modes.active_safety")
_IMPEDANCE_RANGE = {"k": (1e-6, 1e6), "b": (0.0, 1e6)}


def _ratio_is_integer(a: float, b: float) -> bool:
    r = a / b
    return round(r) >= 1 and abs(r - round(r)) <= 1e-9 * max(1.0, r)


def _cross_checks(v: dict[str, Any]) -> None:
    if v["mpc.n_predict"] % v["mpc.n_control"] != 0:
        raise ConfigError("mpc.n_control", v["mpc.n_control"],
                          f"must divide mpc.n_predict = {v['mpc.n_predict']}")
    if not _ratio_is_integer(v["mpc.dt"], v["mpc.sim_dt"]):
        raise ConfigError("mpc.sim_dt", v["mpc.sim_dt"],
                          f"must divide mpc.dt = {v['mpc.dt']:g} a whole number of times")
    if not _ratio_is_integer(v["scenario.duration"], v["mpc.dt"]):
        raise ConfigError("scenario.duration", v["scenario.duration"],
                          f"must be a whole number of mpc.dt = {v['mpc.dt']:g}")
    need, key = run_memory_bytes(v)
    if need > RUN_MEMORY_BUDGET:
        n_steps = round(v["scenario.duration"] / v["mpc.sim_dt"])
        raise ConfigError(key, v[key], f"the run would need about {need / 2**30:.3g} GiB"
                          f" ({n_steps:.4g} plant steps of mpc.sim_dt = {v['mpc.sim_dt']:g} s,"
                          f" N_p = {v['mpc.n_predict']}), above the"
                          f" {RUN_MEMORY_BUDGET / 2**30:g} GiB budget of one run")
    for mode in MODE_KEYS:  # the derived automation impedance, named by the key that set it
        for part, unit in (("k", "N m/rad"), ("b", "N m s/rad")):
            z = v[f"human.{part}"] * v[mode]
            lo, hi = _IMPEDANCE_RANGE[part]
            if not lo <= z <= hi:
                raise ConfigError(mode, v[mode], f"gives the automation an impedance "
                                  f"{part}_A = rho human.{part} = {z:g} {unit}, outside its "
                                  f"physical range [{lo:g}, {hi:g}]")
    if v["scenario.ramp_up"][1] > v["scenario.ramp_down"][0]:
        raise ConfigError("scenario.ramp_down", list(v["scenario.ramp_down"]),
                          "must start at or after the end of scenario.ramp_up")
    if v["adapt.hold_steps"] % round(v["mpc.dt"] / v["mpc.sim_dt"]) != 0:
        raise ConfigError("adapt.hold_steps", v["adapt.hold_steps"],
                          "must be a whole number of game updates (mpc.dt / mpc.sim_dt)")
    for agent in ("human", "automation"):
        key = f"perception.{agent}.delay"
        d = v[key] / v["mpc.dt"]
        if abs(d - round(d)) > 1e-9 * max(1.0, d):
            raise ConfigError(key, v[key], f"must be a whole number of mpc.dt = {v['mpc.dt']:g}")
    if v["driver.n_predict"] is not None:
        block = v["mpc.n_predict"] // v["mpc.n_control"]
        if v["driver.n_predict"] % block:
            raise ConfigError("driver.n_predict", v["driver.n_predict"], "must be a multiple of "
                              f"mpc.n_predict / mpc.n_control = {block} (steps per move)")
    if v["mpc.prediction"] == "nonlinear":
        _nonlinear_prediction_checks(v)
    if v["estimation.prune_nats"] is not None and v["estimation.confidence"]:
        raise ConfigError("estimation.prune_nats", v["estimation.prune_nats"],
                          "must be 'none' when estimation.confidence = true (the stubborn "
                          "mixing keeps every hypothesis)")
    if (v["adapt.action"] == "robust_residual") != (v["adapt.observation"] == "robust"):
        raise ConfigError("adapt.action", v["adapt.action"], "robust_residual goes with "
                          "adapt.observation = 'robust' and only with it (the weight it moves "
                          "is the robust policy's, which that observation carries)")
    if v["adapt.action_l2"] > 0 and v["adapt.action"] == "absolute":
        raise ConfigError("adapt.action_l2", v["adapt.action_l2"], "needs a residual action "
                          "(with 'absolute' it would pull w_AR itself towards 0)")
    if v["estimation.prune_nats"] is not None and v["estimation.drift"] > 0:
        raise ConfigError("estimation.prune_nats", v["estimation.prune_nats"],
                          f"must be 'none' when estimation.drift = {v['estimation.drift']:g} > 0"
                          " (pruned hypotheses never return)")


def _nonlinear_prediction_checks(v: dict[str, Any]) -> None:
    """The combinations the nonlinear-prediction game does not model (one line each)."""
    if v["estimation.enabled"]:
        raise ConfigError("mpc.prediction", "nonlinear", "is not combined with "
                          "estimation.enabled = true (the two-game loop predicts linearly)")
    if v["plant.motor_torque_limit"] is not None:
        raise ConfigError("mpc.prediction", "nonlinear", "needs plant.motor_torque_limit = "
                          "'none' (the prediction's linear part would hide the clip's stiffness)")


def load_config(config: str | os.PathLike[str] | None = None,
                sets: Iterable[str] = (), overrides: Mapping[str, Any] | None = None
                ) -> Config:
    """Load defaults, then ``config`` (a path or a preset name), then ``sets``.

    Parameters
    ----------
    config
        A TOML file, or the name of a preset in ``models/`` (``paper_literal``).
    sets
        ``KEY=VALUE`` strings, applied in order.
    overrides
        Extra already-typed values, applied last.

    Raises
    ------
    ConfigError
        On any refused key or value.
    """
    raw = _read_toml(models_dir() / "default.toml")
    if config is not None:
        path = Path(config)
        preset = models_dir() / f"{config}.toml"
        if not path.exists() and preset.exists():
            path = preset
        for k, val in _read_toml(path).items():
            if k not in SCHEMA:
                raise ConfigError(k, val, f"unknown key (in {path})")
            raw[k] = val
    for item in sets:
        k, val = parse_set(item)
        if k not in SCHEMA:
            raise ConfigError(k, val, "unknown key")
        raw[k] = val
    for k, val in (overrides or {}).items():
        if k not in SCHEMA:
            raise ConfigError(k, val, "unknown key")
        raw[k] = val
    return validate(raw)
