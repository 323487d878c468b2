"""The population study of adaptation.md: every policy and the hindsight switch on N drivers.

For each of the first N drivers of a split of a population
(:class:`~hsc_verify.scenario.population.Population`), in its mode, from its
w_AR0, the study runs every selected policy and the 22 runs of its hindsight
switch (:func:`~hsc_verify.adapt.switch.hindsight_switch`) against that
driver (:func:`~hsc_verify.sim.families.make_driver`; exact solver, linear
plant, no certificates: the metrics are what is ranked), one task per driver
on the sweep engine (:func:`hsc_verify.util.parallel.execute`), and returns a
labelled :class:`xarray.Dataset`:

- dims ``driver``, ``policy`` and ``candidate`` (the hindsight switch's 22);
- coordinates: the driver's label, family, mode, w_HR, w_AR0 and every key
  the population draws (NaN where the driver's family does not draw it;
  ``"none"`` of a distance key as +inf, "never limited");
- per (driver, policy): ``int_abs_tau_t`` (N m s), ``collision``,
  ``min_clearance`` (m), ``max_abs_tau_t`` (N m), ``rms_lat_err_human`` (m),
  ``ratio`` (to the hindsight switch; NaN when the driver is not ranked),
  ``avoidable`` (a collision the hindsight switch avoids), ``error`` (the
  one-line refusal or solver failure of a run that did not finish, else "");
- per driver: the hindsight switch's best target ``hindsight_c``, its value
  ``hindsight_int_abs_tau_t`` and ``hindsight_ranked``, and per candidate
  its runs' ``candidate_int_abs_tau_t`` and ``candidate_collision``.

The clairvoyant reference reads the driver's w_HR and the hindsight switch
every run's outcome: neither is deployable, and the reports label them so.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Config, ConfigError, validate
from ..scenario.population import DriverDraw, Population, Split
from ..sim.families import drawn_driver
from ..solvers.status import SolverError
from ..util.blas import blas_threads

if TYPE_CHECKING:
    import xarray as xr

MODES = ("assistive", "neutral", "active_safety")

__all__ = [
    "METRICS",
    "POPULATION_POLICIES",
    "DriverOutcome",
    "PolicyVariant",
    "PopulationSettings",
    "run_driver",
    "run_population",
]

#: The policies of the study by default (adaptation.md): the deployable ones, then the
#: clairvoyant reference.
POPULATION_POLICIES: tuple[str, ...] = ("fixed", "rule", "bisection", "infer", "robust",
                                        "ddpg", "clairvoyant")
#: The run metrics kept per (driver, policy).
METRICS: tuple[str, ...] = ("int_abs_tau_t", "collision", "min_clearance", "max_abs_tau_t",
                            "rms_lat_err_human")


@dataclass(frozen=True)
class PolicyVariant:
    """A policy of the study: a name of :func:`hsc_verify.adapt.policies.make_policy` and
    configuration overrides of its own (``robust`` with another fallback, ...).

    Attributes
    ----------
    label
        Its name in the data set and the tables.
    name
        The policy's name (``fixed`` included).
    overrides
        ``(key, value)`` pairs set over the driver's configuration for this policy only.
    """

    label: str
    name: str
    overrides: tuple[tuple[str, Any], ...] = ()

    @classmethod
    def parse(cls, text: str) -> PolicyVariant:
        """``name`` or ``name@key=value[;key=value]`` (``--policies``'s items), e.g.
        ``robust@adapt.robust_fallback=hold``; the values are parsed as ``--set``'s.

        Raises
        ------
        ConfigError
            An item without a name or with a malformed or unknown key.
        """
        from ..config import parse_set

        name, _, rest = text.partition("@")
        if not name.strip():
            raise ConfigError("--policies", text, "an item needs a policy name")
        pairs = tuple(parse_set(item) for item in rest.split(";") if item.strip())
        return cls(text.strip(), name.strip(), pairs)

    def make(self, cfg: Config, checkpoint: str | None) -> Any:
        """The policy object (None for ``fixed``) under ``cfg`` with the overrides."""
        from ..adapt.policies import make_policy

        if self.name == "fixed":
            return None
        c = validate({**cfg.values, **dict(self.overrides)}) if self.overrides else cfg
        return make_policy(self.name, c, checkpoint)


def _variants(policies: Sequence[str | PolicyVariant]) -> tuple[PolicyVariant, ...]:
    return tuple(p if isinstance(p, PolicyVariant) else PolicyVariant.parse(p)
                 for p in policies)


@dataclass(frozen=True)
class PopulationSettings:
    """What the population study runs and where.

    Attributes
    ----------
    population
        A name in ``models/populations/`` or a TOML path.
    split
        The split drawn (``test`` by default: drivers no policy was tuned on).
    n
        Drivers drawn (the first n of the split).
    policies
        Policy names of :func:`hsc_verify.adapt.policies.make_policy` or
        :class:`PolicyVariant` (a name is the variant of no override).
    checkpoint
        DDPG checkpoint (default: the committed one).
    backend, n_jobs, scheduler
        The executor (:func:`hsc_verify.util.parallel.execute`).
    """

    population: str = "default"
    split: Split = Split.TEST
    n: int = 60
    policies: tuple[str | PolicyVariant, ...] = POPULATION_POLICIES
    checkpoint: str | None = None
    backend: str = "loky"
    n_jobs: int = -1
    scheduler: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "split", Split(self.split))
        object.__setattr__(self, "policies", _variants(self.policies))
        labels = [p.label for p in self.variants]
        if len(set(labels)) != len(labels):
            raise ConfigError("--policies", ",".join(labels), "names a policy twice")
        if not (isinstance(self.n, int) and self.n >= 1):
            raise ConfigError("--n", self.n, "must be an integer >= 1")
        if not self.policies:
            raise ConfigError("--policies", "", "needs at least one policy")

    @property
    def variants(self) -> tuple[PolicyVariant, ...]:
        """The policies as variants (after construction every item is one)."""
        return tuple(p for p in self.policies if isinstance(p, PolicyVariant))

    @property
    def labels(self) -> tuple[str, ...]:
        """The policies' labels, in order."""
        return tuple(p.label for p in self.variants)


@dataclass
class DriverOutcome:
    """One driver's runs (picklable): per policy its metrics or its error, and the
    hindsight switch's candidates."""

    index: int
    metrics: dict[str, dict[str, Any]] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)
    targets: np.ndarray = field(default_factory=lambda: np.zeros(0))
    candidate_tau: np.ndarray = field(default_factory=lambda: np.zeros(0))
    candidate_collision: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    seconds: float = 0.0


