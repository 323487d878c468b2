"""Tables written as plain text: one row a line, its cells matched by a pattern.

A line that starts with a blank continues the last cell of the row above
(joined with one space). :func:`variables` reads the data variables of a
study's data set, a name, its units in brackets and its long name::

    min_clearance  [m]  clearance alongside the obstacle
                        (negative: collision)
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from types import MappingProxyType

__all__ = ["rows", "variables"]

_VARIABLE = re.compile(r"(\S+)\s+\[([^\]]*)\]\s+(.*)")


def rows(text: str, pattern: re.Pattern[str], what: str) -> list[list[str]]:
    """The cells (``pattern``'s groups) of each row of ``text``, in order.

    Raises
    ------
    ValueError
        A line is neither a row nor a continuation (``what``: the rows' name).
    """
    out: list[list[str]] = []
    for line in text.strip("\n").splitlines():
        if line[:1].isspace() and out:
            out[-1][-1] += " " + line.strip()
            continue
        m = pattern.fullmatch(line.rstrip())
        if m is None:
            raise ValueError(f"not {what}: {line!r}")
        out.append(list(m.groups()))
    return out


def variables(text: str) -> Mapping[str, tuple[str, str]]:
    """Name -> (units, long name) of the variables of the table ``text``, in its order."""
    return MappingProxyType({n: (u, t) for n, u, t in rows(text, _VARIABLE, "a variable")})
