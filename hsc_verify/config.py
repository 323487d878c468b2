"""Configuration: the key schema, TOML loading, ``--set`` overrides, validation.

Every parameter has a dotted key (``plant.m``, ``mpc.theta_max``...) named as in
the specification. A configuration is built from ``models/default.toml``,
optionally a user file over it, then ``--set KEY=VALUE`` overrides, and is
validated as a whole before any computation. A refusal raises
:class:`ConfigError`, whose message is one line naming key, value and rule.
"""

from __future__ import annotations

import math
import numbers
import os
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

__all__ = [
    "MAX_GRID",
    "RUN_MEMORY_BUDGET",
    "SCHEMA",
    "Config",
    "ConfigError",
    "load_config",
    "models_dir",
    "parse_set",
    "run_memory_bytes",
]


class ConfigError(ValueError):
    """A configuration value was refused; the message names key, value and rule."""

    def __init__(self, key: str, value: Any, rule: str) -> None:
        self.key = key
        self.value = value
        self.rule = rule
        super().__init__(f"{key} = {_show(value)}: {rule}")

    def __reduce__(self) -> tuple:
        """Picklable, subclass kept (a refusal in a sweep worker crosses processes)."""
        return (_rebuild_config_error, (type(self), self.key, self.value, self.rule))


def _rebuild_config_error(cls: type[ConfigError], key: str, value: Any, rule: str
                          ) -> ConfigError:
    err = ConfigError.__new__(cls)
    ConfigError.__init__(err, key, value, rule)
    return err


#: The longest value an error message shows, characters; a longer one is cut
#: and its length given (a 100,000-character value is not echoed whole).
MAX_SHOWN = 80


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        try:
            text = str(value)
        except ValueError:  # beyond Python's int-to-str digit limit
            return f"an integer of about {value.bit_length() * 0.30103:.0f} digits"
    else:
        text = str(value)
    quoted = isinstance(value, str)
    if len(text) > MAX_SHOWN:  # the length is the value's own, without the quotes
        cut = repr(text[:MAX_SHOWN - 20]) if quoted else text[:MAX_SHOWN - 20]
        return f"{cut}… ({len(text)} characters)"
    return repr(text) if quoted else text


# ---------------------------------------------------------------- rules
Rule = Callable[[str, Any], Any]


def _is_number(v: Any) -> bool:
    return isinstance(v, (numbers.Integral, numbers.Real)) and not isinstance(v, (bool, np.bool_))


def _to_float(key: str, v: Any) -> float:
    try:
        return float(v)
    except OverflowError:
        raise ConfigError(key, v, "must be finite (too large for a float)") from None


def _num(lo: float | None = None, lo_open: bool = False, hi: float | None = None,
         hi_open: bool = False, what: str = "") -> Rule:
    """A finite real number within a range."""

    def rule(key: str, v: Any) -> float:
        if not _is_number(v):
            raise ConfigError(key, v, f"must be a number{what}")
        orig = v
        v = _to_float(key, v)
        if not math.isfinite(v):
            raise ConfigError(key, orig, "must be finite")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise ConfigError(key, orig, f"must be {'>' if lo_open else '>='} {lo:g}{what}")
        if hi is not None and (v >= hi if hi_open else v > hi):
            raise ConfigError(key, orig, f"must be {'<' if hi_open else '<='} {hi:g}{what}")
        return v

    return rule


def _phys(lo: float, hi: float) -> Rule:
    """A positive number within its physical range [lo, hi] (lo > 0).

    Zero and negative values are refused as "must be > 0"; positive values
    outside the range name the range, which keeps the derived model (its
    matrices, the ZOH, the horizon game) finite in double precision.
    """

    def rule(key: str, v: Any) -> float:
        if not _is_number(v):
            raise ConfigError(key, v, "must be a number")
        orig = v
        v = _to_float(key, v)
        if not math.isfinite(v):
            raise ConfigError(key, orig, "must be finite")
        if v <= 0:
            raise ConfigError(key, orig, "must be > 0")
        if not lo <= v <= hi:
            raise ConfigError(key, orig, f"must be within its physical range [{lo:g}, {hi:g}]")
        return v

    return rule


