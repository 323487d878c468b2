"""``hsc-verify conflicts``: the conflict study of conflicts.md.

In each mode the human and the automation in weight agreement (w_HR = w_AR
= 0.2 at the start) meet every conflict form beyond the weights — an
agent's narrow or wide perception of the obstacle, a late or early swerve,
late detection, the human's reaction delay, a kick-back torque, a crosswind
gust — at every severity, with the policies fixed, rule, ddpg and infer.

Writes into ``--out DIR``:

- ``conflicts.nc``: the data set (dims ``conflict``, ``severity``, ``mode``,
  ``policy``; :mod:`~hsc_verify.studies.conflicts`), written atomically
  once every run is done;
- ``<form>_grid.png`` and ``<form>_worst.png`` per form
  (:mod:`~hsc_verify.reports.conflicts.figures`);
- ``conflicts.md`` and ``conflicts.json``: what was run, per-form tables, and
  the claims table, derived from the data set
  (:mod:`~hsc_verify.reports.conflicts.markdown`).

Exit status 0 (the claims are findings; robust's "no collision where fixed
has none" is a check, whose verdict the report and ``reproduce`` show), 2 on a
configuration error, 130 on an interrupt (nothing is written before the runs
are done).

Run time: the full study (27 distinct configurations × 3 modes × 5 policies =
405 runs, plus 18 runs again for the time histories) takes well under the
5-minute budget on 2 cores; the command prints its run count and wall time.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from ...config import Config, ConfigError
from ...studies.conflicts import FORMS, STUDY_POLICIES, Form, StudySettings, form_by_name, run_study
from .._report import (
    executor_options,
    names,
    study_command,
    study_report,
    study_wrote,
)

__all__ = ["FORMS", "STUDY_POLICIES", "Form", "StudySettings", "conflict_study",
           "conflicts_command", "form_by_name", "run_study", "settings_from_args"]


def conflict_study(cfg: Config, out: str | Path, settings: StudySettings | None = None, *,
                   progress: bool = False) -> dict[str, Any]:
    """Run the study and write its data set, figures and report into ``out``.

    Parameters
    ----------
    cfg
        The base configuration.
    out
        Output directory (created).
    settings
        What to run (default: the whole study of conflicts.md).
    progress
        A tqdm bar on stderr.

    Returns
    -------
    dict
        The payload written to ``conflicts.json``.
    """
    from .figures import make_figures
    from .markdown import derive_claims, markdown, payload, worse_than_fixed

    def render(ds: Any, out: Path) -> tuple[dict[str, Any], str]:
        figs = make_figures(ds, cfg, out)
        claims, safety = derive_claims(ds), worse_than_fixed(ds)
        return payload(ds, claims, safety, figs), markdown(ds, claims, safety, figs)

    return study_report("conflicts", run_study, render, cfg, out, settings or StudySettings(), None,
                        progress)


def settings_from_args(args: argparse.Namespace) -> StudySettings:
    """The :class:`StudySettings` of the ``conflicts`` options (absent ones: defaults).

    Raises
    ------
    ConfigError
        For an unknown form, mode or policy, or a bad severity index (one line).
    """
    kw: dict[str, Any] = {}
    for opt, name in (("forms", "forms"), ("modes", "modes"), ("policies", "policies")):
        v = names(getattr(args, opt, None))
        if v is not None:
            kw[name] = v
    sev = names(getattr(args, "severities", None))
    if sev is not None:
        try:
            kw["severities"] = tuple(int(s) for s in sev)
        except ValueError:
            raise ConfigError("--severities", args.severities,
                              "must be comma-separated indices 0..3") from None
    if getattr(args, "checkpoint", None):
        kw["checkpoint"] = args.checkpoint
    return replace(StudySettings(), **kw, **executor_options(args))


def conflicts_command(cfg: Config, args: argparse.Namespace) -> int:
    """``hsc-verify conflicts --out DIR [--forms ...] ...``: exit 0 (findings, not checks)."""
    p, t0 = study_command(conflict_study, cfg, args, settings_from_args(args))
    m = p["meta"]
    out = Path(args.out)
    lines = [f"conflict study: {m['n_runs']} runs ({m['n_distinct_configurations']} distinct "
             f"configurations × {len(p['modes'])} modes × {len(p['policies'])} policies, "
             f"plus {m['n_trace_runs']} for the time histories) in {m['wall_seconds']:.1f} s "
             f"({time.perf_counter() - t0:.1f} s with figures and report)"]
    for c in (v.record for v in p["claims"]):
        bp = c["best_pair"]
        best = ("nothing resolves it" if bp is None else
                f"best {bp['mode']} × {bp['policy']} (∫|τ_T| {bp['mean_int_abs_tau_t']:.3g} "
                f"N·m·s, clearance {bp['min_clearance']:+.2f} m)")
        lines.append(f"  {c['form']}: modes {', '.join(c['modes_resolving']) or 'none'}; "
                     f"policies {', '.join(c['policies_resolving']) or 'none'}; {best}; "
                     f"{len(c['not_resolved'])} mode × policy pairs collide")
    lines += study_wrote(out, "conflicts", p)
    print("\n".join(lines))
    return 0
