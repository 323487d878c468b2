"""CasADi functions generated to C once, compiled, cached on disk and called through ctypes.

CasADi's SX virtual machine interprets a function's instructions one by one
and converts every argument at each call (about 50 µs a call from Python).
The same instructions generated to C by CasADi's code generator and compiled
run 2-3 times faster, and called through :mod:`ctypes` with the argument
pointers set once, the call costs a few µs. The C code does the very
operations of the virtual machine in the same order (``-O2`` without
``-ffast-math`` keeps IEEE semantics and x86-64's default target has no fused
multiply-add), so its results are the same bit for bit; the tests check that.

The cache: ``$HSC_VERIFY_CACHE`` or ``$XDG_CACHE_HOME/hsc_verify`` (else
``~/.cache/hsc_verify``), subfolder ``casadi``; one shared library per
function, named by the SHA-256 of its generated C source, the compiler's
version line and the flags, so another model, horizon or compiler never picks
up a stale library. A library is written under a temporary name and renamed
into place, so processes compiling the same function at once (pool workers,
test workers) each end with a complete file. Compiling a large function takes
long (the nonlinear game's Jacobian-vector product at N_p = 100: 4.7 MB of C,
about 90 s with gcc ``-O2``); :func:`compile_functions` compiles several in
parallel and prints a progress line every 10 s while it waits.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..util.heartbeat import Heartbeat

if TYPE_CHECKING:
    import casadi as ca

__all__ = ["CompileError", "CompileRecord", "CompiledFunction", "cache_dir",
           "compile_functions", "compiler"]

#: The optimisation flags (no -ffast-math, no -march: the results stay the VM's).
FLAGS = ("-O2", "-shared", "-fPIC")


class CompileError(RuntimeError):
    """No C compiler, or the compiler failed (its message attached)."""


def cache_dir() -> Path:
    """The folder of the compiled libraries (module docstring), created if missing."""
    root = os.environ.get("HSC_VERIFY_CACHE")
    if root:
        base = Path(root)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        base = (Path(xdg) if xdg else Path.home() / ".cache") / "hsc_verify"
    d = base / "casadi"
    d.mkdir(parents=True, exist_ok=True)
    return d


def compiler() -> tuple[str, str]:
    """(path, version line) of the C compiler: ``$CC``, else gcc, else cc.

    Raises
    ------
    CompileError
        When none is found.
    """
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if not cc or not shutil.which(cc):
        raise CompileError("no C compiler found (set CC, or install gcc: "
                           "apt-get install -y gcc)")
    out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=60,
                         check=False)
    return cc, (out.stdout.splitlines() or [""])[0]


def _shape(p: Any) -> tuple[int, int]:
    """(rows, columns) of a CasADi compressed sparsity pointer ``p`` if it is dense.

    The format: ``rows, cols, 1`` for a dense matrix, else ``rows, cols``,
    the ncols + 1 column offsets (the first 0) and the row indices.

    Raises
    ------
    ValueError
        When the sparsity is not dense.
    """
    rows, cols = int(p[0]), int(p[1])
    if int(p[2]) != 1 and int(p[2 + cols]) != rows * cols:
        raise ValueError("only functions with dense inputs and outputs are supported")
    return rows, cols


class CompiledFunction:
    """A compiled CasADi function with dense inputs and outputs, called like the function.

    ``f(*args)`` takes one array per input (any shape with the input's number
    of elements, read in CasADi's column-major order, so an (n, m) input is
    an (n, m) array) and returns its outputs as new flat arrays (column-major):
    one array for a one-output function, else a tuple. :meth:`bind` fixes
    the leading arguments. Not thread-safe (one set of pointers per function).

    Parameters
    ----------
    path
        The shared library.
    name
        The function's name in it.
    """

    def __init__(self, path: Path, name: str) -> None:
        self.path, self.name = Path(path), name
        lib = ctypes.CDLL(str(self.path))
        self._lib = lib  # kept: the functions live as long as the library
        cint = ctypes.c_longlong
        if getattr(lib, f"{name}_casadi_int_size")() != ctypes.sizeof(cint):
            raise CompileError(f"{name}: casadi_int is not 64-bit in {path}")
        for attr in ("n_in", "n_out"):
            getattr(lib, f"{name}_{attr}").restype = cint
        spars_in = getattr(lib, f"{name}_sparsity_in")
        spars_out = getattr(lib, f"{name}_sparsity_out")
        for fn in (spars_in, spars_out):
            fn.restype = ctypes.POINTER(cint)
            fn.argtypes = [cint]
        self.n_in = int(getattr(lib, f"{name}_n_in")())
        self.n_out = int(getattr(lib, f"{name}_n_out")())
        self.in_shapes = [_shape(spars_in(i)) for i in range(self.n_in)]
        self.out_shapes = [_shape(spars_out(i)) for i in range(self.n_out)]
        sz = [cint() for _ in range(4)]
        work = getattr(lib, f"{name}_work")
        work.argtypes = [ctypes.POINTER(cint)] * 4
        if work(*[ctypes.byref(s) for s in sz]) != 0:
            raise CompileError(f"{name}: its work sizes could not be read")
        n_arg, n_res, n_iw, n_w = (int(s.value) for s in sz)
        self._arg = (ctypes.c_void_p * max(n_arg, self.n_in))()
        self._res = (ctypes.c_void_p * max(n_res, self.n_out))()
        self._iw = np.zeros(max(n_iw, 1), np.int64)
        self._w = np.zeros(max(n_w, 1))
        self._fn = getattr(lib, name)
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        self._sizes = [r * c for r, c in self.in_shapes]

    def _array(self, i: int, a: Any) -> np.ndarray:
        """Argument i as a contiguous float array in CasADi's column-major order."""
        if (type(a) is np.ndarray and a.ndim == 1 and a.dtype == np.float64
                and a.flags.c_contiguous and a.size == self._sizes[i]):
            return a  # the common case, as it is
        x = np.asarray(a, dtype=float)
        if x.size != self._sizes[i]:
            raise ValueError(f"{self.name}: argument {i} has {x.size} elements, "
                             f"expected {self._sizes[i]} (shape {self.in_shapes[i]})")
        return np.ravel(x, order="F")  # a copy only when needed

    def _invoke(self, argp: Any, keep: list[np.ndarray]) -> Any:
        """Call the C function on the argument pointers ``argp`` (``keep``: their arrays)."""
        del keep  # held by the caller until here: the pointers stay valid
        outs = [np.empty(r * c) for r, c in self.out_shapes]
        res = self._res
        for i, o in enumerate(outs):
            res[i] = o.ctypes.data
        if self._fn(argp, res, self._iw.ctypes.data, self._w.ctypes.data, 0):
            raise FloatingPointError(f"{self.name}: the compiled function reported an error")
        return outs[0] if self.n_out == 1 else tuple(outs)

    def __call__(self, *args: Any) -> Any:
        if len(args) != self.n_in:
            raise TypeError(f"{self.name} takes {self.n_in} arguments, got {len(args)}")
        keep = [self._array(i, a) for i, a in enumerate(args)]
        for i, x in enumerate(keep):
            self._arg[i] = x.ctypes.data
        return self._invoke(self._arg, keep)

    def bind(self, *leading: Any) -> Callable[..., Any]:
        """The function of its remaining arguments, the first ``len(leading)`` fixed.

        The fixed arguments are converted once (the call then converts only
        the others: the products of a GMRES solve share U and the update's
        data). Each bound function has its own argument pointers.
        """
        k = len(leading)
        if k > self.n_in:
            raise TypeError(f"{self.name} takes {self.n_in} arguments, got {k} to bind")
        fixed = [self._array(i, a) for i, a in enumerate(leading)]
        argp = (ctypes.c_void_p * len(self._arg))()
        for i, x in enumerate(fixed):
            argp[i] = x.ctypes.data

        def bound(*rest: Any) -> Any:
            if len(rest) != self.n_in - k:
                raise TypeError(f"{self.name} bound: takes {self.n_in - k} arguments, "
                                f"got {len(rest)}")
            keep = [self._array(k + i, a) for i, a in enumerate(rest)]
            for i, x in enumerate(keep):
                argp[k + i] = x.ctypes.data
            return self._invoke(argp, fixed + keep)

        return bound


