"""Write the model and solver cross-check report (same as ``hsc-verify crosscheck``).

Usage: ``python validation/crosscheck.py [--out validation/reports/crosscheck] [--fast]``
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

from hsc_verify.config import load_config
from hsc_verify.reports.crosscheck import run_crosscheck
from hsc_verify.util.scriptargs import parse_dataclass_args


@dataclass(frozen=True)
class Args:
    out: str = "validation/reports/crosscheck"
    """directory of the report (Markdown, JSON, PNG figures)"""
    config: str | None = None
    """TOML file or preset name loaded over the defaults"""
    fast: bool = False
    """fewer samples and closed-loop runs (smoke test)"""


def parse(argv: list[str] | None = None) -> Args:
    return parse_dataclass_args(Args, argv, __doc__.splitlines()[0])


def main(argv: list[str] | None = None) -> int:
    a = parse(argv)
    return run_crosscheck(load_config(a.config), a.out, fast=a.fast)


if __name__ == "__main__":
    sys.exit(main())
