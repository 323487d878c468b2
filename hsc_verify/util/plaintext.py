"""Output for streams that cannot encode it: readable ASCII replacements, never an error.

``train`` and ``evaluate`` print ``∫|τ_T|``, ``✓`` and ``✗``. A stream whose
encoding lacks them fails on the first one with :class:`UnicodeEncodeError`:
``PYTHONIOENCODING=ascii`` (errors ``strict``), or a C/POSIX locale with
Python's UTF-8 mode off (``LC_ALL=C PYTHONUTF8=0``: stdout is ASCII with
errors ``surrogateescape``, which fails on any non-ASCII character that is not
an escaped byte). :func:`make_safe` gives such a stream the error handler
:data:`ERROR_HANDLER`, which writes

- the :data:`ASCII_REPLACEMENTS` of the characters this package prints
  (``∫`` -> ``int``, ``τ`` -> ``tau``, ``✓`` -> ``+``, ``✗`` -> ``x``...);
- escaped bytes (lone surrogates U+DC80..U+DCFF, e.g. an undecodable file
  name) as the original bytes, as ``surrogateescape`` would;
- anything else as a backslash escape (``\\u2603``).

On a UTF-8 stream the handler only ever sees lone surrogates (escaped bytes).
"""

from __future__ import annotations

import codecs
from typing import Any, TextIO

__all__ = ["ASCII_REPLACEMENTS", "ERROR_HANDLER", "ascii_error_handler", "make_safe"]

#: Name of the codec error handler (registered on import).
ERROR_HANDLER = "hsc_verify.ascii_replace"
#: ASCII stand-ins of the non-ASCII characters the commands print.
ASCII_REPLACEMENTS: dict[str, str] = {
    "∫": "int", "τ": "tau", "✓": "+", "✗": "x", "–": "-", "—": "--", "…": "...",
    "≤": "<=", "≥": ">=", "±": "+-", "×": "x", "·": ".", "°": "deg", "µ": "u", "μ": "mu",
    "σ": "sigma", "κ": "kappa", "θ": "theta", "ρ": "rho", "π": "pi", "Δ": "Delta",
    "→": "->", "←": "<-", "≈": "~", "²": "^2", "³": "^3", "█": "#",
}
#: Error handlers that already replace rather than fail.
_REPLACING = frozenset({"replace", "backslashreplace", "namereplace", "xmlcharrefreplace",
                        "ignore", ERROR_HANDLER})


def _stand_in(ch: str, encoding: str) -> bytes:
    """The bytes written for one character the encoding cannot encode."""
    if 0xDC80 <= ord(ch) <= 0xDCFF:  # an escaped byte (surrogateescape)
        return bytes([ord(ch) - 0xDC00])
    text = ASCII_REPLACEMENTS.get(ch)
    if text is None:
        text = ch.encode("ascii", "backslashreplace").decode("ascii")
    return text.encode(encoding, "backslashreplace")


def ascii_error_handler(exc: UnicodeError) -> tuple[bytes, int]:
    """Codec error handler of :data:`ERROR_HANDLER` (see the module docstring).

    Raises
    ------
    UnicodeError
        ``exc`` itself when it is not an encoding error (decoding is not handled).
    """
    if not isinstance(exc, UnicodeEncodeError):
        raise exc
    chunk = exc.object[exc.start:exc.end]
    return b"".join(_stand_in(ch, exc.encoding) for ch in chunk), exc.end


codecs.register_error(ERROR_HANDLER, ascii_error_handler)


def make_safe(stream: TextIO | Any) -> bool:
    """Give ``stream`` the :data:`ERROR_HANDLER` unless its errors already replace.

    A stream without ``reconfigure`` (not a :class:`io.TextIOWrapper`), or a
    closed one, is left alone.

    Returns
    -------
    bool
        Whether the stream was reconfigured.
    """
    reconfigure = getattr(stream, "reconfigure", None)
    if reconfigure is None or getattr(stream, "errors", None) in _REPLACING:
        return False
    try:
        reconfigure(errors=ERROR_HANDLER)
    except (ValueError, OSError):  # closed, or not reconfigurable now
        return False
    return True
