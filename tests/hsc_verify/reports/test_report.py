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
