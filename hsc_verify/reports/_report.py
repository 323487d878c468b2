"""The reports' common parts: the check record, the report writer (Markdown + JSON),
the files of a study (NetCDF + JSON + Markdown) and the command's summary lines."""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from ..util.atomic import atomic_write_text
from ..util.jsonable import jsonable

__all__ = ["Bound", "Check", "Kind", "Outcome", "Section", "Table", "Verdict", "atomic_write_text",
           "begin_report", "executor_options", "finish_report", "n_failed", "n_unmet", "names",
           "paper_claim", "report_exit", "study_command", "study_progress", "study_report",
           "study_wrote", "write_report"]


class Kind(StrEnum):
    """What a verdict decides; the value is its name in the reports."""

    CHECK = "check"  # measured against a tolerance: PASS or FAIL
    FINDING = "finding"  # a documented result, reported, not required
    CLAIM = "claim"  # a claim of the paper: holds or not, as the specification expects or not
    ACCEPTANCE = "acceptance"  # a claim of this project against its Bound: holds, fails or
    #                            is not evaluated (None)


@dataclass(frozen=True)
class Bound:
    """An acceptance claim's bound: measured ≤ value (< when ``strict``; ``slack`` relative).

    ``kind`` is ``acceptance`` (required), ``aim`` (reported beside),
    ``extension`` (the same bound on more cases) or ``report`` (no bound);
    ``text`` is the claim.
    """

    value: float | None
    kind: str
    text: str
    strict: bool = False
    slack: float = 0.0

    def holds(self, measured: float | None) -> bool | None:
        """The verdict (None: no bound, or nothing finite measured)."""
        if self.value is None or measured is None or not math.isfinite(measured):
            return None
        if self.strict:
            return bool(measured < self.value)
        return bool(measured <= self.value * (1 + self.slack) if self.slack
                    else measured <= self.value)

    @property
    def bound_text(self) -> str:
        return "–" if self.value is None else f"{'<' if self.strict else '≤'} {self.value:g}"

    def claim(self, cid: str, measured: float | None, note: str = "", complete: bool = True,
              text: str | None = None) -> Verdict:
        """The acceptance verdict ``cid`` of a measured value (``text``: its own measured
        text; not ``complete``: measured on a subset of the standard set)."""
        if not complete:
            note = ("on a subset of the standard set; " + note).rstrip("; ")
        return Verdict(cid, "not evaluated" if measured is None else (text or f"{measured:.4f}"),
                       self.bound_text, self.holds(measured), note, kind=Kind.ACCEPTANCE,
                       claim=self.text, value=measured, bound=self)


