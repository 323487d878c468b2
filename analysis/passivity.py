"""Passivity of the steering-column ports (issue 6), as a script.

CleanRL-style: every knob is a field of :class:`Args` and a command-line flag
of the same name; the work is done by
:func:`hsc_verify.reports.passivity.passivity_report`, the same function as
``hsc-verify passivity --out DIR``.

Usage::

    .venv/bin/python analysis/passivity.py --out results/passivity
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

from hsc_verify.config import load_config
from hsc_verify.reports.passivity import PassivitySettings, passivity_report
from hsc_verify.util.scriptargs import parse_dataclass_args


@dataclass
class Args:
    """Arguments of the passivity analysis (units in the help texts)."""

    out: str = "results/passivity"
    """output directory for passivity.md, passivity.json and the PNG figures"""
    config: str | None = None
    """TOML file or preset name loaded over the defaults"""
    sets: list[str] = field(default_factory=list)
    """KEY=VALUE overrides (repeatable)"""
    ratio_points: int = 25
    """impedance ratios in [0.05, 20] of the index-vs-ratio figure"""
    torque_limit: float = 0.3
    """motor torque limit of the energy-balance runs, N m"""
    energy_periods: float = 8.0
    """periods of the sinusoidal hand torque per energy run"""
    quiet: bool = False
    """no progress output"""


def parse_args(argv: list[str] | None = None) -> Args:
    """Parse the command line into :class:`Args`."""
    return parse_dataclass_args(Args, argv, __doc__.splitlines()[0])


def main(argv: list[str] | None = None) -> int:
    """Run the analysis; 0 when every check of the report passes."""
    args = parse_args(argv)
    cfg = load_config(args.config, args.sets)
    st = PassivitySettings(ratio_points=args.ratio_points, torque_limit=args.torque_limit,
                           energy_periods=args.energy_periods)
    t0 = time.perf_counter()
    ok, _, _ = passivity_report(cfg, args.out, st, quiet=args.quiet)
    print(f"passivity: {'all checks passed' if ok else 'some checks FAILED'} "
          f"({time.perf_counter() - t0:.1f} s); report in {args.out}/passivity.md")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
