"""A Gymnasium environment over the closed loop: one step is one decision window.

The automation's adaptation problem of adaptation.md as a Markov decision
process. An episode is one run of the obstacle scenario (9 s, linear plant,
exact equilibrium). The run starts with the automation at its initial weight;
after the first window of ``adapt.hold_steps`` = 200 plant steps (0.4 s) the
agent sees the first observation, and each :meth:`AdaptationEnv.step` applies
a new w_AR from the game update at that plant step on (k = 200, 400, ...,
4400) and runs the loop to the next decision: 22 decisions, the last window
100 plant steps long. The episode then *terminates* (the scenario is over; no
bootstrapping past it).

Observation (21 float32 features, each scaled to order one; the scaling is
stored with every checkpoint, see :class:`ObservationScaling`):

====  ==================  ==============================================
idx   feature             scaling
====  ==================  ==============================================
0-7   plant state x       x_i / s_i, s = [0.5 rad, 2 rad/s, 0.5 rad,
                          2 rad/s, 0.1 m/s, 0.1 rad/s, 0.05 rad, 2 m]
                          (about twice each state's standard deviation
                          over random runs of all modes); x-hat when
                          estimation is enabled
8-11  p = [k_H, b_H,      log10(p / p_ref), p_ref = [human.k, human.b,
      k_A, b_A]           human.k, human.b]: 0 for the human, log10 rho
                          (-1, 0, 1) for the automation
12    progress            X / scenario.obstacle_x
13    mean tau_T          mean of tau_T over the last window / 2 N m
14    mean abs(tau_T)     mean of abs(tau_T) over the last window / 2 N m
                          (the rule policy's input)
15    w_AR                the automation's weight in force (in [0, 1])
16    intent_gap          mean tau_T (k_H + k_A) / (k_H k_A), rad: the
                          steady-state estimate of theta_H - theta_A
                          (model.md: tau_T = k_H k_A/(k_H + k_A)
                          (theta_H - theta_A)), comparable across modes
17    belief_mean         the intent filter's posterior mean of w_HR
                          (in [0, 1])
18    belief_std          its posterior standard deviation / (1/sqrt 12)
                          (1 for the uniform prior, 0 once collapsed)
19-20 belief_lo, _hi      its equal-tailed 95 % credible interval (in
                          [0, 1])
====  ==================  ==============================================

Format 3 (``adapt.observation = "robust"``, :data:`FEATURES_V3`) appends four
features and takes features 17-20 from the ``robust`` policy's filter (the
intent filter with model confidence, estimation.md) instead of infer's:

====  ==================  ==============================================
21    confidence          the model confidence c = P(beta = 1 | data) of
                          the robust filter after the window (in [0, 1])
22    robust_w            the weight the ``robust`` policy decides at
                          this decision (in [0, 1]; it runs beside the
                          actor, seeing the w_AR the actor put in force)
23    tau_std             standard deviation of tau_T over the window
                          / 2 N m (a driver who fights or oscillates)
24    tau_recent          mean tau_T over the window's last 50 plant
                          steps / 2 N m (robust's pull across)
====  ==================  ==============================================

Features 13-20 go beyond the paper's S = [x; p]; they are available to a
real automation (its own torque sensor, its own weight, the impedances and
its own intent filter). The human's weights are never observed. The belief
(features 17-20) is that of :class:`~hsc_verify.adapt.belief.WindowBelief`
after the window just run, exactly the ``infer`` policy's filter
(estimation.md: grid of ``estimation.n_hypotheses``, pruning
``estimation.prune_nats``; with estimation enabled it reads x-hat and the
measured tau_T). Checkpoints of format 1 observe the first 17 features only
(:data:`FEATURES_V1`).

Every feature is clipped to [-100, 100] (:data:`OBS_BOUND`; never reached in
practice, the largest scaled values are below 15).

Action: w_AR in [0, 1] (``Box(0, 1, (1,))``; values outside are clipped). The
DDPG agent's own action a is mapped to w_AR outside the environment
(:mod:`hsc_verify.adapt.action`: the belief residual w_AR = clip(m + a
max(kappa s, floor), 0, 1) around the belief's mean m and std s, read from
:attr:`AdaptationEnv.estimate`).

Estimation: with ``estimation.enabled = false`` (the default, and the
training setting) the automation sees the exact state and tau_T, and the
intent filter reads them (with its nominal sigma_tau). With it enabled the
loop carries the automation's Kalman observer: the state features are x-hat,
tau_T is measured (the noise seed of an episode is drawn from the episode
generator), and the filter reads x-hat and the measured tau_T; in the
``belief`` game the automation's game uses the filter's point estimate.

Reward of a decision (adaptation.md, the paper's eq. 10): the mean over the
window's plant steps of -100 |J_coop| - 100 |J_comp| - |tau_T|, with J_coop,
J_comp of the game update in force at each step, times ``adapt.reward_scale``.
With ``adapt.collision_penalty`` = P > 0 the last decision's reward of an
episode that collided is lowered by P (in scaled reward units, about one
episode's return at P = 5): a departure from the paper, whose eq. 10 sees a
collision only through the torque it costs (``adapt.collision_penalty = 0``,
the default, is eq. 10 exactly).

Episodes over a population (:class:`~hsc_verify.adapt.population_episodes.PopulationEpisodes`,
``hsc-verify train --population NAME``): each episode is a drawn driver of
drivers.md, its keys over the configuration, its mode, w_HR and w_AR0; the
closed loop is built for it (:func:`~hsc_verify.sim.families.drawn_driver`).
``reset(options={"driver": draw})`` runs one given driver.

Episode distribution (:class:`EpisodeDistribution`): the mode uniformly from
the three; the human's w_HR uniform on [0.05, 0.35] or on [0.65, 0.95] (side
chosen with probability 1/2: a decided human preferring the left or the
right path); the automation's initial w_AR uniform on [0, 1], so both
directions of conflict (automation right of the human and left of it) occur.
The held-out humans of the evaluation, :data:`HELD_OUT_W_HR`, lie outside
that support.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np

from ..config import Config, load_config
from ..estimate.intent import IntentEstimate
from ..estimate.observer import make_observer
from ..estimate.settings import IntentSettings
from ..params import MODES, Impedances
from ..scenario.population import DriverDraw
from ..sim import Setup, SteppedRun, Window
from ..sim.families import drawn_driver
from .belief import WindowBelief
from .population_episodes import PopulationEpisodes
from .robust import RobustPolicy

__all__ = [
    "BELIEF_FEATURES",
    "FEATURES",
    "FEATURES_V1",
    "FEATURES_V3",
    "HELD_OUT_W_HR",
    "OBS_BOUND",
    "PRIOR_STD",
    "RECENT_STEPS",
    "ROBUST_FEATURES",
    "AdaptationEnv",
    "EpisodeDistribution",
    "ObservationScaling",
    "mirror_affine",
    "mirror_observation",
    "window_reward",
]

#: The observation of checkpoints of format 1 (no belief), in order.
FEATURES_V1: tuple[str, ...] = (
    "theta_SW", "omega_SW", "theta_S", "omega_S", "v_y", "r", "psi", "y",
    "log10_k_H", "log10_b_H", "log10_k_A", "log10_b_A",
    "progress", "mean_tau_T", "mean_abs_tau_T", "w_AR", "intent_gap",
)
#: The intent filter's summary appended to :data:`FEATURES_V1`.
BELIEF_FEATURES: tuple[str, ...] = ("belief_mean", "belief_std", "belief_lo", "belief_hi")
#: Names of the observation features, in order (format 2: with the belief).
FEATURES: tuple[str, ...] = FEATURES_V1 + BELIEF_FEATURES
#: What the ``robust`` observation (format 3) adds to :data:`FEATURES`: the robust
#: filter's model confidence c, the weight the ``robust`` policy proposes, and two
#: features of the window's tau_T that its mean does not carry.
ROBUST_FEATURES: tuple[str, ...] = ("confidence", "robust_w", "tau_std", "tau_recent")
#: The observation of format 3 (``adapt.observation = "robust"``), in order.
FEATURES_V3: tuple[str, ...] = FEATURES + ROBUST_FEATURES
#: Plant steps of the window's end that ``tau_recent`` averages (the ``robust``
#: policy's pull, :class:`~hsc_verify.adapt.policies.BisectionPolicy`'s ``n_last``).
RECENT_STEPS = 50
#: Bound of every observation feature (the observation is clipped to it; scaled
#: features stay below 15 in practice).
OBS_BOUND = 100.0
#: Sign of each feature under the mirror y -> -y (w_AR and the belief's mean and
#: bounds map w to 1 - w, see :func:`mirror_observation`).
_MIRROR_SIGN = np.array([-1] * 8 + [1] * 5 + [-1, 1, 1, -1] + [1] * 4 + [1, 1, 1, -1],
                        dtype=np.float32)
#: Standard deviation of the uniform prior over [0, 1], the belief_std divisor.
PRIOR_STD = float(1.0 / np.sqrt(12.0))

#: Human weights w_HR of the evaluation's held-out humans: outside the training
#: support [0.05, 0.35] and [0.65, 0.95] (fully decided, and nearly undecided).
HELD_OUT_W_HR: tuple[float, ...] = (0.0, 0.4, 0.6, 1.0)


@dataclass(frozen=True)
class ObservationScaling:
    """How the observation is built from what the automation measures.

    Attributes
    ----------
    x_scale
        Divisors of the eight plant states (rad, rad/s, rad, rad/s, m/s,
        rad/s, rad, m).
    p_ref
        Reference impedances [k_H, b_H, k_A, b_A] (N m/rad, N m s/rad); the
        features are log10(p / p_ref).
    tau_scale
        Divisor of the window means of tau_T and abs(tau_T), N m.
    features
        The feature names: :data:`FEATURES` (with the belief) or
        :data:`FEATURES_V1` (format-1 checkpoints).
    std_scale
        Divisor of the belief's standard deviation (:data:`PRIOR_STD`).
    """

    x_scale: tuple[float, ...] = (0.5, 2.0, 0.5, 2.0, 0.1, 0.1, 0.05, 2.0)
    p_ref: tuple[float, ...] = (3.0, 0.5, 3.0, 0.5)
    tau_scale: float = 2.0
    features: tuple[str, ...] = FEATURES
    std_scale: float = PRIOR_STD

    @classmethod
    def from_config(cls, cfg: Config) -> ObservationScaling:
        """Default scaling with p_ref = [human.k, human.b, human.k, human.b]."""
        k, b = cfg["human.k"], cfg["human.b"]
        return cls(p_ref=(k, b, k, b))

    @property
    def with_belief(self) -> bool:
        """True when the observation carries the intent filter's summary."""
        return self.features in (FEATURES, FEATURES_V3)

    @property
    def with_robust(self) -> bool:
        """True when the observation carries the robust policy's filter and proposal
        (format 3)."""
        return self.features == FEATURES_V3

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"features": list(self.features), "x_scale": list(self.x_scale),
                             "p_ref": list(self.p_ref), "tau_scale": self.tau_scale}
        text = ("x_i / x_scale_i (8 plant states); log10(p / p_ref) for p = [k_H, b_H, k_A, "
                "b_A]; X / scenario.obstacle_x; mean tau_T / tau_scale and mean abs(tau_T) "
                "/ tau_scale over the last window; w_AR in force; mean tau_T (k_H + k_A) / "
                "(k_H k_A) in rad (steady-state theta_H - theta_A)")
        if self.with_belief:
            d["std_scale"] = self.std_scale
            text += ("; the intent filter's posterior mean of w_HR, its standard deviation / "
                     "std_scale, its 95 % credible interval [lo, hi]")
        if self.with_robust:
            text += ("; the belief of the robust policy's filter (model confidence on), its "
                     "model confidence c, the weight robust decides, the standard deviation "
                     f"of tau_T over the window / tau_scale and its mean over the last "
                     f"{RECENT_STEPS} plant steps / tau_scale")
        d["definition"] = text + f"; all clipped to [-{OBS_BOUND:g}, {OBS_BOUND:g}], float32"
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ObservationScaling:
        """Inverse of :meth:`to_dict` (raises ValueError on a malformed dict)."""
        feats = tuple(d.get("features", []))
        if feats not in (FEATURES, FEATURES_V1, FEATURES_V3):
            raise ValueError(f"observation features {d.get('features')} are none of "
                             f"{list(FEATURES)}, the format-1 {list(FEATURES_V1)} and the "
                             f"format-3 {list(FEATURES_V3)}")
        xs = tuple(float(v) for v in d["x_scale"])
        pr = tuple(float(v) for v in d["p_ref"])
        ts = float(d["tau_scale"])
        ss = float(d.get("std_scale", PRIOR_STD))
        if len(xs) != 8 or len(pr) != 4 or not all(v > 0 for v in (*xs, *pr, ts, ss)):
            raise ValueError("observation scaling: 8 state and 4 impedance scales, all > 0")
        return cls(xs, pr, ts, feats, ss)

    def observe(self, x: np.ndarray, X: float, tau_window: np.ndarray, w_AR: float,
                impedances: Impedances, obstacle_x: float,
                estimate: IntentEstimate | None = None,
                robust_w: float | None = None) -> np.ndarray:
        """The observation vector (float32, see the module docstring).

        Parameters
        ----------
        x
            Plant state (8,) after the last plant step (what the automation
            knows of it).
        X
            Longitudinal position after the last plant step, m.
        tau_window
            tau_T over the last window of plant steps, N m.
        w_AR
            The automation's weight in force.
        impedances
            The mode's impedances.
        obstacle_x
            Obstacle position, m.
        estimate
            The intent filter's belief after the window (required when the
            features hold the belief; format 3: the robust filter's, with its
            model confidence).
        robust_w
            Format 3: the weight the ``robust`` policy decides now.
        """
        tau = np.asarray(tau_window, dtype=float)
        p = np.array(impedances.as_array(), dtype=float)
        obs = np.empty(len(self.features), dtype=np.float64)
        obs[:8] = np.asarray(x, dtype=float) / np.array(self.x_scale)
        obs[8:12] = np.log10(p / np.array(self.p_ref))
        obs[12] = X / obstacle_x
        obs[13] = tau.mean() / self.tau_scale
        obs[14] = np.abs(tau).mean() / self.tau_scale
        obs[15] = w_AR
        # steady-state estimate of theta_H - theta_A from the torque (model.md:
        # tau_T = k_H k_A / (k_H + k_A) (theta_H - theta_A)), rad
        kH, kA = impedances.k_H, impedances.k_A
        obs[16] = tau.mean() * (kH + kA) / (kH * kA)
        if self.with_belief:
            if estimate is None:
                raise ValueError("this observation holds the belief: give the estimate")
            obs[17:21] = (estimate.mean, estimate.std / self.std_scale, *estimate.interval)
        if self.with_robust:
            if robust_w is None or estimate is None or estimate.confidence is None:
                raise ValueError("the format-3 observation needs the robust filter's estimate "
                                 "with its model confidence and robust's weight")
            obs[21:] = (estimate.confidence, robust_w, tau.std() / self.tau_scale,
                        tau[-RECENT_STEPS:].mean() / self.tau_scale)
        return np.clip(obs, -OBS_BOUND, OBS_BOUND).astype(np.float32)

    def belief(self, obs: np.ndarray) -> tuple[float, float]:
        """(posterior mean, posterior standard deviation) read back from an observation."""
        if not self.with_belief:
            raise ValueError("this observation has no belief features")
        o = np.asarray(obs, dtype=np.float64)
        return float(o[..., 17]), float(o[..., 18]) * self.std_scale


