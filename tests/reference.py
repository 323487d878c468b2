"""The shared reference cases (../shared/reference/cases.json) and their comparison rule.

The rule is the one of ``check_cases.py`` beside them: a float matches when
|got - expected| <= atol + rtol |expected|, atol in metres for positions, N m
for torques and 1e-9 for costs; ``collision`` must be equal unless the
expected clearance is within the metre tolerance of zero.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

#: ../shared beside the repository root (tests/ is directly below the root).
SHARED = Path(__file__).resolve().parents[1].parent / "shared"
CASES_FILE = SHARED / "reference" / "cases.json"
SKIP_REASON = f"reference cases not found at {CASES_FILE} (CI provides ../shared)"


def load() -> dict[str, Any] | None:
    """The parsed cases file, or None when ../shared is absent."""
    if not CASES_FILE.is_file():
        return None
    with open(CASES_FILE) as fh:
        return json.load(fh)


def cases() -> list[dict[str, Any]]:
    data = load()
    return [] if data is None else data["cases"]


def tolerance() -> dict[str, float]:
    data = load()
    return {"rtol": 1e-3, "atol_m": 2e-3, "atol_nm": 2e-3} if data is None else data["tolerance"]


def case_id(case: dict[str, Any]) -> str:
    a = dict(zip(case["args"][::2], case["args"][1::2], strict=True))
    return f"{a.get('--mode')}-hr{a.get('--w-hr')}-ar{a.get('--w-ar')}"


def parse_args(case: dict[str, Any]) -> tuple[str, float, float]:
    """(mode, w_hr, w_ar) of a case whose args are only --mode, --w-hr, --w-ar."""
    a = dict(zip(case["args"][::2], case["args"][1::2], strict=True))
    assert set(a) <= {"--mode", "--w-hr", "--w-ar"}, f"unsupported case arguments {a}"
    return a["--mode"], float(a["--w-hr"]), float(a["--w-ar"])


def _atol_rtol(key: str, tol: dict[str, float]) -> tuple[float, float]:
    if key in ("y_at_obstacle", "min_clearance"):
        return tol["atol_m"], tol["rtol"]
    if key.endswith("tau_t"):
        return tol["atol_nm"], tol["rtol"]
    return 1e-9, tol["rtol"]


def mismatches(got: dict[str, Any], expected: dict[str, Any], tol: dict[str, float]
               ) -> list[str]:
    """Human-readable list of the metrics that do not match (empty when all do)."""
    bad = []
    for key, want in expected.items():
        if key not in got:
            bad.append(f"{key}: missing")
            continue
        have = got[key]
        if isinstance(want, bool):
            near_zero = abs(expected.get("min_clearance", 1.0)) <= tol["atol_m"]
            if have is not want and not near_zero:
                bad.append(f"{key}: {have} != {want}")
            continue
        atol, rtol = _atol_rtol(key, tol)
        if (isinstance(have, bool) or not isinstance(have, int | float)
                or abs(have - want) > atol + rtol * abs(want)):
            bad.append(f"{key}: {have} vs expected {want:.9g} (atol {atol:g}, rtol {rtol:g})")
    return bad
