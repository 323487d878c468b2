"""``hsc-verify friction``: the friction study of nonlinear_game.md.

Where does the linear game's plan stop being safe, and does the nonlinear
game keep it? Over road friction ``plant.mu`` and forward speed
``plant.v_x``, in every mode, the agents in agreement (w_HR = w_AR = 0.2)
drive the nonlinear plant predicting either with the linear ZOH model or
with the nonlinear model (C/GMRES); see
:mod:`~hsc_verify.studies.friction`.

Writes into ``--out DIR``:

- ``friction.nc``: the data set (dims ``mu``, ``v_x``, ``mode``,
  ``prediction``; time histories on ``time``), written atomically once every
  run is done;
- ``friction_outcomes.png``, ``friction_paths.png``
  (:mod:`~hsc_verify.reports.friction.figures`);
- ``friction.md`` and ``friction.json``: the claims derived from the data
  set (:mod:`~hsc_verify.reports.friction.markdown`) and every run.

Exit status 0 (the claims are findings), 2 on a configuration error.

Run time: the default grid (7 friction values x 2 speeds x 3 modes x 2
prediction models = 84 runs, and the Newton re-runs of the C/GMRES runs that
lag) takes about 4.5 minutes on 2 cores (the command
prints its run count and wall time); it is a separate command, not part of
``reproduce``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from ...config import Config, ConfigError
from ...studies.friction import METRICS, PREDICTIONS, FrictionSettings, run_study
from .._report import (
    executor_options,
    names,
    study_command,
    study_report,
    study_wrote,
)
from .markdown import BETA_MAX

__all__ = ["BETA_MAX", "METRICS", "PREDICTIONS", "FrictionSettings", "friction_command",
           "friction_study", "settings_from_args"]


def friction_study(cfg: Config, out: str | Path, settings: FrictionSettings | None = None, *,
                   progress: bool = False) -> dict[str, Any]:
    """Run the study and write its data set, figures and report into ``out``.

    Returns
    -------
    dict
        The payload written to ``friction.json``.
    """
    from .figures import make_figures
    from .markdown import derive_claims, markdown, payload

    def render(ds: Any, out: Path) -> tuple[dict[str, Any], str]:
        figs = make_figures(ds, cfg, out, BETA_MAX)
        claims = derive_claims(ds, BETA_MAX)
        return payload(ds, claims, figs), markdown(ds, claims, figs)

    st = settings or FrictionSettings()
    return study_report("friction", run_study, render, cfg, out, st, st.n_runs, progress)


def _floats(name: str, text: str | None) -> tuple[float, ...] | None:
    if not text:
        return None
    try:
        return tuple(float(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise ConfigError(name, text, "must be comma-separated numbers") from None


def settings_from_args(args: argparse.Namespace) -> FrictionSettings:
    """The :class:`FrictionSettings` of the ``friction`` options (absent ones: defaults).

    Raises
    ------
    ConfigError
        For a bad friction, speed, mode, prediction or solver (one line).
    """
    kw: dict[str, Any] = {}
    for opt, name in (("mus", "mus"), ("speeds", "speeds")):
        v = _floats(f"--{opt}", getattr(args, opt, None))
        if v is not None:
            kw[name] = v
    for opt in ("modes", "predictions"):
        v = names(getattr(args, opt, None))
        if v is not None:
            kw[opt] = v
    for name in ("solver", "gap_every"):
        if getattr(args, name, None) is not None:
            kw[name] = getattr(args, name)
    return replace(FrictionSettings(), **kw, **executor_options(args))


def friction_command(cfg: Config, args: argparse.Namespace) -> int:
    """``hsc-verify friction --out DIR [--mus ...] ...``: exit 0 (findings, not checks)."""
    p, t0 = study_command(friction_study, cfg, args, settings_from_args(args))
    m, c = p["meta"], p["claims"]
    out = Path(args.out)
    lines = [f"friction study: {m['n_runs']} runs ({len(p['mu'])} friction values × "
             f"{len(p['v_x'])} speeds × {len(p['modes'])} modes × {len(p['predictions'])} "
             f"prediction models) in {m['wall_seconds']:.1f} s "
             f"({time.perf_counter() - t0:.1f} s with figures and report)"]
    for pred in ("linear", "nonlinear"):
        first = c.get(f"{pred}_first_unsafe", {})
        if first:
            lines.append(f"  {pred} prediction: first unsafe μ per speed: " + ", ".join(
                f"{v:g} m/s: {'none' if mu is None else f'{mu:g}'}" for v, mu in first.items()))
    lines.append(f"  nonlinear game keeps safe {len(c['kept'])} cell(s) the linear game's plan "
                 f"loses; the reverse: {len(c['lost'])}")
    lines += study_wrote(out, "friction", p)
    print("\n".join(lines))
    return 0
