"""Passivity of the steering-column ports (issue 6), as a script.

CleanRL-style: every knob is a field of :class:`Args` and a command-line flag
of the same name; the work is done by
:func:`hsc_verify.passivity.passivity_report`, the same function as
``hsc-verify passivity --out DIR``.

Usage::

    .venv/bin/python analysis/passivity.py --out results/passivity
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import sys
import time
from dataclasses import dataclass, field

from hsc_verify.config import load_config
from hsc_verify.passivity import PassivitySettings, passivity_report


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


def _field_docs(cls: type) -> dict[str, str]:
    """The string literal under each field of a dataclass (its help text)."""
    body = ast.parse(inspect.getsource(cls)).body[0].body  # type: ignore[attr-defined]
    docs = {}
    for a, b in itertools.pairwise(body):
        if (isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name)
                and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)):
            docs[a.target.id] = str(b.value.value)
    return docs


def parse_args(argv: list[str] | None = None) -> Args:
    """Build an argparse parser from the fields of :class:`Args` and parse ``argv``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    docs = _field_docs(Args)
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        hlp = docs.get(f.name, "") + (f" (default: {default})" if default not in ([], None)
                                      else "")
        if f.type in ("bool", bool):
            ap.add_argument(flag, action="store_true", default=default, help=hlp)
        elif f.name == "sets":
            ap.add_argument(flag, action="append", default=[], metavar="KEY=VALUE", help=hlp)
        else:
            typ = {"int": int, "float": float}.get(str(f.type), str)
            ap.add_argument(flag, type=typ, default=default, help=hlp)
    return Args(**vars(ap.parse_args(argv)))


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
