"""``hsc-verify evaluate``: the intent-adaptation policies, run and compared (adaptation.md).

Two parts, one command.

**The paper's Figs 9/10** (cases ``fig10``, ``mirrored``, ``held_out`` of
:data:`PAPER_CASES`), each run with ``fixed``, ``rule``, ``ddpg`` and the
``agreement`` bound (the automation's weights equal to the human's from the
start, fixed), the paper's claims about the learned policy
(:func:`~hsc_verify.reports.evaluate_tables.paper_claims`) and the paper-like
figures. Cases:

- ``fig10``: every mode, w_HR = 0.2, w_AR0 = 0.8 (the neutral one is the
  paper's Fig. 9 case);
- ``mirrored``: every mode, w_HR = 0.8, w_AR0 = 0.2 (the rule cannot help:
  it only moves the automation toward the left path);
- ``held_out``: every mode, w_HR in :data:`~hsc_verify.adapt.env.HELD_OUT_W_HR`
  (outside the training distribution's support), w_AR0 = 1 - w_HR.

**The standard case set** of adaptation.md ("Evaluation"): every mode and
human w_HR in :data:`STANDARD_W_HR` with w_AR0 = 1 - w_HR (21 cases; it holds
the Fig. 10 and the mirrored cases; the w_HR = 0.55 humans collide even in
agreement and are reported, not ranked: :data:`UNRANKED_W_HR`), run with
every column of :data:`COLUMNS`: ``fixed``, ``rule``, ``ddpg``, ``ddpg
(previous)`` (the previous default checkpoint ``models/ddpg_v2``, format 2,
when present), ``bisection``, ``infer``, ``robust`` (adaptation.md: with
the exact game driver it must stay within 1.05 x infer), the clairvoyant reference
(:data:`~hsc_verify.adapt.policies.CLAIRVOYANT_LABEL`) and ``agreement`` in
the complete-information game (``estimation.automation_game = true``), and
``infer`` and the clairvoyant in the ``belief`` game. Each run's ∫|τ_T| dt is
given as a ratio to the clairvoyant reference of the same case, game and
noise seed (:mod:`~hsc_verify.reports.evaluate_tables`).

- *noise off*: ``estimation.enabled = false`` (the automation sees the exact
  state; ``infer`` still runs its intent filter on the exact τ_T);
- *noise on*: ``estimation.enabled = true`` and ``sensors.noise = true``, the
  same runs for each of ``n_seeds`` sensor-noise seeds per case, drawn by
  :func:`case_seeds` (every column of a case shares its seeds: common random
  numbers, so the ratio of a seed's run to the clairvoyant run with the same
  seed is a paired comparison).

The learned policy's claims (issue 11: it beats bisection on every ranked
case, its geometric-mean ratio to the clairvoyant is at most 1.4 noise off and
1.5 noise on, no collision where agreement does not collide, and its distance
to infer and to the reference: :func:`~hsc_verify.reports.evaluate_claims.project_claims`)
and the acceptance claims of the intent filter (issue 10,
:func:`~hsc_verify.reports.evaluate_claims.acceptance_claims`) are computed
from the measured tables; a ✗ is a finding, not an error: the command exits 0.

Every run is the real closed loop (:func:`hsc_verify.sim.run`, exact
equilibrium, linear plant, certified: KKT residual and Nash gap per update),
one BLAS thread. The runs go through the sweep engine of
:mod:`hsc_verify.maps.sweep` (joblib ``loky`` processes by default, ``dask`` or
``sequential`` by the same switch), one task per case and noise setting
(all its columns and seeds); results are put back in the plan's order, so
``evaluation.json`` does not depend on the backend, the worker count or the
completion order (the runs are deterministic: same numbers bit for bit).

Outputs in ``--out``: ``evaluation.json`` (every number), ``evaluation.md``
(claims with their verdicts, the tables), the paper-like figures
``fig9_neutral.png``, ``fig10.png``, ``fig10_mirrored.png``, ``held_out.png``
and the standard set's ``ratio_heatmap.png``, ``ratio_heatmap_noise.png``,
``w_AR_traces.png`` (:mod:`~hsc_verify.reports.evaluate_figures`).

Run time, measured on 2 cores (loky, an otherwise idle machine): about 15 s
for the paper part and the noise-off set (with the figures), plus about 7 s
per noise seed (189 runs); with the default :attr:`EvaluateSettings.n_seeds`
= 16 the whole command took 113-126 s (118-126 s with the ddpg (previous)
column and the belief-observing ddpg, which runs its own intent filter),
within the 3 minutes aimed at (a
loaded machine is slower: with other jobs on both cores 6 seeds took 150 s).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..adapt.env import HELD_OUT_W_HR, EpisodeDistribution
from ..config import Config, ConfigError, shown_path
from ..params import MODES
from ..sim import Setup, run
from ..studies.evaluation import (
    EvalRow,
    RunTrace,
    Spec,
    case_config,
    episode_return,
    execute,
    run_task,
)
from ..util.atomic import atomic_write_text
from ..util.blas import blas_threads
from ..util.parallel import BACKENDS
from ._report import Verdict, executor_options, names
from .evaluate_claims import acceptance_claims, project_claims

__all__ = [
    "COLUMNS",
    "PAPER_CASES",
    "PAPER_POLICIES",
    "STANDARD_W_HR",
    "UNRANKED_W_HR",
    "EvaluateSettings",
    "RunTrace",
    "Spec",
    "case_seeds",
    "evaluate",
    "evaluate_command",
    "plan",
    "run_task",
]

#: The policies of the paper part; ``agreement`` is the bound with w_A = w_H throughout.
PAPER_POLICIES: tuple[str, ...] = ("fixed", "rule", "ddpg", "agreement")
#: (group, mode, w_HR, w_AR0) of every case of the paper part.
PAPER_CASES: tuple[tuple[str, str, float, float], ...] = (
    *(("fig10", m, 0.2, 0.8) for m in MODES),
    *(("mirrored", m, 0.8, 0.2) for m in MODES),
    *(("held_out", m, w, round(1.0 - w, 10)) for w in HELD_OUT_W_HR for m in MODES),
)
#: The humans of the standard case set (adaptation.md), w_AR0 = 1 - w_HR.
STANDARD_W_HR: tuple[float, ...] = (0.0, 0.13, 0.2, 0.55, 0.8, 0.87, 1.0)
#: Humans of the standard set that collide even in agreement: reported, not ranked.
UNRANKED_W_HR: tuple[float, ...] = (0.55,)
#: The columns (policy, automation_game) of the standard set's tables, in order.
COLUMNS: tuple[tuple[str, str], ...] = (
    ("fixed", "true"), ("rule", "true"), ("ddpg", "true"), ("ddpg_previous", "true"),
    ("bisection", "true"),
    ("infer", "true"), ("robust", "true"), ("clairvoyant", "true"), ("agreement", "true"),
    ("infer", "belief"), ("clairvoyant", "belief"),
)
#: How :func:`case_seeds` draws a case's noise seeds (written into the reports).
SEED_GENERATOR = ("numpy.random.default_rng([base_seed, index of the mode in (assistive, "
                  "neutral, active_safety), round(1000 w_HR)]).integers(0, 2**31, size=n_seeds)")
#: Fixed automation weights of the assistive-mode context sweep (human w_HR = 0.2).
SWEEP_W_AR: tuple[float, ...] = (0.0, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0)


@dataclass(frozen=True)
class EvaluateSettings:
    """What ``hsc-verify evaluate`` runs, and where.

    Attributes
    ----------
    n_seeds
        Sensor-noise seeds per case of the noise-on set (0: no noise-on set).
        The default keeps the whole command near 3 min on 2 cores (module
        docstring).
    base_seed
        Seed of the generator of every case's noise seeds (:func:`case_seeds`).
    modes, humans
        The standard set's modes and human weights w_HR (w_AR0 = 1 - w_HR);
        subsets make a quick run (the acceptance claims then cover only them).
    paper
        Run the paper part (Figs 9/10, its claims and figures).
    backend, n_jobs, scheduler
        The sweep engine's backend (``loky``, ``dask``, ``sequential``),
        workers (-1: all cores) and Dask scheduler address (see
        :func:`hsc_verify.maps.sweep.compute_map`).
    previous
        Rank the previous default checkpoint (``models/ddpg_v2``) as the
        column ``ddpg (previous)`` when it is present.
    """

    n_seeds: int = 16
    base_seed: int = 20_240_610
    modes: tuple[str, ...] = MODES
    humans: tuple[float, ...] = STANDARD_W_HR
    paper: bool = True
    backend: str = "loky"
    n_jobs: int = -1
    scheduler: str | None = None
    previous: bool = True

    def __post_init__(self) -> None:
        if int(self.n_seeds) != self.n_seeds or self.n_seeds < 0:
            raise ConfigError("--seeds", self.n_seeds, "must be an integer >= 0")
        for m in self.modes:
            if m not in MODES:
                raise ConfigError("--modes", m, "must be one of " + ", ".join(MODES))
        for w in self.humans:
            if not 0.0 <= w <= 1.0:
                raise ConfigError("--humans", w, "must be weights in [0, 1]")
        if self.backend not in BACKENDS:
            raise ConfigError("--backend", self.backend,
                              "must be 'loky', 'dask' or 'sequential'")
        if not (self.modes and self.humans):
            raise ConfigError("--humans", list(self.humans), "the standard set is empty")

    @property
    def columns(self) -> tuple[tuple[str, str], ...]:
        """The standard set's columns: :data:`COLUMNS`, without ``ddpg_previous`` when
        it is not asked for or its checkpoint is absent."""
        from ..adapt.policies import previous_checkpoint

        keep = self.previous and (previous_checkpoint() / "policy.json").is_file()
        return tuple(c for c in COLUMNS if keep or c[0] != "ddpg_previous")

    @property
    def cases(self) -> list[tuple[str, float, float]]:
        """(mode, w_HR, w_AR0) of the standard set, mode-major."""
        return [(m, float(w), round(1.0 - float(w), 10)) for m in self.modes
                for w in self.humans]


def case_seeds(base_seed: int, mode: str, w_hr: float, n: int) -> list[int]:
    """The sensor-noise seeds of one case of the standard set.

    numpy's PCG64 (``numpy.random.default_rng``) seeded with the sequence
    [base_seed, index of the mode in MODES, round(1000 w_HR)] draws n
    integers in [0, 2^31). The first k seeds do not depend on n (a run with
    fewer seeds is a prefix of one with more).
    """
    rng = np.random.default_rng([int(base_seed), MODES.index(mode), round(1000 * w_hr)])
    return [int(s) for s in rng.integers(0, 2**31, size=int(n))]


def plan(settings: EvaluateSettings) -> tuple[list[Spec], list[tuple[str, Spec]]]:
    """The unique runs, and (part, spec) of every row of the report, in order.

    ``part`` is a paper group (``fig10``, ``mirrored``, ``held_out``),
    ``standard`` (noise off) or ``noise``.
    """
    rows: list[tuple[str, Spec]] = []
    if settings.paper:
        for group, mode, w_hr, w_ar0 in PAPER_CASES:
            for pol in PAPER_POLICIES:
                rows.append((group, Spec(mode, w_hr, w_ar0, pol, trace=group != "held_out")))
    columns = settings.columns
    for mode, w_hr, w_ar0 in settings.cases:
        for pol, game in columns:
            rows.append(("standard", Spec(mode, w_hr, w_ar0, pol, game)))
    for mode, w_hr, w_ar0 in settings.cases:
        for seed in case_seeds(settings.base_seed, mode, w_hr, settings.n_seeds):
            for pol, game in columns:
                rows.append(("noise", Spec(mode, w_hr, w_ar0, pol, game, seed)))
    unique: dict[tuple[Any, ...], Spec] = {}
    for _, sp in rows:
        old = unique.get(sp.key)
        if old is None or (sp.trace and not old.trace):
            unique[sp.key] = sp
    return list(unique.values()), rows


# ------------------------------------------------------------------ evaluate
def evaluate(cfg: Config, checkpoint: str | Path | None, out: str | Path,
             progress: bool = False, settings: EvaluateSettings | None = None
             ) -> dict[str, Any]:
    """Run every case and policy; write the tables, the report and the figures.

    Parameters
    ----------
    cfg
        Configuration (the checkpoint's decision period must match it).
    checkpoint
        DDPG checkpoint directory (default ``models/ddpg_default``).
    out
        Output directory.
    progress
        Show a progress bar on stderr.
    settings
        What to run and where (default :class:`EvaluateSettings`).

    Returns
    -------
    dict
        The content of ``evaluation.json`` (where the file writes a
        non-finite number as its string, e.g. the interval of one seed).
    """
    from ..adapt.policies import CLAIRVOYANT_LABEL, POLICY_LABELS, make_policy
    from . import evaluate_figures as figures
    from . import evaluate_tables as tables
    from .evaluate_markdown import report_markdown

    st = EvaluateSettings() if settings is None else settings
    ddpg = make_policy("ddpg", cfg, checkpoint)  # refused here, in one line, before any run
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    specs, rows_plan = plan(st)
    ckpt = None if checkpoint is None else str(checkpoint)
    results = execute(cfg, ckpt, specs, st.backend, st.n_jobs, st.scheduler, progress)
    by_key = {sp.key: res for sp, res in zip(specs, results, strict=True)}
    parts: dict[str, list[EvalRow]] = {"paper": [], "standard": [], "noise": []}
    traces: dict[tuple[str, str], dict[str, RunTrace]] = {}
    for part, sp in rows_plan:
        row, trace = by_key[sp.key]
        if part in ("standard", "noise"):
            parts[part].append(row)
            continue
        parts["paper"].append(replace(row, group=part))
        if trace is not None:
            traces.setdefault((part, sp.mode), {})[sp.policy] = trace
    result: dict[str, Any] = {"checkpoint": _checkpoint_meta(ddpg)}
    if ("ddpg_previous", "true") in st.columns:
        from ..adapt.policies import previous_checkpoint

        result["previous_checkpoint"] = _checkpoint_meta(
            make_policy("ddpg", cfg, previous_checkpoint()))
    if st.paper:
        result.update(_paper_part(cfg, ddpg, parts["paper"]))
    columns = st.columns
    labels = {f"{p}|{g}": tables.column_label(p, g, POLICY_LABELS) for p, g in columns}
    std = tables.standard_table(parts["standard"], columns, UNRANKED_W_HR)
    noisy = (tables.noise_table(parts["noise"], columns, UNRANKED_W_HR)
             if parts["noise"] else None)
    result["standard"] = {
        "cases": [list(c) for c in st.cases], "unranked_w_hr": list(UNRANKED_W_HR),
        "columns": [list(c) for c in columns], "labels": labels,
        "clairvoyant_label": CLAIRVOYANT_LABEL,
        "reference": "each run's ∫|τ_T| dt over the clairvoyant run of the same case, game "
                     "(automation_game) and noise seed", "rows": parts["standard"], **std}
    result["noise"] = {
        "n_seeds": st.n_seeds, "base_seed": st.base_seed,
        "seed_generator": SEED_GENERATOR, "rows": parts["noise"], **(noisy or {})}
    result["acceptance"] = acceptance_claims(result["standard"], noisy,
                                                    complete=_complete(st))
    result["project_claims"] = project_claims(result["standard"], noisy,
                                              complete=_complete(st))
    result["settings"] = {"n_seeds": st.n_seeds, "base_seed": st.base_seed,
                          "modes": list(st.modes), "humans": list(st.humans),
                          "paper": st.paper, "previous": ("ddpg_previous", "true") in columns}
    result["tolerance"] = {"rtol": 1e-6, "note": "evaluate on the same checkpoint reproduces "
                           "every number to this relative tolerance (deterministic closed loop, "
                           "actor and seeded sensors, whatever the backend)"}
    atomic_write_text(out / "evaluation.json", compact_json(result) + "\n")
    figs = figures.make_figures(cfg, traces, result, out)
    atomic_write_text(out / "evaluation.md", report_markdown(result, figs))
    return result


def _complete(st: EvaluateSettings) -> bool:
    """True when the standard set is the whole one (the acceptance is then decided on it)."""
    return set(st.modes) == set(MODES) and set(st.humans) == set(STANDARD_W_HR)


def _checkpoint_meta(ddpg: Any) -> dict[str, Any]:
    side = ddpg.sidecar
    return {"path": shown_path(str(ddpg.source)), "sha256": side.get("sha256"),
            "episodes_done": side.get("episodes_done"),
            "seed": side.get("settings", {}).get("seed"), "training_s": side.get("training_s"),
            "episode_distribution": side.get("episode_distribution")}


def _paper_part(cfg: Config, ddpg: Any, rows: list[EvalRow]) -> dict[str, Any]:
    """The paper part's keys of ``evaluation.json``."""
    from .evaluate_tables import paper_claims

    side = ddpg.sidecar
    raw = side.get("episode_distribution")
    if raw is not None and "population" in raw:  # trained over a population of drivers
        outside = None
    else:
        dist = EpisodeDistribution() if raw is None else EpisodeDistribution.from_dict(raw)
        outside = [not dist.contains(w) for w in HELD_OUT_W_HR]
    return {"held_out_w_hr": list(HELD_OUT_W_HR),
            "held_out_outside_training_support": outside,
            "policies": list(PAPER_POLICIES), "rows": rows, "claims": paper_claims(rows),
            "assistive_sweep": assistive_sweep(cfg)}


def assistive_sweep(cfg: Config) -> list[dict[str, Any]]:
    """Context for the assistive claim: fixed w_AR against the human w_HR = 0.2.

    Shows which constant automation weight gives the lowest RMS lateral error
    to the human's path and the highest eq. 10 return.
    """
    from ..solvers.exact import ExactSolver

    cfg = case_config(cfg.values, False)
    out = []
    with blas_threads(1):
        for w in SWEEP_W_AR:
            setup = Setup.build(cfg, "assistive")
            r = run(setup, 0.2, w, ExactSolver(), "linear", certify=False)
            out.append({"w_AR": w, "rms_lat_err_human": r.metrics["rms_lat_err_human"],
                        "int_abs_tau_t": r.metrics["int_abs_tau_t"],
                        "return": episode_return(setup, r, cfg["adapt.hold_steps"],
                                                 cfg["adapt.reward_scale"])})
    return out


def _leaf(v: Any) -> bool:
    """A value written on one line: a scalar, or a container of scalars and
    lists of scalars (a row, a cell), or anything short."""
    def scalar(x: Any) -> bool:
        return not isinstance(x, (dict, list))

    if scalar(v):
        return True
    items = v.values() if isinstance(v, dict) else v
    if all(scalar(x) or (isinstance(x, list) and all(map(scalar, x))) for x in items):
        return True
    return len(json.dumps(v)) <= 160


def compact_json(obj: Any, level: int = 0) -> str:
    """Indented JSON with every row, cell and short container on one line.

    One run per line keeps ``evaluation.json`` small and its diffs readable;
    non-finite numbers are written as strings (:func:`hsc_verify.util.jsonable.jsonable`).
    """
    from ..util.jsonable import jsonable

    obj = jsonable(obj) if level == 0 else obj
    if _leaf(obj):
        return json.dumps(obj, ensure_ascii=False)
    pad, end = " " * (level + 1), " " * level
    if isinstance(obj, dict):
        body = [f"{pad}{json.dumps(k)}: {compact_json(v, level + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(body) + "\n" + end + "}"
    return "[\n" + ",\n".join(pad + compact_json(v, level + 1) for v in obj) + "\n" + end + "]"


# ------------------------------------------------------------------- command
def settings_from_args(args: argparse.Namespace) -> EvaluateSettings:
    """The :class:`EvaluateSettings` of the ``evaluate`` options (absent ones: defaults)."""
    st = EvaluateSettings()
    kw: dict[str, Any] = {}
    if getattr(args, "seeds", None) is not None:
        kw["n_seeds"] = args.seeds
    if getattr(args, "modes", None):
        kw["modes"] = names(args.modes)
    if getattr(args, "humans", None):
        try:
            kw["humans"] = tuple(float(w) for w in args.humans.split(",") if w.strip())
        except ValueError:
            raise ConfigError("--humans", args.humans, "must be comma-separated numbers") \
                from None
    if getattr(args, "no_paper", False):
        kw["paper"] = False
    return replace(st, **kw, **executor_options(args))


def _claim_line(c: Verdict) -> str:
    """An acceptance verdict's line of the command's summary."""
    mark = {True: "✓", False: "✗", None: "–"}[c.passed]
    return f"  {mark} {c.claim}: {c.measured} (bound {c.tolerance})"


def evaluate_command(cfg: Config, args: argparse.Namespace) -> int:
    """``hsc-verify evaluate [--checkpoint DIR] --out DIR [--seeds N] ...``: exit 0.

    A claim that does not hold is a finding of the report, not an error.
    """
    st = settings_from_args(args)
    quiet = bool(getattr(args, "quiet", False))
    t0 = time.perf_counter()
    res = evaluate(cfg, args.checkpoint, args.out, progress=not quiet and sys.stderr.isatty(),
                   settings=st)
    secs = time.perf_counter() - t0
    lines = [f"evaluation written to {args.out} in {secs:.0f} s"]
    if res.get("claims"):
        n_ok = sum(c["holds"] for c in res["claims"])
        lines.append(f"paper claims (ddpg): {n_ok} of {len(res['claims'])} hold")
        lines += [f"  {'✓' if c['holds'] else '✗'} {c['claim']}" for c in res["claims"]]
    pc = res["project_claims"]
    req = [c for c in pc if c.bound.kind == "acceptance"]
    lines.append(f"learned-policy claims (issue 11): {sum(c.passed is True for c in req)} "
                 f"of {len(req)} hold")
    lines += [_claim_line(c) for c in pc]
    acc = res["acceptance"]
    lines.append(f"intent-filter acceptance (issue 10): {sum(c.passed is True for c in acc)} "
                 f"of {len(acc)} hold")
    lines += [_claim_line(c) for c in acc]
    print("\n".join(lines))
    return 0
