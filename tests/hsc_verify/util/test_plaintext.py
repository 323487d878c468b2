"""Tests of :mod:`hsc_verify.util.plaintext`: ASCII stand-ins instead of UnicodeEncodeError.

Oracles: real text streams over bytes with the encodings and error
handlers Python gives stdout under ``PYTHONIOENCODING=ascii`` (strict) and
in a C locale without UTF-8 mode (surrogateescape); the lines ``train`` and
``evaluate`` print.
"""

from __future__ import annotations

import io

import pytest

from hsc_verify.util.plaintext import ASCII_REPLACEMENTS, ERROR_HANDLER, make_safe

#: What the commands print (train's summary, an evaluate claim line).
LINES = ("validation: ∫|τ_T| / clairvoyant's: geometric mean 1.0874",
         "  ✓ claim: 0.9 (bound ≤ 1.1)", "  ✗ claim – measured …")


def _stream(encoding: str, errors: str) -> tuple[io.BytesIO, io.TextIOWrapper]:
    raw = io.BytesIO()
    return raw, io.TextIOWrapper(raw, encoding=encoding, errors=errors, write_through=True)


@pytest.mark.parametrize("errors", ["strict", "surrogateescape"])
def test_the_commands_lines_fail_on_such_a_stream_unless_made_safe(errors: str) -> None:
    raw, s = _stream("ascii", errors)
    with pytest.raises(UnicodeEncodeError):
        print(LINES[0], file=s)
    assert make_safe(s) and s.errors == ERROR_HANDLER
    for line in LINES:
        print(line, file=s)
    out = raw.getvalue().decode("ascii")
    assert "int|tau_T|" in out and "  + claim: 0.9 (bound <= 1.1)" in out
    assert "  x claim - measured ..." in out


def test_escaped_bytes_are_written_back_and_unknown_characters_escaped() -> None:
    raw, s = _stream("ascii", "surrogateescape")
    make_safe(s)
    name = b"run-\xff.nc".decode("ascii", "surrogateescape")  # an undecodable file name
    print(name, "☃", file=s)
    assert raw.getvalue() == b"run-\xff.nc \\u2603\n"


def test_a_utf8_stream_prints_the_characters_themselves() -> None:
    raw, s = _stream("utf-8", "strict")
    make_safe(s)
    print(LINES[1], file=s)
    assert raw.getvalue().decode("utf-8") == LINES[1] + "\n"


@pytest.mark.parametrize("errors", ["backslashreplace", "replace", ERROR_HANDLER])
def test_a_stream_that_already_replaces_is_left_alone(errors: str) -> None:
    _, s = _stream("ascii", errors)
    assert not make_safe(s) and s.errors == errors


def test_objects_without_reconfigure_are_left_alone() -> None:
    assert not make_safe(io.StringIO())


def test_replacements_are_ascii_and_cover_the_printed_characters() -> None:
    assert all(v.isascii() and not k.isascii() for k, v in ASCII_REPLACEMENTS.items())
    printed = {ch for line in LINES for ch in line if not ch.isascii()}
    assert printed <= set(ASCII_REPLACEMENTS)


def test_decoding_errors_are_not_handled() -> None:
    with pytest.raises(UnicodeDecodeError):
        b"\xff".decode("ascii", ERROR_HANDLER)