def run_driver(cfg_values: Mapping[str, Any], draw: DriverDraw,
               policies: Sequence[str | PolicyVariant], checkpoint: str | None) -> DriverOutcome:
    """A task: every policy and the hindsight switch against one drawn driver.

    A run that is refused or fails is recorded with its one-line message (the
    study goes on); a driver whose configuration is refused has every run so.
    """
    from ..adapt.switch import hindsight_switch
    from ..sim import run

    t0 = time.perf_counter()
    out = DriverOutcome(draw.index)
    variants = _variants(policies)
    try:
        cfg, setup, solver, driver = drawn_driver(cfg_values, draw.keys, draw.mode)
    except (ConfigError, ValueError) as exc:
        out.errors = dict.fromkeys([v.label for v in variants], str(exc).splitlines()[0])
        return out

    def run_with(policy: Any) -> Any:
        return run(setup, draw.w_HR, draw.w_AR0, solver, "linear", certify=False,
                   policy=policy, driver=driver)

    with blas_threads(1):
        for v in variants:
            try:
                m = run_with(v.make(cfg, checkpoint)).metrics
                out.metrics[v.label] = {k: m[k] for k in METRICS}
            except (ConfigError, SolverError, ValueError) as exc:
                out.errors[v.label] = str(exc).splitlines()[0]
        try:
            h = hindsight_switch(run_with, draw.w_HR)
            out.targets, out.candidate_tau = h.targets, h.int_abs_tau
            out.candidate_collision = h.collision
        except (SolverError, ValueError) as exc:
            out.errors["hindsight"] = str(exc).splitlines()[0]
    out.seconds = time.perf_counter() - t0
    return out


def _traced(k: int, cfg_values: Mapping[str, Any], keys: Sequence[tuple[str, Any]], mode: str,
            w_hr: float, w_ar0: float, policy: str | float, checkpoint: str | None
            ) -> tuple[int, Trace]:
    return k, trace_run(cfg_values, keys, mode, w_hr, w_ar0, policy, checkpoint)


