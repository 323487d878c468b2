"""The package's import layers (design/layout.md), walked with :mod:`ast`.

A module may import only from its own package, from the packages of a lower
layer, and from the shared ones (``config``, ``params``, ``numerics/``,
``util/``, ``_version``). Every import counts, also those deferred inside a
function, so a lower layer can never reach up, not even lazily. The test also
fails when a module is not placed in any layer, so a new package has to be
given its place here.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import hsc_verify

PKG = Path(hsc_verify.__file__).resolve().parent

#: Layer of each top-level module or subpackage (lower imports nothing higher).
#: Packages on one layer do not import each other, except as in SIDEWAYS.
LAYERS: dict[str, int] = {
    "_version": 0, "util": 0,
    "config": 1,
    "params": 2, "settings": 2, "numerics": 2,
    "plant": 3, "scenario": 3,
    "game": 4,
    "solvers": 5,
    "sim": 6,
    "estimate": 7, "maps": 7, "analysis": 7,
    "adapt": 8,
    "studies": 9,  # the Monte Carlo and parameter studies, as data
    "reports": 10,  # Markdown, JSON and figures of the studies' results
    "api": 11, "testing": 11,
    "cli": 12, "explore": 12,  # the front ends: both build on api (simulate_json)
    "__init__": 13,
}
#: The shared units (``_version``, ``util``, ``config``, ``settings``, ``params``,
#: ``numerics``) sit in the lowest layers, so every package above may import them.
#: Allowed imports between packages of the same layer: params' dataclasses are
#: settings (:mod:`hsc_verify.settings`, the schema's rules applied by one base).
SIDEWAYS: set[tuple[str, str]] = {("params", "settings")}


def _unit(path: Path) -> str:
    rel = path.relative_to(PKG)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _imports(path: Path, rel: Path | None = None) -> list[tuple[int, str]]:
    """(line, top-level unit) of every intra-package import in a module.

    ``rel`` is the module's path inside the package (default: from ``path``).
    """
    tree = ast.parse(path.read_text(encoding="utf-8"))
    parts = list((rel or path.relative_to(PKG)).with_suffix("").parts)
    pkg = parts[:-1]  # the module's package, relative to hsc_verify
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[: len(pkg) - (node.level - 1)]
                if node.level - 1 > len(pkg):
                    raise AssertionError(f"{path}: import beyond the package")
                mod = [*base, *(node.module.split(".") if node.module else [])]
            elif node.module and node.module.split(".")[0] == "hsc_verify":
                mod = node.module.split(".")[1:]
            else:
                continue
            if mod:
                out.append((node.lineno, mod[0]))
            else:  # from . import a, b  (at the package root)
                out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                p = a.name.split(".")
                if p[0] == "hsc_verify" and len(p) > 1:
                    out.append((node.lineno, p[1]))
    return out


MODULES = sorted(PKG.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PKG)))
def test_imports_respect_the_layers(path: Path) -> None:
    me = _unit(path)
    assert me in LAYERS, f"{me}: not placed in a layer (add it to LAYERS)"
    bad = []
    for line, other in _imports(path):
        if other == me:
            continue
        assert other in LAYERS, f"{path.name}:{line}: imports unknown unit {other!r}"
        if LAYERS[other] < LAYERS[me]:
            continue
        if LAYERS[other] == LAYERS[me] and (me, other) in SIDEWAYS:
            continue
        bad.append(f"line {line}: {me} (layer {LAYERS[me]}) imports {other} "
                   f"(layer {LAYERS[other]})")
    assert not bad, f"{path.relative_to(PKG)}: " + "; ".join(bad)


def test_the_walker_sees_a_violation(tmp_path: Path) -> None:
    """The walker itself finds a deferred upward import (so the test can fail)."""
    probe = tmp_path / "probe.py"
    probe.write_text("import numpy\n\ndef f():\n    from ..reports import plots\n"
                     "    from hsc_verify.sim.engine import run\n")
    found = _imports(probe, rel=Path("plant/linear.py"))
    assert found == [(4, "reports"), (5, "sim")]
