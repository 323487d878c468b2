"""The shared reference cases and their comparison rule.

Two files beside the repository, same format, same checker:
``../shared/reference/cases.json`` (the game.md runs; arguments ``--mode``,
``--w-hr``, ``--w-ar`` only) and ``../shared/reference/cases_conflicts.json``
(the conflicts.md runs; the same three plus repeated ``--set KEY=VALUE``).

The rule is the one of ``check_cases.py`` beside them: a float matches when
|got - expected| <= atol + rtol |expected|, atol in metres for positions, N m
for torques and 1e-9 for costs (``final_w_AR``: 1e-9 absolute, no relative
part); ``collision`` must be equal unless the expected clearance is within the
metre tolerance of zero.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

#: ../shared beside the repository root (tests/ is directly below the root).
SHARED = Path(__file__).resolve().parents[1].parent / "shared"
CASES_FILE = SHARED / "reference" / "cases.json"
CONFLICT_CASES_FILE = SHARED / "reference" / "cases_conflicts.json"
DRIVER_CASES_FILE = SHARED / "reference" / "cases_drivers.json"
SKIP_REASON = f"reference cases not found at {CASES_FILE} (CI provides ../shared)"
CONFLICT_SKIP_REASON = (f"conflict reference cases not found at {CONFLICT_CASES_FILE} "
                        "(CI provides ../shared)")
#: The tolerance used when a file is absent (the files' own value).
_DEFAULT_TOLERANCE = {"rtol": 1e-3, "atol_m": 2e-3, "atol_nm": 2e-3}


def load(path: Path = CASES_FILE) -> dict[str, Any] | None:
    """The parsed cases file (default: cases.json), or None when ../shared is absent."""
    if not path.is_file():
        return None
    with open(path) as fh:
        return json.load(fh)


def _cases(path: Path) -> list[dict[str, Any]]:
    data = load(path)
    return [] if data is None else data["cases"]


def _tolerance(path: Path) -> dict[str, float]:
    data = load(path)
    return dict(_DEFAULT_TOLERANCE) if data is None else data["tolerance"]


def cases() -> list[dict[str, Any]]:
    """The cases of cases.json (empty when absent)."""
    return _cases(CASES_FILE)


def tolerance() -> dict[str, float]:
    """cases.json's tolerance."""
    return _tolerance(CASES_FILE)


def conflict_cases() -> list[dict[str, Any]]:
    """The cases of cases_conflicts.json (empty when absent)."""
    return _cases(CONFLICT_CASES_FILE)


def conflict_tolerance() -> dict[str, float]:
    """cases_conflicts.json's tolerance."""
    return _tolerance(CONFLICT_CASES_FILE)


def driver_cases() -> list[dict[str, Any]]:
    """The cases of cases_drivers.json (drivers.md; empty when absent)."""
    return _cases(DRIVER_CASES_FILE)


def driver_tolerance() -> dict[str, float]:
    """cases_drivers.json's tolerance."""
    return _tolerance(DRIVER_CASES_FILE)


def parse_full(case: dict[str, Any]) -> tuple[str, float, float, list[str]]:
    """(mode, w_hr, w_ar, sets) of a case: --mode, --w-hr, --w-ar once, --set any number
    of times (the KEY=VALUE strings, in order)."""
    args = list(case["args"])
    assert len(args) % 2 == 0, f"odd argument list {args}"
    single: dict[str, str] = {}
    sets: list[str] = []
    for flag, value in zip(args[::2], args[1::2], strict=True):
        if flag == "--set":
            sets.append(value)
            continue
        assert flag in ("--mode", "--w-hr", "--w-ar"), f"unsupported case argument {flag}"
        assert flag not in single, f"repeated case argument {flag}"
        single[flag] = value
    return single["--mode"], float(single["--w-hr"]), float(single["--w-ar"]), sets


def case_id(case: dict[str, Any]) -> str:
    """A readable test id: mode, weights as written, then the --set items."""
    a = case["args"]
    single = {f: v for f, v in zip(a[::2], a[1::2], strict=True) if f != "--set"}
    sets = [v for f, v in zip(a[::2], a[1::2], strict=True) if f == "--set"]
    base = f"{single.get('--mode')}-hr{single.get('--w-hr')}-ar{single.get('--w-ar')}"
    return base if not sets else base + "-" + ",".join(sets)


def parse_args(case: dict[str, Any]) -> tuple[str, float, float]:
    """(mode, w_hr, w_ar) of a case whose args are only --mode, --w-hr, --w-ar."""
    mode, w_hr, w_ar, sets = parse_full(case)
    assert not sets, f"unsupported case arguments --set {sets}"
    return mode, w_hr, w_ar


def _atol_rtol(key: str, tol: dict[str, float]) -> tuple[float, float]:
    if key in ("y_at_obstacle", "min_clearance"):
        return tol["atol_m"], tol["rtol"]
    if key.endswith("tau_t"):
        return tol["atol_nm"], tol["rtol"]
    if key == "final_w_AR":
        return 1e-9, 0.0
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