@dataclass(frozen=True)
class CompileRecord:
    """What :func:`compile_functions` did for one function.

    Attributes
    ----------
    name
        The function's name.
    path
        Its shared library.
    cached
        True when the library was already in the cache.
    seconds
        Wall time of code generation and compilation (s; generation alone when cached).
    c_bytes
        Size of the generated C source.
    """

    name: str
    path: Path
    cached: bool
    seconds: float
    c_bytes: int


def compile_functions(fns: Sequence[ca.Function], cache: Path | None = None,
                      progress: bool = True
                      ) -> tuple[list[CompiledFunction], list[CompileRecord]]:
    """Generate, compile (in parallel, those not cached) and load CasADi functions.

    Parameters
    ----------
    fns
        CasADi functions with dense inputs and outputs.
    cache
        The folder of the libraries (default :func:`cache_dir`).
    progress
        Print a line on stderr every 10 s while a compiler runs.

    Returns
    -------
    (functions, records)
        The loaded functions, in the order of ``fns``, and what was done for each.

    Raises
    ------
    CompileError
        No compiler, or it failed (with its first lines of error).
    """
    import casadi as ca

    cache = cache_dir() if cache is None else Path(cache)
    cache.mkdir(parents=True, exist_ok=True)
    cc, version = compiler()
    jobs: list[tuple[int, subprocess.Popen[bytes], Path, Path, Path]] = []
    records: list[CompileRecord | None] = [None] * len(fns)
    t0, c_bytes = [0.0] * len(fns), [0] * len(fns)
    with tempfile.TemporaryDirectory(dir=cache, prefix=".gen-") as tmp:
        for k, fn in enumerate(fns):
            t0[k] = time.perf_counter()
            name = fn.name()
            src = Path(tmp) / f"{name}.c"
            gen = ca.CodeGenerator(src.name, {"with_header": False})
            gen.add(fn)
            gen.generate(tmp + os.sep)
            text = src.read_bytes()
            c_bytes[k] = len(text)
            key = hashlib.sha256(text + version.encode() + " ".join(FLAGS).encode()
                                 + ca.__version__.encode()).hexdigest()[:20]
            lib = cache / f"{name}-{key}.so"
            if lib.exists():
                records[k] = CompileRecord(name, lib, True, time.perf_counter() - t0[k],
                                           c_bytes[k])
                continue
            part = Path(tmp) / f"{name}.so"
            log = Path(tmp) / f"{name}.log"
            with log.open("wb") as err:
                proc = subprocess.Popen([cc, *FLAGS, "-o", str(part), str(src), "-lm"],
                                        stdout=err, stderr=subprocess.STDOUT)
            jobs.append((k, proc, part, lib, log))
        if jobs:
            what = ", ".join(f"{fns[k].name()}" for k, *_ in jobs)
            with Heartbeat(f"compiling {what} (once; cached in {cache})", prefix="hsc-verify",
                           enabled=progress):
                try:
                    for _, proc, *_ in jobs:
                        proc.wait()
                finally:
                    for _, proc, *_ in jobs:  # interrupted: no compiler left behind
                        if proc.poll() is None:
                            proc.kill()
                            proc.wait()
        for k, proc, part, lib, log in jobs:
            if proc.returncode != 0:
                msg = log.read_text(errors="replace").strip().splitlines()[:5]
                raise CompileError(f"{cc} failed on {fns[k].name()} "
                                   f"(exit {proc.returncode}): " + " | ".join(msg))
            os.replace(part, lib)
            records[k] = CompileRecord(fns[k].name(), lib, False,
                                       time.perf_counter() - t0[k], c_bytes[k])
    done = [r for r in records if r is not None]
    return [CompiledFunction(r.path, r.name) for r in done], done
