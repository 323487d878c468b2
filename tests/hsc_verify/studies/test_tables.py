"""Plain-text tables: rows, continuations, a study's data variables."""

from __future__ import annotations

import pytest

from hsc_verify.studies.conflict_forms import METRICS as CONFLICT_METRICS
from hsc_verify.studies.friction import METRICS as FRICTION_METRICS
from hsc_verify.studies.tables import rows, variables


def test_rows_and_continuations_in_order() -> None:
    v = variables("""
b_second  [N m s]  integral of |tau_T|
a_first   []       one line that goes on
                   on the next one
""")
    assert list(v) == ["b_second", "a_first"]
    assert v["b_second"] == ("N m s", "integral of |tau_T|")
    assert v["a_first"] == ("", "one line that goes on on the next one")
    with pytest.raises(TypeError):
        v["c"] = ("1", "read-only")  # type: ignore[index]


@pytest.mark.parametrize("bad", ["name without units", "  continuation first"])
def test_a_bad_line_is_refused(bad: str) -> None:
    with pytest.raises(ValueError, match="not a variable"):
        variables(bad)


@pytest.mark.parametrize("table", [CONFLICT_METRICS, FRICTION_METRICS])
def test_the_studies_tables_are_whole(table) -> None:
    assert table["collision"][0] == "1" and table["int_abs_tau_t"][0] == "N m s"
    assert all(name and not name.endswith(" ") and "  " not in name
               for _, name in table.values())


def test_rows_join_a_continuation_to_the_last_cell() -> None:
    import re

    got = rows("a 1 first\n  second\nb 2 third\n", re.compile(r"(\w) (\d) (.*)"), "a row")
    assert got == [["a", "1", "first second"], ["b", "2", "third"]]
