"""A cross-check record and the report writer (Markdown + JSON + PNG figures)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..util.atomic import atomic_write_text
from ..util.jsonable import jsonable

__all__ = ["Check", "Section", "atomic_write_text", "n_failed", "write_report"]


@dataclass
class Check:
    """One check: what was measured, against which tolerance, and the verdict.

    ``passed`` is decided by the check itself (usually measured <= tolerance);
    ``finding`` marks a documented result that is reported, not required
    (for example: the paper's 5 IBR iterations are far from the equilibrium).
    """

    name: str
    measured: float
    tolerance: float | str
    passed: bool
    detail: str = ""
    unit: str = ""
    finding: bool = False
    figure: str | None = None

    def row(self) -> str:
        verdict = "finding" if self.finding else ("PASS" if self.passed else "FAIL")
        meas = f"{self.measured:.3g}" if isinstance(self.measured, float) else str(self.measured)
        tol = f"{self.tolerance:.3g}" if isinstance(self.tolerance, float) else str(self.tolerance)
        unit = f" {self.unit}" if self.unit else ""
        return f"| {self.name} | {meas}{unit} | {tol}{unit} | {verdict} | {self.detail} |"


@dataclass
class Section:
    """A titled group of checks with an introduction and figures."""

    title: str
    intro: str = ""
    checks: list[Check] = field(default_factory=list)
    figures: list[tuple[str, str]] = field(default_factory=list)  # (file name, caption)
    tables: list[str] = field(default_factory=list)  # extra Markdown tables
    data: dict[str, Any] = field(default_factory=dict)


def n_failed(sections: list[Section]) -> int:
    """How many checks of ``sections`` failed (a finding never fails)."""
    return sum(1 for s in sections for c in s.checks if not (c.passed or c.finding))


def write_report(out: Path, title: str, sections: list[Section], meta: dict[str, Any],
                 stem: str = "crosscheck") -> bool:
    """Write ``stem.md`` and ``stem.json`` in ``out``; return True if all checks passed."""
    all_ok = all(c.passed or c.finding for s in sections for c in s.checks)
    n = sum(len(s.checks) for s in sections)
    nfail = n_failed(sections)
    lines = [f"# {title}", "", f"{n} checks, {nfail} failed. " + " ".join(
        f"{k}: {v}." for k, v in meta.items() if isinstance(v, (str, int, float))), ""]
    for s in sections:
        lines += [f"## {s.title}", ""]
        if s.intro:
            lines += [s.intro, ""]
        if s.checks:
            lines += ["| check | measured | tolerance | verdict | detail |",
                      "|---|---|---|---|---|"]
            lines += [c.row() for c in s.checks]
            lines.append("")
        for t in s.tables:
            lines += [t, ""]
        for f, cap in s.figures:
            lines += [f"![{cap}]({f})", "", f"*{cap}*", ""]
    atomic_write_text(out / f"{stem}.md", "\n".join(lines))
    payload = {"title": title, "passed": all_ok, "meta": meta,
               "sections": [{"title": s.title, "checks": [asdict(c) for c in s.checks],
                             "data": s.data, "figures": [f for f, _ in s.figures]}
                            for s in sections]}
    atomic_write_text(out / f"{stem}.json", json.dumps(jsonable(payload), indent=1))
    return all_ok
