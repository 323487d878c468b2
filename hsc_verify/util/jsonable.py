"""The one conversion of report and checkpoint payloads to JSON-ready values."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["jsonable"]


def jsonable(v: Any) -> Any:
    """``v`` with tuples as lists, numpy arrays and scalars as Python values, recursively.

    A non-finite float (``inf``, ``-inf``, ``nan``) becomes its ``str`` (JSON
    has no such numbers); dict keys are kept as they are; an object with an
    ``as_json()`` (a report's verdict) is that.
    """
    if hasattr(v, "as_json"):
        return jsonable(v.as_json())
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, dict):
        return {k: jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if hasattr(v, "tolist"):  # numpy arrays and scalars
        return jsonable(v.tolist())
    return v