def mirror_observation(obs: np.ndarray) -> np.ndarray:
    """The observation of the mirrored run (y -> -y, w_AR -> 1 - w_AR, w_HR -> 1 - w_HR).

    The scenario and the plant are symmetric under y -> -y (conventions.md,
    property 2): a run with weights (1 - w_HR, 1 - w_AR) is the mirror image
    of the run with (w_HR, w_AR) and has the same costs and abs(tau_T). Its
    belief is the mirrored posterior: mean -> 1 - mean, the same standard
    deviation, interval [lo, hi] -> [1 - hi, 1 - lo]. Observations of
    :data:`FEATURES` or of :data:`FEATURES_V1` (told apart by their length).
    """
    o = np.asarray(obs, dtype=np.float32)
    n = o.shape[-1]
    if n not in (len(FEATURES), len(FEATURES_V1), len(FEATURES_V3)):
        raise ValueError(f"an observation has {len(FEATURES_V1)}, {len(FEATURES)} or "
                         f"{len(FEATURES_V3)} features, not {n}")
    out = o * _MIRROR_SIGN[:n]
    out[..., 15] = 1.0 - out[..., 15]
    if n >= len(FEATURES):
        out[..., 17] = 1.0 - o[..., 17]
        out[..., 19] = 1.0 - o[..., 20]
        out[..., 20] = 1.0 - o[..., 19]
    if n == len(FEATURES_V3):
        out[..., 22] = 1.0 - o[..., 22]  # robust's weight; its confidence is symmetric
    return out


