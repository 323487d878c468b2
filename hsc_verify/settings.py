"""Frozen settings validated with the configuration schema's rules, and read from it.

A settings dataclass names its configuration keys once, in its class
statement, and inherits the rest::

    @dataclass(frozen=True)
    class IBRSettings(Settings, prefix="ibr."):
        max_iter: int = 5     # key ibr.max_iter
        tol: float = 1e-10    # key ibr.tol
        qp_tol: float = 1e-12 # no key ibr.qp_tol: not checked, not read

The field ``f`` has the key ``prefix + f`` unless ``keys`` maps it to another
one; a field whose key is not in :data:`~hsc_verify.config.SCHEMA` is left to
the class. At construction every keyed field is checked with its key's rule
and the normalised value stored (so a value refused in a configuration file
is refused here with the same one-line
:class:`~hsc_verify.config.ConfigError`), and :meth:`Settings.from_config`
reads each keyed field from its key. A class with cross-field rules extends
``__post_init__`` and calls ``super().__post_init__()`` first.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields
from types import MappingProxyType
from typing import Any, ClassVar, Self

from .config import SCHEMA, Config

__all__ = ["Checked", "Settings"]


class Checked:
    """Base of a frozen dataclass whose fields obey configuration keys' rules.

    Class keywords: ``prefix`` (the key of field ``f`` is ``prefix + f``),
    ``keys`` (field -> key where the name differs) and ``label`` (the name a
    refusal shows, a format string of ``{field}``; default the key itself).
    """

    _prefix: ClassVar[str] = ""
    _keys: ClassVar[Mapping[str, str]] = MappingProxyType({})
    _label: ClassVar[str | None] = None

    def __init_subclass__(cls, prefix: str = "", keys: Mapping[str, str] | None = None,
                          label: str | None = None, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._prefix = prefix
        cls._keys = MappingProxyType(dict(keys or {}))
        cls._label = label

    @classmethod
    def config_keys(cls) -> dict[str, str]:
        """Field name -> configuration key, for every field that has a key in the schema."""
        return {name: key for name, key, _, _ in cls._checks()}

    @classmethod
    def _checks(cls) -> tuple[tuple[str, str, str, Any], ...]:
        """(field, key, shown name, rule) of every keyed field, built once per class (a
        settings value such as ``Weights`` is made at every decision window)."""
        cached = cls.__dict__.get("_checks_cache")
        if cached is None:
            named = ((f.name, cls._keys.get(f.name, cls._prefix + f.name)) for f in fields(cls))
            cached = tuple(
                (name, key, key if cls._label is None else cls._label.format(field=name),
                 SCHEMA[key][0]) for name, key in named if key in SCHEMA)
            cls._checks_cache = cached  # a class attribute: immutable, one per class
        return cached

    def __post_init__(self) -> None:
        for name, _key, shown, rule in self._checks():
            object.__setattr__(self, name, rule(shown, getattr(self, name)))


class Settings(Checked):
    """A :class:`Checked` dataclass that is read from a configuration's keys."""

    @classmethod
    def from_config(cls, cfg: Config) -> Self:
        """Each keyed field read from its key of ``cfg`` (validated), the rest at their defaults."""
        return cls(**{name: cfg[key] for name, key in cls.config_keys().items()})
