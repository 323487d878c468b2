"""Print (and save) the solver timings of ``hsc-verify benchmark`` as JSON.

Usage: ``python validation/benchmark.py [--out validation/reports/benchmark.json] [--repeat 9]
[--no-compile]``
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

from hsc_verify.config import load_config
from hsc_verify.reports.benchmark import run_benchmark
from hsc_verify.util.scriptargs import parse_dataclass_args


@dataclass(frozen=True)
class Args:
    out: str = "validation/reports/benchmark.json"
    """where the JSON is written (it is also printed)"""
    repeat: int = 9
    """runs per whole-run timing; the median is reported"""
    no_compile: bool = False
    """leave out the compiled nonlinear C/GMRES (its first run compiles for about 90 s)"""


def main(argv: list[str] | None = None) -> int:
    a = parse_dataclass_args(Args, argv, __doc__.splitlines()[0])
    return run_benchmark(load_config(), repeat=a.repeat, out=a.out, compiled=not a.no_compile)


if __name__ == "__main__":
    sys.exit(main())
