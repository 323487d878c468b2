"""Tests of :mod:`hsc_verify.reports._report` and :func:`hsc_verify.util.jsonable.jsonable`.

Oracles: :func:`json.loads` of what is written (the payload round-trips),
and counts of the checks made by hand.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from hsc_verify.reports._report import Check, Section, n_failed, write_report
from hsc_verify.util.jsonable import jsonable


def test_jsonable_converts_tuples_numpy_and_non_finite_floats() -> None:
    v = {"t": (1.0, (2, 3)), "a": np.arange(3.0), "s": np.float64(0.5), "i": np.int64(4),
         "b": np.bool_(True), "inf": math.inf, "nan": np.float64("nan"), "none": None,
         "text": "x"}
    got = jsonable(v)
    assert got == {"t": [1.0, [2, 3]], "a": [0.0, 1.0, 2.0], "s": 0.5, "i": 4, "b": True,
                   "inf": "inf", "nan": "nan", "none": None, "text": "x"}
    assert type(got["s"]) is float and type(got["i"]) is int and type(got["b"]) is bool
    assert json.loads(json.dumps(got, allow_nan=False)) == got


def test_jsonable_keeps_config_values_as_json_reads_them() -> None:
    """The checkpoints compare jsonable(cfg values) with the JSON they wrote."""
    from hsc_verify.config import load_config

    cfg = load_config()
    now = {k: jsonable(v) for k, v in sorted(cfg.values.items())}
    assert json.loads(json.dumps(now)) == now


def test_n_failed_and_write_report(tmp_path: Path) -> None:
    secs = [Section("a", checks=[Check("ok", 1.0, 2.0, True), Check("bad", 3.0, 2.0, False)]),
            Section("b", checks=[Check("finding", 9.0, "documented", False, finding=True),
                                 Check("bad too", float("inf"), 1.0, False)])]
    assert n_failed(secs) == 2
    assert n_failed([]) == 0
    assert write_report(tmp_path, "T", secs, {"version": "0"}, stem="r") is False
    md = (tmp_path / "r.md").read_text()
    assert "4 checks, 2 failed." in md and "| finding |" in md
    payload = json.loads((tmp_path / "r.json").read_text())
    assert payload["passed"] is False
    assert payload["sections"][1]["checks"][1]["measured"] == "inf"
    assert write_report(tmp_path, "T", [Section("c")], {}, stem="s") is True


def test_one_verdict_type_writes_each_kind_as_before() -> None:
    """A check keeps its eight JSON fields; a paper claim its own names and as_expected."""
    from hsc_verify.reports._report import Kind, Verdict, paper_claim

    assert Check is Verdict
    c = Check("gap", 1e-9, 1e-6, True, "d", "rad")
    f = Check("ibr", 0.3, "reported", False, finding=True)
    assert (c.kind, f.kind) == (Kind.CHECK, Kind.FINDING)
    assert list(c.as_json()) == ["name", "measured", "tolerance", "passed", "detail", "unit",
                                 "finding", "figure"]
    assert c.row() == "| gap | 1e-09 rad | 1e-06 rad | PASS | d |"
    assert f.row().endswith("| finding |  |")
    cl = paper_claim("5.x", "Fig. 5", "|τ_T| small", "3 | 4", "ratio ≥ 3", False,
                     expected=False, note="a note", value=0.5)
    assert cl.kind is Kind.CLAIM and cl.as_expected
    assert cl.as_json() == {"id": "5.x", "source": "Fig. 5", "claim": "|τ_T| small",
                            "measured": "3 | 4", "criterion": "ratio ≥ 3", "holds": False,
                            "expected": False, "note": "a note", "value": 0.5,
                            "as_expected": True}
    assert cl.row() == ("| 5.x | Fig. 5 | \\|τ_T\\| small | 3 \\| 4 | ratio ≥ 3 | "
                        "✗ (expected ✗: a note) |")
    bad = paper_claim("4.y", "Fig. 4", "c", "m", "k", False)
    assert not bad.as_expected and "**(unexpected)**" in bad.row()


def test_acceptance_verdicts_and_a_study_finding_in_json() -> None:
    """An acceptance claim is decided by its bound (None: not evaluated); a study's finding
    writes its record; jsonable writes a verdict as its JSON."""
    from hsc_verify.reports._report import Bound, Kind, Verdict

    b = Bound(1.5, "aim", "at most 1.5")
    ok, bad, none = b.claim("a", 1.5), b.claim("a", 1.6, "n"), b.claim("a", None)
    assert ok.kind is Kind.ACCEPTANCE and (ok.passed, bad.passed, none.passed) == (
        True, False, None)
    assert bad.as_json() == {"id": "a", "claim": "at most 1.5", "kind": "aim", "measured": 1.6,
                             "bound": 1.5, "holds": False, "measured_text": "1.6000",
                             "bound_text": "≤ 1.5", "note": "n"}
    assert none.as_json()["measured_text"] == "not evaluated"
    f = Verdict("form", "x", "y", True, kind=Kind.FINDING, record={"form": "form", "n": 1})
    assert jsonable([f, ok]) == [{"form": "form", "n": 1}, ok.as_json()]


def test_outcome_of_a_report_and_its_json() -> None:
    """The outcome reproduce loops over: counts, verdict words, the JSON of each shape."""
    from hsc_verify.reports._report import Outcome, Table

    secs = [Section("s", checks=[Check("a", 1.0, 2.0, True), Check("b", 3.0, 2.0, False),
                                 Check("c", 3.0, "x", False, finding=True)])]
    o = Outcome.of_report("stability", (False, secs, {"elapsed_s": 1.5}))
    line = "1 of 2 checks passed, 1 FAILED; findings (reported, not checks): 0 of 1 met"
    assert (o.checks, o.failed, o.summary, o.verdict) == (3, 1, line, line)
    assert o.as_json() == {"passed": False, "checks": 3, "failed": 1,
                           "report": "stability/stability.md", "elapsed_s": 1.5,
                           "summary": line}
    assert o.row() == (f"| stability | {line} | "
                       "[stability/stability.md](stability/stability.md) |")
    unmet = [Section("t", checks=secs[0].checks[:1] + secs[0].checks[2:])]
    ok = Outcome.of_report("passivity", (True, unmet, {}))
    assert ok.summary == "1 of 1 checks passed; findings (reported, not checks): 0 of 1 met"
    assert ok.as_json()["elapsed_s"] is None and ok.row().startswith(
        "| passivity | 1 of 1 checks passed; findings (reported, not checks): 0 of 1 met |")
    cc = Outcome("crosscheck", True, "crosscheck/crosscheck.md")
    assert cc.as_json() == {"passed": True, "report": "crosscheck/crosscheck.md"}
    assert cc.verdict == "all checks passed"
    assert Table(["a", "b"], [["1", "2"]]).lines() == ["| a | b |", "|---|---|", "| 1 | 2 |"]
    assert Table(["a"], [["x"]], caption="c:").lines() == ["c:", "", "| a |", "|---|", "| x |"]