@dataclass
class Verdict:
    """One verdict: what was measured, against which criterion, and whether it holds.

    A check (:class:`Check`, the default kind) decides ``passed`` itself
    (usually measured <= tolerance); ``finding`` marks a documented result that
    is reported, not required (for example: the paper's 5 IBR iterations are far
    from the equilibrium). A claim (:func:`paper_claim`) also names its
    ``source``, the ``claim`` itself, the verdict the specification ``expected``
    and the deciding number (``value``); its ``measured`` is a text. An
    acceptance claim (:meth:`Bound.claim`) has its ``bound``, its measured
    number in ``value`` and ``passed`` None when it is not evaluated. A
    study's finding (conflicts, friction) carries its ``record``: its JSON.
    """

    name: str
    measured: Any
    tolerance: float | str
    passed: bool | None
    detail: str = ""
    unit: str = ""
    finding: bool = False
    figure: str | None = None
    kind: Kind = Kind.CHECK
    source: str = ""
    claim: str = ""
    expected: bool = True
    value: float | None = None
    bound: Bound | None = None
    record: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.finding:
            self.kind = Kind.FINDING

    @property
    def as_expected(self) -> bool:
        """The verdict is the one expected (a check's: passed, or a finding)."""
        return self.passed == self.expected or self.finding

    def row(self) -> str:
        """The verdict's row of its report's Markdown table."""
        if self.kind is Kind.CLAIM:
            mark = "✓" if self.passed else "✗"
            exp = "" if self.as_expected else " **(unexpected)**"
            if not self.expected:
                exp += " (expected ✗: " + (self.detail or "see note") + ")"
            return f"| {self.name} | " + " | ".join(str(c).replace("|", "\\|") for c in (
                self.source, self.claim, self.measured, self.tolerance, mark + exp)) + " |"
        verdict = "finding" if self.finding else ("PASS" if self.passed else "FAIL")
        meas = f"{self.measured:.3g}" if isinstance(self.measured, float) else str(self.measured)
        tol = f"{self.tolerance:.3g}" if isinstance(self.tolerance, float) else str(self.tolerance)
        unit = f" {self.unit}" if self.unit else ""
        return f"| {self.name} | {meas}{unit} | {tol}{unit} | {verdict} | {self.detail} |"

    def as_json(self) -> dict[str, Any]:
        """The verdict in its report's JSON (a claim's fields under their own names)."""
        if self.record is not None:
            return dict(self.record)
        if self.bound is not None:
            return {"id": self.name, "claim": self.claim, "kind": self.bound.kind,
                    "measured": self.value, "bound": self.bound.value, "holds": self.passed,
                    "measured_text": self.measured, "bound_text": self.tolerance,
                    "note": self.detail}
        if self.kind is Kind.CLAIM:
            return {"id": self.name, "source": self.source, "claim": self.claim,
                    "measured": self.measured, "criterion": self.tolerance,
                    "holds": self.passed, "expected": self.expected, "note": self.detail,
                    "value": self.value, "as_expected": self.as_expected}
        return {k: getattr(self, k) for k in ("name", "measured", "tolerance", "passed",
                                                "detail", "unit", "finding", "figure")}


#: A check (kind check, or finding with ``finding=True``): ``Check(name, measured,
#: tolerance, passed, detail, unit, finding, figure)``.
Check = Verdict


def paper_claim(cid: str, source: str, claim: str, measured: str, criterion: str, holds: bool,
                expected: bool = True, note: str = "", value: float | None = None) -> Verdict:
    """A claim of the paper (kind claim): its id and source, the claim, the measured
    text, the criterion, the verdict, the one expected, a note and the deciding number."""
    return Verdict(cid, measured, criterion, holds, note, kind=Kind.CLAIM, source=source,
                   claim=claim, expected=expected, value=value)


@dataclass
class Table:
    """A Markdown table: its header and its rows of cells (already formatted), after an
    optional caption paragraph."""

    header: Sequence[str]
    rows: list[Sequence[str]] = field(default_factory=list)
    caption: str = ""

    def lines(self) -> list[str]:
        """The table's Markdown lines (the caption and a blank line, header, rule, rows)."""
        def row(cells: Sequence[str]) -> str:
            return "| " + " | ".join(cells) + " |"

        return ([self.caption, ""] if self.caption else []) + [
            row(self.header), "|" + "---|" * len(self.header), *map(row, self.rows)]


@dataclass
class Section:
    """A titled group of checks with an introduction, tables, notes and figures."""

    title: str
    intro: str = ""
    checks: list[Check] = field(default_factory=list)
    figures: list[tuple[str, str]] = field(default_factory=list)  # (file name, caption)
    tables: list[Table] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # paragraphs after the tables
    data: dict[str, Any] = field(default_factory=dict)


