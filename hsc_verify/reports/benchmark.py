"""``hsc-verify benchmark``: the solver timings (:mod:`hsc_verify.studies.benchmark`) as JSON."""

from __future__ import annotations

import json
import sys

from ..config import Config
from ..studies.benchmark import benchmark
from ..util.atomic import atomic_write_text

__all__ = ["run_benchmark"]


def run_benchmark(cfg: Config, repeat: int = 7, out: str | None = None,
                  mode: str = "neutral", w_hr: float = 0.2, w_ar: float = 0.8,
                  compiled: bool = True) -> int:
    """Measure, print the JSON (and write it to ``out``); return 0.

    ``compiled``: also time the nonlinear C/GMRES with ``nlgame.compiled``.
    """
    text = json.dumps(benchmark(cfg, repeat, mode, w_hr, w_ar, compiled), indent=1)
    sys.stdout.write(text + "\n")
    if out:
        atomic_write_text(out, text + "\n")
    return 0
