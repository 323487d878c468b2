"""Tests of the compiled CasADi functions (numerics/compiled.py).

Oracles: CasADi's own virtual machine on the same function (the compiled C
must give its numbers bit for bit), the closed form of a small function, and
the cache's contract (a second compilation of the same function is a cache hit,
another function a different library). Skipped where no C compiler is found.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from hsc_verify.numerics.compiled import CompileError, compile_functions, compiler

ca = pytest.importorskip("casadi")
pytestmark = pytest.mark.skipif(
    not (shutil.which("gcc") or shutil.which("cc")), reason="no C compiler (gcc or cc)")


def _small(scale: float = 2.0) -> ca.Function:
    """(x (3,), A (3, 2)) -> (sin(x) * scale + atan2(x, 1 + x^2), A' x, |x|^2)."""
    x, A = ca.SX.sym("x", 3), ca.SX.sym("A", 3, 2)
    out = ca.sin(x) * scale + ca.atan2(x, 1 + x * x)
    return ca.Function(f"small_{str(scale).replace('.', '_')}", [x, A],
                       [out, A.T @ x, ca.sumsqr(x)])


def test_compiled_equals_the_vm_bit_for_bit_and_the_closed_form(tmp_path: Path) -> None:
    fn = _small()
    (c,), (rec,) = compile_functions([fn], cache=tmp_path, progress=False)
    assert not rec.cached and rec.path.exists() and rec.c_bytes > 0
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, A = rng.normal(size=3) * 3, rng.normal(size=(3, 2))
        got = c(x, A)
        want = [np.asarray(v).ravel() for v in fn(x, A)]
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
        np.testing.assert_allclose(got[0], 2 * np.sin(x) + np.arctan2(x, 1 + x * x),
                                   rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(got[1], A.T @ x, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(got[2], [x @ x], rtol=1e-15)


def test_bind_fixes_the_leading_arguments_independently(tmp_path: Path) -> None:
    (c,), _ = compile_functions([_small()], cache=tmp_path, progress=False)
    rng = np.random.default_rng(2)
    A1, A2 = rng.normal(size=(3, 2)), rng.normal(size=(3, 2))
    x1, x2 = rng.normal(size=3), rng.normal(size=3)
    b1, b2 = c.bind(x1), c.bind(x2)  # two at once: each keeps its own pointers
    for _ in range(2):
        for b, x, A in ((b1, x1, A1), (b2, x2, A2)):
            for g, w in zip(b(A), c(x, A), strict=True):
                np.testing.assert_array_equal(g, w)
    with pytest.raises(TypeError, match="takes 1 arguments"):
        b1(A1, A2)


def test_cache_hit_and_a_new_library_for_another_function(tmp_path: Path) -> None:
    _, (first,) = compile_functions([_small()], cache=tmp_path, progress=False)
    _, (again,) = compile_functions([_small()], cache=tmp_path, progress=False)
    assert again.cached and again.path == first.path
    _, (other,) = compile_functions([_small(3.0)], cache=tmp_path, progress=False)
    assert not other.cached and other.path != first.path
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [first.path.name, other.path.name])  # no temporary left behind


def test_arguments_are_checked(tmp_path: Path) -> None:
    (c,), _ = compile_functions([_small()], cache=tmp_path, progress=False)
    with pytest.raises(TypeError, match="takes 2 arguments"):
        c(np.zeros(3))
    with pytest.raises(ValueError, match="argument 1 has 5 elements, expected 6"):
        c(np.zeros(3), np.zeros(5))


def test_sparse_outputs_are_refused(tmp_path: Path) -> None:
    x = ca.SX.sym("x", 2)
    fn = ca.Function("sparse_out", [x], [ca.diag(x)])  # a 2 x 2 with 2 nonzeros
    with pytest.raises(ValueError, match="dense"):
        compile_functions([fn], cache=tmp_path, progress=False)


def test_no_compiler_and_a_failing_compiler_are_clear_errors(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(CompileError, match="no C compiler"):
        compiler()
    false = shutil.which("false")
    if false is None:
        pytest.skip("no `false` program to stand for a failing compiler")
    monkeypatch.setenv("CC", false)
    with pytest.raises(CompileError, match="failed on small_2_0"):
        compile_functions([_small()], cache=tmp_path, progress=False)
    assert not list(tmp_path.glob("*.so"))