@dataclass
class Outcome:
    """What a report gives ``hsc-verify reproduce``: its verdict and where it is.

    ``checks`` and ``failed`` count the checks of a report of sections
    (:meth:`of_report`); ``summary`` replaces the verdict's wording.
    """

    name: str
    passed: bool
    report: str
    summary: str | None = None
    checks: int | None = None
    failed: int | None = None
    elapsed_s: float | None = None

    @classmethod
    def of_report(cls, name: str, result: tuple[bool, list[Section], dict[str, Any]]
                  ) -> Outcome:
        """The outcome of a report function's (all passed, sections, meta), in ``name/``."""
        ok, secs, meta = result
        return cls(name, ok, f"{name}/{name}.md", verdict_line(secs),
                   sum(len(sec.checks) for sec in secs), n_failed(secs), meta.get("elapsed_s"))

    @property
    def verdict(self) -> str:
        """The verdict in words (the summary, when there is one)."""
        return self.summary or ("all checks passed" if self.passed else "CHECKS FAILED")

    def row(self) -> str:
        """The outcome's row of the Markdown table of reports."""
        extra = "" if self.checks is None else f" ({self.checks} checks, {self.failed} failed)"
        verdict = self.summary or ("✓ all pass" if self.passed else "✗ failures") + extra
        return f"| {self.name} | {verdict} | [{self.report}]({self.report}) |"

    def as_json(self) -> dict[str, Any]:
        """The outcome in ``reproduce.json``: its fields but the name, those it has."""
        d = asdict(self)
        return {k: d[k] for k in ("passed", "checks", "failed", "report", "elapsed_s", "summary")
                if d[k] is not None or (k == "elapsed_s" and self.checks is not None)}


def verdict_line(sections: list[Section]) -> str:
    """One line: how many checks passed and failed, and apart from them how many reported
    findings (measured and reported, never an error) are met.

    E.g. ``41 of 41 checks passed; findings (reported, not checks): 3 of 11 met``.
    """
    checks = [c for s in sections for c in s.checks if not c.finding]
    findings = [c for s in sections for c in s.checks if c.finding]
    failed = sum(not c.passed for c in checks)
    line = f"{len(checks) - failed} of {len(checks)} checks passed"
    if failed:
        line += f", {failed} FAILED"
    if findings:
        line += (f"; findings (reported, not checks): {sum(c.passed for c in findings)} of "
                 f"{len(findings)} met")
    return line


def n_failed(sections: list[Section]) -> int:
    """How many checks of ``sections`` failed (a finding never fails)."""
    return sum(1 for s in sections for c in s.checks if not (c.passed or c.finding))


def n_unmet(sections: list[Section]) -> int:
    """How many findings of ``sections`` are not met."""
    return sum(1 for s in sections for c in s.checks if c.finding and not c.passed)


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
            lines += [*t.lines(), ""]
        for note in s.notes:
            lines += [note, ""]
        for f, cap in s.figures:
            lines += [f"![{cap}]({f})", "", f"*{cap}*", ""]
    atomic_write_text(out / f"{stem}.md", "\n".join(lines))
    payload = {"title": title, "passed": all_ok, "meta": meta,
               "sections": [{"title": s.title, "checks": [c.as_json() for c in s.checks],
                             "data": s.data, "figures": [f for f, _ in s.figures]}
                            for s in sections]}
    atomic_write_text(out / f"{stem}.json", json.dumps(jsonable(payload), indent=1))
    return all_ok


def finish_report(out: Path, title: str, sections: list[Section], t0: float, stem: str,
                  **meta: Any) -> tuple[bool, list[Section], dict[str, Any]]:
    """Write a report begun at ``t0`` (``time.perf_counter()``) with its version and time.

    Returns
    -------
    (all checks passed, sections, meta)
        What the report functions (stability, passivity, estimation) return;
        ``meta`` starts with ``version`` and ``elapsed_s`` (s, 0.1 s), then ``meta``.
    """
    from .._version import __version__

    meta = {"version": __version__, "elapsed_s": round(time.perf_counter() - t0, 1), **meta}
    return write_report(out, title, sections, meta, stem=stem), sections, meta


def report_exit(name: str, result: tuple[bool, list[Section], dict[str, Any]], out: str | Path,
                quiet: bool, findings: bool = False) -> int:
    """A report command's exit status (0: every check passed, else 1) and, unless ``quiet``,
    its one line on stderr: the verdict, the time and the report's path (``findings``:
    also the findings not met)."""
    ok, sections, meta = result
    if not quiet:
        verdict = "all checks passed" if ok else f"{n_failed(sections)} FAILED"
        if findings and n_unmet(sections):
            verdict += f" ({n_unmet(sections)} findings not met, see the report)"
        sys.stderr.write(f"{name}: {verdict} in {meta['elapsed_s']} s; report in "
                         f"{Path(out) / f'{name}.md'}\n")
    return 0 if ok else 1


