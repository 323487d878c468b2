"""``hsc-verify crosscheck``: the model and solver cross-check report."""

from __future__ import annotations

import time
from pathlib import Path

from ...config import Config
from .._report import Check, Section, finish_report, n_failed, progress_log

__all__ = ["Check", "Section", "run_crosscheck"]


def run_crosscheck(cfg: Config, out: str | Path, fast: bool = False, quiet: bool = False) -> int:
    """Run every cross-check, write the report in ``out``; 0 if all pass, else 1."""
    import matplotlib

    matplotlib.use("Agg")
    from . import game, model, nonlinear_game

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    log = progress_log("crosscheck", quiet)
    sections: list[Section] = []
    for name, mod in (("model", model), ("game", game), ("nonlinear game", nonlinear_game)):
        log(f"{name} checks...")
        sections += mod.run(cfg, out, fast=fast)
    ok, _, _ = finish_report(out, "hsc_verify cross-check report", sections, t0, "crosscheck",
                             fast=fast)
    log(f"{'all checks passed' if ok else f'{n_failed(sections)} check(s) FAILED'}; report in "
        f"{out / 'crosscheck.md'}")
    return 0 if ok else 1