def mirror_affine(n: int = len(FEATURES)) -> tuple[np.ndarray, np.ndarray]:
    """(P, c) with mirror_observation(o) = P o + c for observations of n features.

    The mirror is affine (a signed permutation plus the offsets of w -> 1 - w);
    P and c are read off :func:`mirror_observation` itself (c = mirror(0),
    column j of P = mirror(e_j) - c), float32.
    """
    c = mirror_observation(np.zeros(n, np.float32))
    P = mirror_observation(np.eye(n, dtype=np.float32)) - c[None, :]
    return P.T.copy(), c


def window_reward(win: Window, spu: int, scale: float) -> float:
    """Reward of a decision window (adaptation.md, eq. 10).

    The mean over the window's plant steps of -100 |J_coop| - 100 |J_comp| -
    |tau_T|, where each plant step's J is that of the game update in force at
    it (each update holds for ``spu`` plant steps), times ``scale``.
    """
    J = win.J
    coop = 0.5 * (J[:, 0] + J[:, 1])
    comp = 0.5 * (J[:, 0] - J[:, 1])
    per_step = np.repeat(-100.0 * np.abs(coop) - 100.0 * np.abs(comp), spu) - np.abs(win.tau_T)
    return float(scale * per_step.mean())


@dataclass(frozen=True)
class EpisodeDistribution:
    """How training episodes draw the mode, the human and the automation's start.

    Attributes
    ----------
    modes
        Modes drawn uniformly.
    w_hr_bands
        The human's w_HR: a band chosen uniformly, then uniform in it.
    w_ar0_range
        The automation's initial w_AR, uniform.
    """

    modes: tuple[str, ...] = MODES
    w_hr_bands: tuple[tuple[float, float], ...] = ((0.05, 0.35), (0.65, 0.95))
    w_ar0_range: tuple[float, float] = (0.0, 1.0)

    def sample(self, rng: np.random.Generator) -> dict[str, Any]:
        """One episode's case: {"mode", "w_hr", "w_ar0"}."""
        mode = self.modes[int(rng.integers(len(self.modes)))]
        lo, hi = self.w_hr_bands[int(rng.integers(len(self.w_hr_bands)))]
        w_hr = float(rng.uniform(lo, hi))
        w_ar0 = float(rng.uniform(*self.w_ar0_range))
        return {"mode": mode, "w_hr": w_hr, "w_ar0": w_ar0}

    def contains(self, w_hr: float) -> bool:
        """True when w_hr lies in the support of the human's distribution."""
        return any(lo <= w_hr <= hi for lo, hi in self.w_hr_bands)

    def to_dict(self) -> dict[str, Any]:
        return {"modes": list(self.modes), "w_hr_bands": [list(b) for b in self.w_hr_bands],
                "w_ar0_range": list(self.w_ar0_range)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EpisodeDistribution:
        """Inverse of :meth:`to_dict`."""
        return cls(tuple(d["modes"]), tuple((float(a), float(b)) for a, b in d["w_hr_bands"]),
                   (float(d["w_ar0_range"][0]), float(d["w_ar0_range"][1])))


@dataclass
class _Episode:
    mode: str
    w_hr: float
    w_ar0: float
    ret: float = 0.0
    decisions: list[float] = field(default_factory=list)


class AdaptationEnv(gym.Env):
    """The automation's intent adaptation as a Gymnasium environment.

    Parameters
    ----------
    cfg
        Configuration (default: the defaults file). With
        ``estimation.enabled`` the automation plays from its Kalman estimate
        x-hat and measures tau_T with noise (estimation.md; a noise seed per
        episode drawn from the episode generator), and in the ``belief`` game
        its game uses the intent filter's point estimate.
    distribution
        Episode distribution (default: :class:`EpisodeDistribution`).
    scaling
        Observation scaling (default: :meth:`ObservationScaling.from_config`).

    Notes
    -----
    ``reset(options={"mode": M, "w_hr": a, "w_ar0": b})`` runs one given case
    instead of drawing one (``"noise_seed"`` optional). ``info`` of the
    terminal step holds the run's metrics (collision, clearance, ...) under
    ``"metrics"``; the human's weights appear only in ``info["case"]`` of
    :meth:`reset`, for logging. :attr:`estimate` is the intent filter's
    belief after the last window (the observation's features 17-20).
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium's API)

    def __init__(self, cfg: Config | None = None,
                 distribution: EpisodeDistribution | PopulationEpisodes | None = None,
                 scaling: ObservationScaling | None = None) -> None:
        super().__init__()
        self.cfg = load_config() if cfg is None else cfg
        self.hold = int(self.cfg["adapt.hold_steps"])
        self.reward_scale = float(self.cfg["adapt.reward_scale"])
        self.collision_penalty = float(self.cfg["adapt.collision_penalty"])
        self.distribution = distribution or EpisodeDistribution()
        if scaling is None:
            scaling = ObservationScaling.from_config(self.cfg)
            if self.cfg["adapt.observation"] == "robust":
                scaling = replace(scaling, features=FEATURES_V3)
        self.scaling = scaling
        self.robust = RobustPolicy.from_config(self.cfg) if scaling.with_robust else None
        self.robust_w: float | None = None
        self.driver: DriverDraw | None = None
        self.observation_space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND,
                                                (len(self.scaling.features),), np.float32)
        self.action_space = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        self.noise = bool(self.cfg["estimation.enabled"])
        self.belief = WindowBelief(IntentSettings.from_config(self.cfg))
        self._point = self.belief.settings.point
        self._runs: dict[str, SteppedRun] = {}
        self._sr: SteppedRun | None = None
        self._ep: _Episode | None = None
        self.estimate: IntentEstimate | None = None

    def loop(self, mode: str) -> SteppedRun:
        """The mode's resumable closed loop (built on first use)."""
        sr = self._runs.get(mode)
        if sr is None:
            setup = Setup.build(self.cfg, mode)
            sr = self._runs[mode] = SteppedRun(setup, observer=make_observer(setup, self.cfg))
        return sr

    def _observe(self, win: Window) -> np.ndarray:
        """Run the intent filter on the window (format 3: the robust policy, filter and
        decision); the observation after it."""
        sr = self._sr
        assert sr is not None
        s = sr.setup
        if self.robust is not None:
            dec = self.robust.decide(sr.k, sr.decision_context(win))
            est, self.robust_w = dec.estimate, float(dec.w_AR)
        else:
            est = self.belief.update(win, s) if self.scaling.with_belief or sr.belief else None
        self.estimate = est
        return self.scaling.observe(sr.x_known, sr.X, win.tau_meas, sr.w_AR, s.impedances,
                                    s.scenario.obstacle_x, est, self.robust_w)

    def _driver_loop(self, draw: DriverDraw) -> SteppedRun:
        """A closed loop against a drawn driver (its keys over this configuration)."""
        cfg, setup, solver, driver = drawn_driver(self.cfg.values, draw.keys, draw.mode)
        return SteppedRun(setup, solver, observer=make_observer(setup, cfg), driver=driver)

    def _case(self, options: dict[str, Any] | None) -> dict[str, Any]:
        """The episode's case: from ``options`` or drawn (module docstring)."""
        self.driver = None
        if options and "driver" in options:
            draw = options["driver"]
            if not isinstance(draw, DriverDraw):
                raise ValueError("options['driver'] must be a drawn driver (DriverDraw)")
        elif options:
            case = {"mode": str(options["mode"]), "w_hr": float(options["w_hr"]),
                    "w_ar0": float(options["w_ar0"])}
            if case["mode"] not in MODES:
                raise ValueError(f"mode = {case['mode']!r}: must be one of {', '.join(MODES)}")
            if self.noise:
                case["noise_seed"] = int(options.get("noise_seed", 0))
            return case
        elif isinstance(self.distribution, PopulationEpisodes):
            draw = self.distribution.sample(self.np_random)
        else:
            case = self.distribution.sample(self.np_random)
            if self.noise:  # drawn only with noise: the noise-off stream is unchanged
                case["noise_seed"] = int(self.np_random.integers(2**31))
            return case
        self.driver = draw
        case = {"mode": draw.mode, "w_hr": draw.w_HR, "w_ar0": draw.w_AR0,
                "driver": draw.label}
        if self.noise:
            case["noise_seed"] = int(self.np_random.integers(2**31))
        return case

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: draw (or take from ``options``) a case, run the first window."""
        super().reset(seed=seed)
        case = self._case(options)
        self._sr = self.loop(case["mode"]) if self.driver is None else self._driver_loop(
            self.driver)
        if self.robust is not None:
            self.robust.reset()
            self.robust_w = None
        if self._sr.observer is not None:
            self._sr.observer.seed = case["noise_seed"]  # type: ignore[attr-defined]
        self._sr.reset(case["w_hr"], case["w_ar0"])
        win = self._sr.advance(self.hold)
        self._ep = _Episode(case["mode"], case["w_hr"], case["w_ar0"])
        return self._observe(win), {"case": case, "k": self._sr.k}

    def step(self, action: Sequence[float] | np.ndarray
             ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply w_AR = action from the current plant step and run one window."""
        if self._sr is None or self._ep is None or self._sr.done:
            raise RuntimeError("call reset() before step()")
        a = float(np.asarray(action, dtype=float).reshape(-1)[0])
        if not np.isfinite(a):
            raise ValueError(f"action = {a}: must be finite")
        a = min(1.0, max(0.0, a))
        bel = None
        if self._sr.belief and self.estimate is not None:
            bel = self.estimate.point(self._point)
        win = self._sr.advance(self.hold, a, w_hr_belief=bel)
        reward = window_reward(win, self._sr.spu, self.reward_scale)
        self._ep.ret += reward
        self._ep.decisions.append(a)
        terminated = self._sr.done
        info: dict[str, Any] = {"k": self._sr.k, "w_AR": a}
        if terminated:
            info["metrics"] = self._sr.result().metrics
            if info["metrics"]["collision"] and self.collision_penalty:
                reward -= self.collision_penalty  # beside eq. 10 (module docstring)
                self._ep.ret -= self.collision_penalty
            info["return"] = self._ep.ret
        obs = self._observe(win)
        return obs, reward, terminated, False, info

    def result(self) -> Any:
        """The finished episode's :class:`~hsc_verify.sim.result.RunResult`."""
        if self._sr is None:
            raise RuntimeError("no episode has been run")
        return self._sr.result()