def begin_report(name: str, out: str | Path, quiet: bool
                 ) -> tuple[Path, float, Callable[[str], None]]:
    """A report's directory (created), its start (``time.perf_counter()``) and its
    progress lines on stderr (``name: message``; silent when ``quiet``)."""
    def log(msg: str) -> None:
        if not quiet:
            sys.stderr.write(f"{name}: {msg}\n")

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return out, time.perf_counter(), log


def names(text: str | None) -> tuple[str, ...] | None:
    """The names of a comma-separated option (None when it is empty or absent)."""
    if not text:
        return None
    return tuple(s.strip() for s in text.split(",") if s.strip())


def executor_options(args: Any) -> dict[str, Any]:
    """The executor's settings of a study command's options (given ones only):
    ``backend``, ``scheduler`` and ``n_jobs`` (``--jobs``)."""
    kw = {n: getattr(args, n) for n in ("backend", "scheduler")
          if getattr(args, n, None) is not None}
    if getattr(args, "jobs", None) is not None:
        kw["n_jobs"] = args.jobs
    return kw


def study_command(study: Callable[..., dict[str, Any]], cfg: Any, args: Any, settings: Any
                  ) -> tuple[dict[str, Any], float]:
    """Run a study command's ``study(cfg, args.out, settings, progress=...)``.

    Returns its payload and its start (``time.perf_counter()``); a bar on a
    terminal's stderr unless ``--quiet``.
    """
    quiet = bool(getattr(args, "quiet", False))
    t0 = time.perf_counter()
    return study(cfg, args.out, settings, progress=not quiet and sys.stderr.isatty()), t0


@contextmanager
def study_progress(desc: str, total: int | None, enabled: bool
                   ) -> Iterator[Callable[[int, int], None]]:
    """A tqdm bar of runs on stderr; yields the study's ``tick(done, total)``."""
    from tqdm import tqdm

    with tqdm(total=total, unit="run", file=sys.stderr, disable=not enabled, desc=desc,
              leave=False) as bar:
        def tick(done: int, n: int) -> None:
            bar.total = n
            bar.update(done - bar.n)

        yield tick


def study_report(stem: str, run: Callable[..., Any],
                 render: Callable[[Any, Path], tuple[dict[str, Any], str]], cfg: Any,
                 out: str | Path, settings: Any, total: int | None, progress: bool
                 ) -> dict[str, Any]:
    """Run a study, ``run(cfg, settings, tick) -> xarray.Dataset`` (``total`` runs, None:
    told by its first tick; a bar when ``progress``), and write ``stem.nc``,
    ``stem.json`` and ``stem.md`` into ``out`` (created once the runs are done).

    ``render(ds, out) -> (payload, markdown)`` writes the figures in ``out``;
    the payload is returned.
    """
    from ..maps.dataset import write_netcdf

    out = Path(out)
    with study_progress(stem, total, progress) as tick:
        ds = run(cfg, settings, tick)
    out.mkdir(parents=True, exist_ok=True)
    payload, markdown = render(ds, out)
    write_netcdf(ds, out / f"{stem}.nc")
    atomic_write_text(out / f"{stem}.json", json.dumps(jsonable(payload), indent=1,
                                                       ensure_ascii=False))
    atomic_write_text(out / f"{stem}.md", markdown)
    return payload


def study_wrote(out: Path, stem: str, payload: dict[str, Any]) -> list[str]:
    """The study command's ``wrote`` lines (:func:`write_study` and the payload's figures)."""
    return [f"wrote {out / f'{stem}.{x}'}" for x in ("nc", "md", "json")] + [
        f"wrote {len(payload['figures'])} figures in {out}"]
