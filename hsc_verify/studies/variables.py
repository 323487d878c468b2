"""The data variables of a study's data set, written as a plain-text table.

One variable a line: its name, its units in brackets and its long name; a
line that starts with a blank continues the long name above it::

    min_clearance  [m]  clearance alongside the obstacle
                        (negative: collision)
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from types import MappingProxyType

__all__ = ["variables"]

_ROW = re.compile(r"(\S+)\s+\[([^\]]*)\]\s+(.*)")


def variables(text: str) -> Mapping[str, tuple[str, str]]:
    """Name -> (units, long name) of the table ``text``, in its order.

    Raises
    ------
    ValueError
        A line is neither a row nor a continuation.
    """
    out: dict[str, tuple[str, str]] = {}
    for line in text.strip("\n").splitlines():
        if line[:1].isspace() and out:
            name = next(reversed(out))
            out[name] = (out[name][0], f"{out[name][1]} {line.strip()}")
            continue
        m = _ROW.fullmatch(line.rstrip())
        if m is None:
            raise ValueError(f"not a variable: {line!r}")
        out[m[1]] = (m[2], m[3])
    return MappingProxyType(out)