def _int(lo: int, hi: int | None = None) -> Rule:
    def rule(key: str, v: Any) -> int:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
            raise ConfigError(key, v, "must be an integer")
        if v < lo:
            raise ConfigError(key, v, f"must be an integer >= {lo}")
        if hi is not None and v > hi:
            raise ConfigError(key, v, f"must be an integer <= {hi}")
        return int(v)

    return rule


def _choice(*options: str) -> Rule:
    def rule(key: str, v: Any) -> str:
        if not isinstance(v, str) or v not in options:
            raise ConfigError(key, v, "must be one of " + ", ".join(repr(o) for o in options))
        return v

    return rule


def _none_or(inner: Rule) -> Rule:
    def rule(key: str, v: Any) -> float | None:
        if v is None or v == "none":
            return None
        if isinstance(v, str):
            raise ConfigError(key, v, "must be a number or 'none'")
        return inner(key, v)

    return rule


def _bool(key: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise ConfigError(key, v, "must be true or false")
    return v


def _interval(key: str, v: Any) -> tuple[float, float]:
    if (not isinstance(v, (list, tuple)) or len(v) != 2
            or not all(_is_number(e) for e in v)):
        raise ConfigError(key, v, "must be a list of two numbers [start, end]")
    a, b = _to_float(key, v[0]), _to_float(key, v[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ConfigError(key, v, "must be finite")
    if not b > a:
        raise ConfigError(key, v, "end must be greater than start")
    return (a, b)


def _game_assumption(key: str, v: Any) -> str:
    """``"true"`` (TOML's bare ``true`` accepted) or ``"belief"``."""
    if v is True or (isinstance(v, str) and v in ("true", "belief")):
        return "true" if v is True else v
    raise ConfigError(key, v, "must be one of 'true', 'belief'")


#: Largest ``map.grid`` (points per weight axis): 401^2 x 3 modes = 482 403 runs,
#: about 3 hours on 2 cores; a finer map is a sign of a typo.
MAX_GRID = 401

POS = _num(0.0, lo_open=True)
NONNEG = _num(0.0)
FINITE = _num()

#: Every configuration key, the rule its value must satisfy, and a one-line
#: description with units.
SCHEMA: Mapping[str, tuple[Rule, str]] = MappingProxyType({
    "plant.J_H": (_num(0.0, hi=10.0), "driver arm inertia, kg m^2"),
    "plant.J_SW": (_phys(1e-6, 10.0), "steering-wheel inertia, kg m^2"),
    "plant.J_S": (_phys(1e-6, 10.0), "steering-shaft inertia, kg m^2"),
    "plant.J_M": (_num(0.0, hi=10.0), "motor inertia, kg m^2"),
    "plant.K_T": (_phys(1e-3, 1e7), "torsion-bar stiffness, N m/rad"),
    "plant.belt_ratio": (_phys(1e-3, 1e3), "belt ratio n = r_S/r_M, -"),
    "plant.m": (_phys(1.0, 1e6), "vehicle mass, kg"),
    "plant.I_z": (_phys(1.0, 1e8), "yaw inertia, kg m^2"),
    "plant.l_f": (_phys(0.01, 100.0), "CG to front axle, m"),
    "plant.l_r": (_phys(0.01, 100.0), "CG to rear axle, m"),
    "plant.steering_ratio": (_phys(0.1, 1e3), "steering ratio r_sw, -"),
    "plant.C_f": (_phys(1.0, 1e8), "front cornering stiffness, N/rad"),
    "plant.C_r": (_phys(1.0, 1e8), "rear cornering stiffness, N/rad"),
    "plant.v_x": (_phys(0.1, 100.0), "forward speed, m/s"),
    "plant.road_torque": (_choice("none", "trail"), "road-torque model"),
    "plant.trail": (_num(0.0, hi=1.0), "total trail t, m"),
    "plant.assist": (_num(0.0, hi=100.0), "assist scaling eta of the trail torque, -"),
    "plant.motor_torque_limit": (_none_or(_num(0.0, lo_open=True, hi=1e4)),
                                 "automation torque limit, N m"),
    "plant.tyre": (_choice("fiala", "linear"), "tyre model of the nonlinear simulator"),
    "plant.mu": (_phys(0.01, 10.0), "road friction coefficient, -"),
    "human.k": (_phys(1e-6, 1e6), "human arm stiffness k_H, N m/rad"),
    "human.b": (_num(0.0, hi=1e6), "human arm damping b_H, N m s/rad"),
    "human.w_R": (_num(0.0, hi=1e6), "human weight on the right path"),
    "human.w_L": (_num(0.0, hi=1e6), "human weight on the left path"),
    "human.w_theta": (_phys(1e-9, 1e6), "human weight on intent effort"),
    "automation.w_R": (_num(0.0, hi=1e6), "automation weight on the right path"),
    "automation.w_L": (_num(0.0, hi=1e6), "automation weight on the left path"),
    "automation.w_theta": (_phys(1e-9, 1e6), "automation weight on intent effort"),
    "modes.assistive": (_phys(1e-6, 1e6), "impedance ratio rho of the assistive mode"),
    "modes.neutral": (_phys(1e-6, 1e6), "impedance ratio rho of the neutral mode"),
    "modes.active_safety": (_phys(1e-6, 1e6), "impedance ratio rho of the active-safety mode"),
    "scenario.name": (_choice("obstacle"), "scenario"),
    "scenario.offset": (_num(0.0, lo_open=True, hi=100.0), "path offset A, m"),
    "scenario.ramp_up": (_interval, "X interval of the ramp up, m"),
    "scenario.ramp_down": (_interval, "X interval of the ramp down, m"),
    "scenario.obstacle_x": (_num(-1e9, hi=1e9), "obstacle centre X, m"),
    "scenario.obstacle_length": (_num(0.0, lo_open=True, hi=1e3), "obstacle length, m"),
    "scenario.obstacle_width": (_num(0.0, lo_open=True, hi=1e3), "obstacle width, m"),
    "scenario.ego_length": (_num(0.0, lo_open=True, hi=1e3), "ego vehicle length, m"),
    "scenario.ego_width": (_num(0.0, lo_open=True, hi=1e3), "ego vehicle width, m"),
    "scenario.duration": (_num(0.0, lo_open=True, hi=1e5), "run duration, s"),
    "mpc.dt": (_phys(1e-6, 10.0), "game update and prediction step, s"),
    "mpc.sim_dt": (_phys(1e-7, 10.0), "plant step, s"),
    "mpc.n_predict": (_int(1, 5000), "prediction steps N_p"),
    "mpc.n_control": (_int(1, 1000), "control moves N_c"),
    "mpc.theta_max": (_none_or(_num(0.0, lo_open=True, hi=100.0)), "intent bound, rad, or 'none'"),
    "mpc.prediction": (_choice("linear", "nonlinear"),
                       "the agents' prediction model (nonlinear: nonlinear_game.md)"),
    "cgmres.k_max": (_int(1, 1000), "GMRES iterations per update"),
    "cgmres.zeta_dt": (_num(0.0, True, 2.0, True), "continuation rate zeta*dt"),
    "cgmres.barrier": (_phys(1e-12, 1e3), "log-barrier weight for the bounds"),
    "cgmres.fd_step": (_phys(1e-12, 1e-2), "forward-difference step"),
    "cgmres.newton_iters": (_int(1, 10_000), "Newton iterations of the initial solve"),
    "cgmres.newton_k_max": (_int(1, 1000), "GMRES iterations per initial Newton step"),
    "cgmres.residual_bound": (_num(0.0, lo_open=True, hi=1e12),
                              "largest admissible |F| after an update"),
    "cgmres.fallback": (_bool, "fall back to the exact solver on a guard failure"),
    # the game with nonlinear prediction (nonlinear_game.md; hsc_verify.game.nl_game)
    "nlgame.substeps": (_int(1, 100), "ETD2 steps per mpc.dt of the nonlinear prediction"),
    "nlgame.ipopt_tol": (_num(0.0, lo_open=True, hi=1e-2), "IPOPT tolerance of a best response"),
    "nlgame.ipopt_max_iter": (_int(1, 100_000), "IPOPT iterations per best response"),
    "nlgame.ipopt_hessian": (_choice("limited-memory", "exact"),
                             "IPOPT's Hessian of a best response"),
    "nlgame.ibr_max_sweeps": (_int(1, 100_000), "IBR-IPOPT sweeps per update"),
    "nlgame.ibr_tol": (_num(0.0, lo_open=True, hi=1.0), "IBR-IPOPT step tolerance, rad"),
    "nlgame.newton_iters": (_int(1, 10_000), "Newton iterations per update"),
    "nlgame.newton_tol": (_num(0.0, lo_open=True, hi=1.0),
                          "Newton tolerance on the natural residual, rad"),
    "nlgame.barrier": (_phys(1e-12, 1e3), "C/GMRES log-barrier weight in the nonlinear game"),
    "nlgame.gap_every": (_int(1, 10**6), "certify the local Nash gap at every n-th update"),
    "ibr.max_iter": (_int(1, 100_000), "best-response sweeps per update"),
    "ibr.tol": (_num(0.0, lo_open=True, hi=1.0), "early-stop step size, rad"),
    "sim.rtol": (_num(0.0, True, 1.0, True), "relative tolerance of the nonlinear integrators"),
    "sim.atol": (_num(0.0, lo_open=True, hi=1.0),
                 "absolute tolerance of the nonlinear integrators"),
    "map.grid": (_int(2, MAX_GRID), "grid points per weight axis"),
    "map.eps_undecided": (_num(0.0, hi=1e6), "threshold epsilon_undecided"),
    "map.eps_comp": (_num(0.0, hi=1e6), "threshold epsilon_comp"),
    "map.eps_coop": (_num(0.0, hi=1e6), "threshold epsilon_coop"),
    "adapt.policy": (_choice("fixed", "rule", "ddpg", "bisection", "infer", "clairvoyant"),
                     "intent-adaptation policy (clairvoyant: the reference that reads w_HR)"),
    "adapt.hold_steps": (_int(1, 10**7), "plant steps between decisions"),
    "adapt.reward_scale": (_num(0.0, lo_open=True, hi=1e6), "reward scaling, -"),
    # DDPG training (adaptation.md, the paper's Table 1)
    "adapt.episodes": (_int(1, 10**7), "DDPG training episodes (runs of the scenario)"),
    "adapt.seed": (_int(0, 2**32 - 1), "seed of the DDPG training"),
    "adapt.hidden": (_int(1, 4096), "units per hidden layer of actor and critic"),
    "adapt.layers": (_int(1, 16), "hidden layers of actor and critic"),
    "adapt.lr_actor": (_num(0.0, lo_open=True, hi=10.0), "Adam learning rate of the actor"),
    "adapt.lr_critic": (_num(0.0, lo_open=True, hi=10.0), "Adam learning rate of the critic"),
    "adapt.gamma": (_num(0.0, lo_open=True, hi=1.0), "discount factor, in (0, 1]"),
    "adapt.batch": (_int(1, 10**6), "minibatch size"),
    "adapt.buffer": (_int(1, 10**8), "replay buffer capacity, transitions"),
    "adapt.learning_starts": (_int(1, 10**8), "transitions stored before learning starts"),
    "adapt.tau": (_num(0.0, lo_open=True, hi=1.0), "soft target update factor, in (0, 1]"),
    "adapt.ou_theta": (_num(0.0, hi=1.0), "OU noise mean attraction per decision, in [0, 1]"),
    "adapt.ou_sigma": (_num(0.0, hi=10.0),
                       "OU noise standard deviation per decision, in w_AR units"),
    "adapt.updates_per_step": (_int(1, 1000), "gradient steps (critic and actor) per decision"),
    "adapt.mirror": (_bool, "also store each transition's mirror image (y -> -y)"),
    "adapt.eval_every": (_int(1, 10**7), "episodes between evaluations of the greedy policy"),
    "adapt.checkpoint_every": (_int(1, 10**7), "episodes between resumable checkpoints"),
    "adapt.action": (_choice("belief_residual", "absolute"),
                     "actor output -> w_AR: a residual on the belief's mean, or w_AR itself"),
    "adapt.action_kappa": (_num(0.0, hi=100.0),
                           "belief_residual: half-range in posterior stds of w_HR"),
    "adapt.action_floor": (_num(0.0, hi=1.0), "belief_residual: smallest half-range, w_AR units"),
    "adapt.equivariant": (_bool, "mirror-equivariant actor: pi(M S) is the mirror of pi(S)"),
    # sensors and estimation (estimation.md)
    "sensors.sigma_tau": (_phys(1e-12, 1e3), "torque-sensor noise sigma, N m"),
    "sensors.sigma_theta": (_phys(1e-12, 1e3), "shaft-encoder noise sigma on theta_S, rad"),
    "sensors.sigma_omega": (_phys(1e-12, 1e3), "shaft-rate noise sigma on omega_S, rad/s"),
    "sensors.sigma_r": (_phys(1e-12, 1e3), "gyro noise sigma on the yaw rate r, rad/s"),
    "sensors.sigma_psi": (_phys(1e-12, 1e3), "yaw-angle noise sigma, rad"),
    "sensors.sigma_y": (_phys(1e-12, 1e3), "lane-camera noise sigma on y, m"),
    "sensors.noise": (_bool, "add the sensors' noise (only when estimation is on)"),
    "sensors.seed": (_int(0, 2**32 - 1), "seed of the sensor noise"),
    "estimation.enabled": (_bool, "sensors, state filter and intent filter on"),
    "estimation.q_column": (_phys(1e-12, 1e6),
                            "process-noise density on omega_SW' and omega_S', rad^2/s^3"),
    "estimation.q_theta_H": (_phys(1e-12, 1e6),
                             "random-walk density of the human's intent, rad^2/s"),
    "estimation.p0": (_phys(1e-12, 1e6), "initial covariance P0 = p0 I of the state filter"),
    "estimation.n_hypotheses": (_int(3, 100_000), "grid points of the w_HR hypotheses"),
    "estimation.prune_nats": (_none_or(_num(0.0, lo_open=True, hi=1e6)),
                              "prune hypotheses this far below the best, or 'none'"),
    "estimation.drift": (_num(0.0, hi=1.0), "std of the w_HR random walk per decision, -"),
    "estimation.automation_game": (_game_assumption, "what the automation's game assumes"),
    "estimation.point": (_choice("hybrid", "mean", "map"), "point estimate of w_HR for infer"),
    # conflicts beyond the weights (conflicts.md)
    "perception.human.offset_scale": (_num(0.0, hi=100.0),
                                      "human's path amplitude / scenario.offset, -"),
    "perception.human.x_shift": (_num(-1e6, hi=1e6),
                                 "shift of the human's ramps along the road, m"),
    "perception.human.detect_distance": (_none_or(_num(0.0, hi=1e6)),
                                         "distance at which the human sees the obstacle, m,"
                                         " or 'none' (always)"),
    "perception.human.delay": (_num(0.0, hi=10.0), "human's actuation delay, s"),
    "perception.automation.offset_scale": (_num(0.0, hi=100.0),
                                           "automation's path amplitude / scenario.offset, -"),
    "perception.automation.x_shift": (_num(-1e6, hi=1e6), "shift of the automation's ramps, m"),
    "perception.automation.detect_distance": (_none_or(_num(0.0, hi=1e6)),
                                              "distance at which the automation sees the"
                                              " obstacle, m, or 'none' (always)"),
    "perception.automation.delay": (_num(0.0, hi=10.0), "automation's actuation delay, s"),
    "disturbance.kind": (_choice("none", "torque", "crosswind"), "road disturbance"),
    "disturbance.amplitude": (_num(-1e6, hi=1e6),
                              "disturbance amplitude: N m (torque) or N (crosswind)"),
    "disturbance.start": (_num(0.0, hi=1e5), "disturbance start, s"),
    "disturbance.duration": (_num(0.0, hi=1e5), "disturbance duration, s"),
    "disturbance.lever": (_num(-100.0, hi=100.0), "crosswind point of action ahead of the CG, m"),
})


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
    return Path(__file__).resolve().parent.parent / "models"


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
    if v["mpc.prediction"] == "nonlinear":
        _nonlinear_prediction_checks(v)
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
