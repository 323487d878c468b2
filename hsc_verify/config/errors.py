"""The one error of the configuration: a refused key or value, in one line."""

from __future__ import annotations

import numbers
from typing import Any

__all__ = ["MAX_SHOWN", "ConfigError", "show"]


class ConfigError(ValueError):
    """A configuration value was refused; the message names key, value and rule."""

    def __init__(self, key: str, value: Any, rule: str) -> None:
        self.key = key
        self.value = value
        self.rule = rule
        super().__init__(f"{key} = {show(value)}: {rule}")

    def __reduce__(self) -> tuple:
        """Picklable, subclass kept (a refusal in a sweep worker crosses processes)."""
        return (_rebuild_config_error, (type(self), self.key, self.value, self.rule))


def _rebuild_config_error(cls: type[ConfigError], key: str, value: Any, rule: str
                          ) -> ConfigError:
    err = ConfigError.__new__(cls)
    ConfigError.__init__(err, key, value, rule)
    return err


#: The longest value an error message shows, characters; a longer one is cut
#: and its length given (a 100,000-character value is not echoed whole).
MAX_SHOWN = 80


def show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        try:
            text = str(value)
        except ValueError:  # beyond Python's int-to-str digit limit
            return f"an integer of about {value.bit_length() * 0.30103:.0f} digits"
    else:
        text = str(value)
    quoted = isinstance(value, str)
    if len(text) > MAX_SHOWN:  # the length is the value's own, without the quotes
        cut = repr(text[:MAX_SHOWN - 20]) if quoted else text[:MAX_SHOWN - 20]
        return f"{cut}… ({len(text)} characters)"
    return repr(text) if quoted else text

