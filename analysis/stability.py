"""Closed-loop stability of the unbounded Nash MPC (issue 6), as a script.

CleanRL-style: every knob is a field of :class:`Args` and a command-line flag
of the same name (``--weight-grid 21``); the work is done by
:func:`hsc_verify.reports.stability.stability_report`, the same function as
``hsc-verify stability --out DIR``.

Usage::

    .venv/bin/python analysis/stability.py --out results/stability
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

from hsc_verify.config import load_config
from hsc_verify.reports.stability import StabilitySettings, stability_report
from hsc_verify.util.scriptargs import parse_dataclass_args


@dataclass
class Args:
    """Arguments of the stability analysis (units in the help texts)."""

    out: str = "results/stability"
    """output directory for stability.md, stability.json and the PNG figures"""
    config: str | None = None
    """TOML file or preset name loaded over the defaults"""
    sets: list[str] = field(default_factory=list)
    """KEY=VALUE overrides (repeatable: --sets plant.v_x=15 --sets human.k=4)"""
    weight_grid: int = 11
    """points per axis of the (w_HR, w_AR) map"""
    effort_grid: int = 15
    """points per axis of the (w_Htheta, w_Atheta) map"""
    speed_points: int = 15
    """speeds in [5, 40] m/s"""
    ratio_points: int = 17
    """impedance ratios in [0.05, 20] (log)"""
    decay_duration: float = 30.0
    """simulated time of the decay runs at the default timing, s"""
    literal_duration: float = 60.0
    """simulated time of the paper_literal (dt = 2 ms) runs, s"""
    quiet: bool = False
    """no progress output"""


def parse_args(argv: list[str] | None = None) -> Args:
    """Parse the command line into :class:`Args`."""
    return parse_dataclass_args(Args, argv, __doc__.splitlines()[0])


def main(argv: list[str] | None = None) -> int:
    """Run the analysis; 0 when every check of the report passes."""
    args = parse_args(argv)
    cfg = load_config(args.config, args.sets)
    st = StabilitySettings(weight_grid=args.weight_grid, effort_grid=args.effort_grid,
                           speeds=(5.0, 40.0, args.speed_points),
                           ratios=(0.05, 20.0, args.ratio_points),
                           decay_duration=args.decay_duration,
                           literal_duration=args.literal_duration)
    t0 = time.perf_counter()
    ok, _, _ = stability_report(cfg, args.out, st, quiet=args.quiet)
    print(f"stability: {'all checks passed' if ok else 'some checks FAILED'} "
          f"({time.perf_counter() - t0:.1f} s); report in {args.out}/stability.md")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