def _worst_drivers(ds: xr.Dataset) -> list[int]:
    """The :data:`N_TRACED` drivers to trace: most avoidable collisions of the deployable
    policies, then the largest ratio."""
    dep = [p for p, n in enumerate(ds["policy"].values) if n != "clairvoyant"]
    avoid = ds["avoidable"].values[:, dep].sum(axis=1)
    r = ds["ratio"].values[:, dep]
    worst = np.where(np.isfinite(r), r, 0.0).max(axis=1) if r.size else np.zeros(len(avoid))
    order = sorted(range(len(avoid)), key=lambda i: (-avoid[i], -worst[i]))
    return order[:N_TRACED]


def _indexed(i: int, cfg_values: Mapping[str, Any], draw: DriverDraw,
             policies: Sequence[PolicyVariant], checkpoint: str | None
             ) -> tuple[int, DriverOutcome]:
    return i, run_driver(cfg_values, draw, policies, checkpoint)


def run_population(cfg: Config, st: PopulationSettings,
                   progress: Callable[[int, int], None] | None = None) -> xr.Dataset:
    """Run the study; return its data set (module docstring).

    Parameters
    ----------
    cfg
        The base configuration (the drivers' keys are set over it).
    st
        What to run and where.
    progress
        Called as ``progress(runs done, runs in all)`` as drivers finish.

    Raises
    ------
    ConfigError
        The population, a policy name or the checkpoint is refused (one line,
        before any run).
    """
    import joblib

    from ..util.parallel import execute

    t0 = time.perf_counter()
    pop = Population.load(st.population)
    for v in st.variants:  # refuse a bad name, override or checkpoint before any run
        v.make(cfg, st.checkpoint)
    draws = pop.draw(st.split, st.n)
    cfg_values = dict(cfg.values)
    per_driver = len(st.policies) + 22
    calls = (joblib.delayed(_indexed)(i, cfg_values, d, st.variants, st.checkpoint)
             for i, d in enumerate(draws))
    outcomes: dict[int, DriverOutcome] = {}
    for i, res in execute(calls, st.backend, st.n_jobs, st.scheduler, None, len(draws)):
        outcomes[i] = res
        if progress is not None:
            progress(len(outcomes) * per_driver, len(draws) * per_driver)
    ds = build_dataset(pop, draws, [outcomes[i] for i in range(len(draws))], st.labels, {})
    # time histories: the worst drivers (each traced policy and its hindsight switch), and
    # the two-point calibration runs of drivers.md (every mode, agreement, fixed)
    specs: list[tuple[str, str, tuple[tuple[str, Any], ...], str, float, float, str | float]]
    specs = []
    for i in _worst_drivers(ds):
        d, c = draws[i], float(ds["hindsight_c"].values[i])
        runs: list[str | float] = [p for p in TRACED_POLICIES if p in st.labels]
        runs += [] if math.isnan(c) else [c]
        specs += [(d.label, p if isinstance(p, str) else f"switch to {p:.2f}", d.keys, d.mode,
                   d.w_HR, d.w_AR0, p) for p in runs]
    if "robust" in st.labels:  # the model confidence over time, a few drivers per family
        for fam in sorted({d.family for d in draws}):
            for d in [d for d in draws if d.family == fam][:N_CONFIDENCE]:
                specs.append((d.label, CONFIDENCE_RUN, d.keys, d.mode, d.w_HR, d.w_AR0,
                              "robust"))
    two_point = (("driver.model", "two_point"),)
    specs += [(f"two_point calibration, {m}", "fixed", two_point, m, CALIBRATION_W,
               CALIBRATION_W, "fixed") for m in MODES]
    tcalls = (joblib.delayed(_traced)(k, cfg_values, *spec[2:], st.checkpoint)
              for k, spec in enumerate(specs))
    traces: dict[int, Trace] = {}
    for k, tr in execute(tcalls, st.backend, st.n_jobs, st.scheduler, None, len(specs)):
        traces[k] = tr
    ds.attrs.update({"population": pop.name, "split": st.split.value,
                     "n_drivers": len(draws), "n_runs": len(draws) * per_driver + len(specs),
                     "wall_seconds": time.perf_counter() - t0, "backend": st.backend,
                     "n_jobs": st.n_jobs, "seed": pop.seed})
    return with_traces(ds, [(sp[0], sp[1]) for sp in specs],
                       [traces[k] for k in range(len(specs))])


