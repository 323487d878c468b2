"""Limit the BLAS thread pools of this process (OpenBLAS), without threadpoolctl.

A closed-loop run is hundreds of small (40 x 40) matrix products; OpenBLAS's
own threads only add synchronisation to them, and with several sweep workers
on the same cores they oversubscribe the machine (a run measured 120 ms with
the default pools against 27 ms with one thread on a 2-core machine). Loky and
Dask's nanny already start their worker processes with ``OPENBLAS_NUM_THREADS=1``;
this module covers the cases they do not (the sequential backend, a Dask
cluster with ``processes=False``, the test suite) by calling OpenBLAS's
``*_set_num_threads`` on every OpenBLAS library loaded in the process.

Best effort: on a platform without ``/proc/self/maps`` or with another BLAS,
it does nothing.
"""

from __future__ import annotations

import ctypes
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["blas_threads", "get_blas_threads", "set_blas_threads"]

_SET = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
        "openblas_set_num_threads64_", "openblas_set_num_threads")
_GET = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
        "openblas_get_num_threads64_", "openblas_get_num_threads")


def _libraries() -> list[ctypes.CDLL]:
    """The OpenBLAS shared libraries mapped into this process."""
    paths: list[str] = []
    try:
        with open("/proc/self/maps") as fh:
            for line in fh:
                p = line.rsplit(None, 1)[-1]
                if "openblas" in p.lower() and ".so" in p and p not in paths:
                    paths.append(p)
    except OSError:
        return []
    libs = []
    for p in paths:
        try:
            libs.append(ctypes.CDLL(p))
        except OSError:
            continue
    return libs


def _function(lib: ctypes.CDLL, names: tuple[str, ...]) -> ctypes._CFuncPtr | None:
    for name in names:
        fn = getattr(lib, name, None)
        if fn is not None:
            return fn
    return None


def _get(libs: list[ctypes.CDLL]) -> list[int]:
    out = []
    for lib in libs:
        fn = _function(lib, _GET)
        if fn is not None:
            out.append(int(fn()))
    return out


def _set(libs: list[ctypes.CDLL], n: int | list[int]) -> None:
    counts = [n] * len(libs) if isinstance(n, int) else list(n)
    for lib, k in zip(libs, counts, strict=False):
        fn = _function(lib, _SET)
        if fn is not None:
            fn(int(k))


def get_blas_threads() -> list[int]:
    """Thread counts of the loaded OpenBLAS libraries (empty when none is found)."""
    return _get(_libraries())


def set_blas_threads(n: int | list[int]) -> None:
    """Set every loaded OpenBLAS library to ``n`` threads (or one count per library)."""
    _set(_libraries(), n)


@contextmanager
def blas_threads(n: int = 1) -> Iterator[None]:
    """Run a block with ``n`` BLAS threads, restoring the previous counts after it.

    The libraries are looked up once for the block (reading ``/proc/self/maps`` and
    opening each library costs about 1 ms in a process that has torch loaded).
    """
    libs = _libraries()
    before = _get(libs)
    _set(libs, n)
    try:
        yield
    finally:
        if before:
            _set(libs, before)
