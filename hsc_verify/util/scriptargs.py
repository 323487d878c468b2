"""CleanRL-style script arguments: a dataclass whose fields are the flags.

Each field becomes ``--field-name``; the string literal under a field is its
help text; ``bool`` fields are switches; a field named ``sets`` is a
repeatable ``KEY=VALUE`` option. Used by the scripts in ``analysis/`` and
``validation/``.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
from typing import Any, TypeVar

__all__ = ["field_docs", "parse_dataclass_args"]

T = TypeVar("T")


def field_docs(cls: type) -> dict[str, str]:
    """The string literal under each field of a dataclass (its help text)."""
    body = ast.parse(inspect.getsource(cls)).body[0].body  # type: ignore[attr-defined]
    docs = {}
    for a, b in itertools.pairwise(body):
        if (isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name)
                and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)):
            docs[a.target.id] = str(b.value.value)
    return docs


def parse_dataclass_args(cls: type[T], argv: list[str] | None = None,
                         description: str = "") -> T:
    """Build an argparse parser from the fields of ``cls`` and parse ``argv``."""
    ap = argparse.ArgumentParser(description=description)
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        flag = "--" + f.name.replace("_", "-")
        default: Any = (f.default if f.default is not dataclasses.MISSING
                        else f.default_factory())  # type: ignore[misc]
        hlp = docs.get(f.name, "") + (f" (default: {default})" if default not in ([], None)
                                      else "")
        if f.type in ("bool", bool):
            ap.add_argument(flag, action="store_true", default=default, help=hlp)
        elif f.name == "sets":
            ap.add_argument(flag, action="append", default=[], metavar="KEY=VALUE", help=hlp)
        else:
            typ = {"int": int, "float": float}.get(str(f.type), str)
            ap.add_argument(flag, type=typ, default=default, help=hlp)
    return cls(**vars(ap.parse_args(argv)))
