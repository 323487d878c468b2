"""``hsc-verify crosscheck``: the model and solver cross-check report."""

from __future__ import annotations

from pathlib import Path

from ...config import Config
from .._report import Check, Section, begin_report, finish_report, n_failed

__all__ = ["Check", "Section", "run_crosscheck"]


def run_crosscheck(cfg: Config, out: str | Path, fast: bool = False, quiet: bool = False) -> int:
    """Run every cross-check, write the report in ``out``; 0 if all pass, else 1."""
    import matplotlib

    matplotlib.use("Agg")
    from . import game, model, nonlinear_game

    out, t0, log = begin_report("crosscheck", out, quiet)
    sections: list[Section] = []
    for name, mod in (("model", model), ("game", game), ("nonlinear game", nonlinear_game)):
        log(f"{name} checks...")
        sections += mod.run(cfg, out, fast=fast)
    ok, _, _ = finish_report(out, "hsc_verify cross-check report", sections, t0, "crosscheck",
                             fast=fast)
    log(f"{'all checks passed' if ok else f'{n_failed(sections)} check(s) FAILED'}; report in "
        f"{out / 'crosscheck.md'}")
    return 0 if ok else 1