#: Plant steps between the samples kept of a traced run.
TRACE_EVERY = 10
#: Drivers whose runs are traced (the worst ones), and the policies traced.
N_TRACED = 3
TRACED_POLICIES = ("fixed", "infer", "robust")
#: Drivers per family whose robust run is traced for the model-confidence figure (the
#: first ones of the split).
N_CONFIDENCE = 2
#: The trace label of those runs.
CONFIDENCE_RUN = "robust (confidence)"
#: The swing (m) of the lateral position that counts as a reversal (oscillation measure).
REVERSAL_SWING = 0.1
#: The two-point calibration of drivers.md: agreement w_AR = w_HR = 0.2, fixed policy.
CALIBRATION_W = 0.2


@dataclass
class Trace:
    """A run's time histories, every :data:`TRACE_EVERY`-th plant step (picklable)."""

    t: np.ndarray
    X: np.ndarray
    y: np.ndarray
    tau_T: np.ndarray
    theta_H: np.ndarray
    w_AR: np.ndarray
    metrics: dict[str, Any]
    #: Per decision of a policy with an intent filter (else empty): its time (s), the
    #: belief's mean and 95 % interval of w_HR, and the model confidence (NaN without).
    decision_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    belief_mean: np.ndarray = field(default_factory=lambda: np.zeros(0))
    belief_lo: np.ndarray = field(default_factory=lambda: np.zeros(0))
    belief_hi: np.ndarray = field(default_factory=lambda: np.zeros(0))
    confidence: np.ndarray = field(default_factory=lambda: np.zeros(0))


def _beliefs(r: Any, setup: Any) -> dict[str, np.ndarray]:
    """The decisions' beliefs of a run (those whose record is an intent estimate)."""
    from ..estimate.intent import IntentEstimate

    rows = [(k, d.estimate) for k, d in r.decisions if isinstance(d.estimate, IntentEstimate)]
    dt = setup.mpc.sim_dt
    return {"decision_t": np.array([k * dt for k, _ in rows]),
            "belief_mean": np.array([e.mean for _, e in rows]),
            "belief_lo": np.array([e.interval[0] for _, e in rows]),
            "belief_hi": np.array([e.interval[1] for _, e in rows]),
            "confidence": np.array([np.nan if e.confidence is None else e.confidence
                                    for _, e in rows])}


def trace_run(cfg_values: Mapping[str, Any], keys: Sequence[tuple[str, Any]], mode: str,
              w_hr: float, w_ar0: float, policy: str | float, checkpoint: str | None
              ) -> Trace:
    """One run with its time histories: a policy name, or a switch target c (a number)."""
    from ..adapt.policies import make_policy
    from ..adapt.switch import SwitchPolicy
    from ..sim import run

    cfg, setup, solver, driver = drawn_driver(cfg_values, keys, mode)
    pol = (SwitchPolicy(float(policy)) if not isinstance(policy, str) else
           None if policy == "fixed" else make_policy(policy, cfg, checkpoint))
    with blas_threads(1):
        r = run(setup, w_hr, w_ar0, solver, "linear", certify=False, policy=pol,
                driver=driver)
    k = slice(TRACE_EVERY - 1, None, TRACE_EVERY)
    w_AR = np.repeat(r.w_AR, setup.mpc.steps_per_update)
    return Trace(r.t[k], r.X[k], r.y[k], r.tau_T[k], r.intents[k, 0], w_AR[k],
                 {m: r.metrics[m] for m in METRICS}, **_beliefs(r, setup))


def reversals(x: np.ndarray, swing: float) -> int:
    """Reversals of a history: its direction changes after a swing of at least ``swing``
    (a hysteresis, so that small corrections do not count). A swerve out and back is one."""
    n, ref, direction = 0, float(x[0]), 0
    for v in x[1:]:
        d = float(v) - ref
        if (direction >= 0 and d <= -swing) or (direction <= 0 and d >= swing):
            n += direction != 0
            direction, ref = (1 if d > 0 else -1), float(v)
        elif direction * d > 0:
            ref = float(v)
    return n


