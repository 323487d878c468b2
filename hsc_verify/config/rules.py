"""The rules a configuration value must satisfy: each a function (key, value) -> clean value.

A rule returns the value it accepts (as the type the key holds) or raises a
:class:`~hsc_verify.config.errors.ConfigError` naming the key, the value and
the rule, in one line.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from typing import Any

import numpy as np

from .errors import ConfigError

__all__ = ["FINITE", "NONNEG", "POS", "Rule", "boolean", "choice", "game_assumption",
           "integer", "interval", "is_number", "levels", "none_or", "number", "path_or_none",
           "physical",
           "to_float"]

#: A rule: (key, value) -> the accepted value.
Rule = Callable[[str, Any], Any]




def is_number(v: Any) -> bool:
    return isinstance(v, (numbers.Integral, numbers.Real)) and not isinstance(v, (bool, np.bool_))


def to_float(key: str, v: Any) -> float:
    try:
        return float(v)
    except OverflowError:
        raise ConfigError(key, v, "must be finite (too large for a float)") from None


def number(lo: float | None = None, lo_open: bool = False, hi: float | None = None,
         hi_open: bool = False, what: str = "") -> Rule:
    """A finite real number within a range."""

    def rule(key: str, v: Any) -> float:
        if not is_number(v):
            raise ConfigError(key, v, f"must be a number{what}")
        orig = v
        v = to_float(key, v)
        if not math.isfinite(v):
            raise ConfigError(key, orig, "must be finite")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise ConfigError(key, orig, f"must be {'>' if lo_open else '>='} {lo:g}{what}")
        if hi is not None and (v >= hi if hi_open else v > hi):
            raise ConfigError(key, orig, f"must be {'<' if hi_open else '<='} {hi:g}{what}")
        return v

    return rule


def physical(lo: float, hi: float) -> Rule:
    """A positive number within its physical range [lo, hi] (lo > 0).

    Zero and negative values are refused as "must be > 0"; positive values
    outside the range name the range, which keeps the derived model (its
    matrices, the ZOH, the horizon game) finite in double precision.
    """

    def rule(key: str, v: Any) -> float:
        if not is_number(v):
            raise ConfigError(key, v, "must be a number")
        orig = v
        v = to_float(key, v)
        if not math.isfinite(v):
            raise ConfigError(key, orig, "must be finite")
        if v <= 0:
            raise ConfigError(key, orig, "must be > 0")
        if not lo <= v <= hi:
            raise ConfigError(key, orig, f"must be within its physical range [{lo:g}, {hi:g}]")
        return v

    return rule


def integer(lo: int, hi: int | None = None) -> Rule:
    def rule(key: str, v: Any) -> int:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
            raise ConfigError(key, v, "must be an integer")
        if v < lo:
            raise ConfigError(key, v, f"must be an integer >= {lo}")
        if hi is not None and v > hi:
            raise ConfigError(key, v, f"must be an integer <= {hi}")
        return int(v)

    return rule


def choice(*options: str) -> Rule:
    def rule(key: str, v: Any) -> str:
        if not isinstance(v, str) or v not in options:
            raise ConfigError(key, v, "must be one of " + ", ".join(repr(o) for o in options))
        return v

    rule.options = options  # type: ignore[attr-defined]  # what the explorer's panel offers
    return rule


def none_or(inner: Rule) -> Rule:
    def rule(key: str, v: Any) -> float | None:
        if v is None or v == "none":
            return None
        if isinstance(v, str):
            raise ConfigError(key, v, "must be a number or 'none'")
        return inner(key, v)

    return rule


def boolean(key: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise ConfigError(key, v, "must be true or false")
    return v


def interval(key: str, v: Any) -> tuple[float, float]:
    if (not isinstance(v, (list, tuple)) or len(v) != 2
            or not all(is_number(e) for e in v)):
        raise ConfigError(key, v, "must be a list of two numbers [start, end]")
    a, b = to_float(key, v[0]), to_float(key, v[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ConfigError(key, v, "must be finite")
    if not b > a:
        raise ConfigError(key, v, "end must be greater than start")
    return (a, b)


def game_assumption(key: str, v: Any) -> str:
    """``"true"`` (TOML's bare ``true`` accepted) or ``"belief"``."""
    if v is True or (isinstance(v, str) and v in ("true", "belief")):
        return "true" if v is True else v
    raise ConfigError(key, v, "must be one of 'true', 'belief'")


def levels(key: str, v: Any) -> tuple[float, ...]:
    """Distinct numbers in (0, 1], one of them 1 (likelihood temperatures)."""
    if (not isinstance(v, (list, tuple)) or not v or not all(is_number(e) for e in v)):
        raise ConfigError(key, v, "must be a non-empty list of numbers in (0, 1]")
    b = tuple(to_float(key, e) for e in v)
    if not all(0.0 < e <= 1.0 for e in b) or 1.0 not in b or len(set(b)) != len(b):
        raise ConfigError(key, v, "must be distinct numbers in (0, 1], one of them 1")
    return b


def path_or_none(key: str, v: Any) -> str | None:
    """A file name (a non-empty string), or ``"none"``."""
    if v is None or v == "none":
        return None
    if not isinstance(v, str) or not v.strip():
        raise ConfigError(key, v, "must be a file name or 'none'")
    return v


POS = number(0.0, lo_open=True)
NONNEG = number(0.0)
FINITE = number()
