"""``hsc-verify crosscheck``: the model and solver cross-check report."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ...config import Config
from .._report import Check, Section, finish_report, n_failed

__all__ = ["Check", "Section", "run_crosscheck"]


def run_crosscheck(cfg: Config, out: str | Path, fast: bool = False, quiet: bool = False) -> int:
    """Run every cross-check, write the report in ``out``; 0 if all pass, else 1."""
    import matplotlib

    matplotlib.use("Agg")
    from . import game, model, nonlinear_game

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    sections: list[Section] = []
    for name, mod in (("model", model), ("game", game), ("nonlinear game", nonlinear_game)):
        if not quiet:
            sys.stderr.write(f"crosscheck: {name} checks...\n")
        sections += mod.run(cfg, out, fast=fast)
    ok, _, _ = finish_report(out, "hsc_verify cross-check report", sections, t0, "crosscheck",
                             fast=fast)
    nfail = n_failed(sections)
    if not quiet:
        sys.stderr.write(f"crosscheck: {'all checks passed' if ok else f'{nfail} check(s) FAILED'}"
                         f"; report in {out / 'crosscheck.md'}\n")
    return 0 if ok else 1