def with_traces(ds: xr.Dataset, labels: Sequence[tuple[str, str]], traces: Sequence[Trace]
                ) -> xr.Dataset:
    """``ds`` with the traced runs: dims ``trace`` and ``sample``; coordinates
    ``trace_driver``, ``trace_policy``; the histories and each run's metrics."""
    n = min((tr.t.size for tr in traces), default=0)
    out = ds.assign_coords(trace_driver=("trace", [a for a, _ in labels]),
                           trace_policy=("trace", [b for _, b in labels]))
    for name in ("t", "X", "y", "tau_T", "theta_H", "w_AR"):
        out[f"trace_{name}"] = (("trace", "sample"),
                                np.array([getattr(tr, name)[:n] for tr in traces]).reshape(
                                    len(traces), n))
    for m in METRICS:
        out[f"trace_{m}"] = ("trace", np.array([float(tr.metrics[m]) for tr in traces]))
    out["trace_reversals"] = ("trace", np.array([reversals(tr.y, REVERSAL_SWING)
                                                 for tr in traces]))
    nd = max((tr.decision_t.size for tr in traces), default=0)
    for name in ("decision_t", "belief_mean", "belief_lo", "belief_hi", "confidence"):
        v = np.full((len(traces), nd), np.nan)
        for j, tr in enumerate(traces):
            a = getattr(tr, name)
            v[j, :a.size] = a
        out[f"trace_{name}"] = (("trace", "decision"), v)
    return out


def _coordinate(value: Any) -> float:
    """A drawn value as a number: ``"none"`` as +inf (never limited)."""
    if value is None or value == "none":
        return math.inf
    return float(value)


def build_dataset(pop: Population, draws: Sequence[DriverDraw],
                  outcomes: Sequence[DriverOutcome], policies: Sequence[str],
                  meta: dict[str, Any]) -> xr.Dataset:
    """The study's labelled data set (module docstring) from its outcomes."""
    import xarray as xr

    from ..adapt.switch import HindsightSwitch

    N, P = len(draws), len(policies)
    vals = {k: np.full((N, P), np.nan) for k in METRICS}
    err = np.full((N, P), "", dtype=object)
    cand_tau, cand_coll = np.full((N, 22), np.nan), np.zeros((N, 22), bool)
    targets = np.full((N, 22), np.nan)
    hs_c, hs_v, ranked = np.full(N, np.nan), np.full(N, np.nan), np.zeros(N, bool)
    for i, o in enumerate(outcomes):
        for p, name in enumerate(policies):
            if name in o.metrics:
                for k in METRICS:
                    vals[k][i, p] = float(o.metrics[name][k])
            err[i, p] = o.errors.get(name, "")
        if o.targets.size:
            h = HindsightSwitch(draws[i].w_HR, o.targets, o.candidate_tau, o.candidate_collision)
            targets[i], cand_tau[i], cand_coll[i] = h.targets, h.int_abs_tau, h.collision
            ranked[i] = h.ranked
            if h.ranked:
                hs_c[i], hs_v[i] = h.c, h.value
    coll = vals["collision"]
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(ranked[:, None], vals["int_abs_tau_t"] / hs_v[:, None], np.nan)
    avoid = (coll == 1.0) & ranked[:, None]
    coords: dict[str, Any] = {
        "driver": [d.label for d in draws], "policy": list(policies),
        "candidate": np.arange(22),
        "family": ("driver", [d.family for d in draws]),
        "mode": ("driver", [d.mode for d in draws]),
        "w_HR": ("driver", [d.w_HR for d in draws]),
        "w_AR0": ("driver", [d.w_AR0 for d in draws]),
    }
    for key in pop.keys:
        coords[key] = ("driver", [_coordinate(dict(d.keys)[key]) if key in dict(d.keys)
                                  else math.nan for d in draws])
    data = {k: (("driver", "policy"), v) for k, v in vals.items() if k != "collision"}
    data.update(
        collision=(("driver", "policy"), coll == 1.0),
        ratio=(("driver", "policy"), ratio), avoidable=(("driver", "policy"), avoid),
        error=(("driver", "policy"), err.astype(str)),
        hindsight_c=("driver", hs_c), hindsight_int_abs_tau_t=("driver", hs_v),
        hindsight_ranked=("driver", ranked),
        candidate_target=(("driver", "candidate"), targets),
        candidate_int_abs_tau_t=(("driver", "candidate"), cand_tau),
        candidate_collision=(("driver", "candidate"), cand_coll),
        seconds=("driver", np.array([o.seconds for o in outcomes])),
    )
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update({k: (str(v) if v is None else v) for k, v in meta.items()})
    ds.attrs["not_deployable"] = "clairvoyant (reads w_HR), hindsight switch (reads every run)"
    return ds
