"""Profile the closed loop (issue 25): where a certified run's time goes, as Markdown.

Runs the default case (neutral, w_HR = 0.2, w_AR = 0.8, exact solver, linear
plant, 450 updates) with one BLAS thread: ``repeat`` timed runs each without
and with the certificate (medians), then ``profiled`` certified runs under
:mod:`cProfile`, and writes the medians, the time per update and the
functions with the most own time to ``out`` (and prints them).

Usage: ``python validation/profile_loop.py [--out validation/reports/profile_loop.md]``
"""

from __future__ import annotations

import cProfile
import io
import pstats
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from hsc_verify.config import load_config
from hsc_verify.sim import Setup, run
from hsc_verify.solvers import make_solver, paper_accept
from hsc_verify.util.blas import set_blas_threads
from hsc_verify.util.scriptargs import parse_dataclass_args


@dataclass(frozen=True)
class Args:
    out: str = "validation/reports/profile_loop.md"
    """where the Markdown summary is written (it is also printed)"""
    repeat: int = 15
    """timed runs of each kind; the medians are reported"""
    profiled: int = 20
    """certified runs under cProfile"""
    top: int = 20
    """functions listed, by own time"""


def _median_ms(fn, n: int) -> float:
    t = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        t.append(time.perf_counter() - t0)
    return sorted(t)[n // 2] * 1e3


def main(argv: list[str] | None = None) -> int:
    a = parse_dataclass_args(Args, argv, __doc__.splitlines()[0])
    set_blas_threads(1)
    cfg = load_config()
    setup = Setup.build(cfg, "neutral")
    sol = make_solver("exact", cfg)

    def one(certify: bool):
        return run(setup, 0.2, 0.8, sol, "linear", certify=certify, accept=paper_accept("exact"))

    for _ in range(3):
        one(True)  # the weighted game's factorisations, caches
    n_upd = len(one(False).kkt)
    plain, cert = _median_ms(lambda: one(False), a.repeat), _median_ms(lambda: one(True), a.repeat)
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(a.profiled):
        one(True)
    pr.disable()
    buf = io.StringIO()
    st = pstats.Stats(pr, stream=buf)
    st.sort_stats("tottime").print_stats(a.top)
    table = buf.getvalue().strip().splitlines()
    start = next(i for i, ln in enumerate(table) if ln.lstrip().startswith("ncalls"))
    lines = [
        "# Where a closed-loop run's time goes (issue 25)", "",
        "Default case: neutral, w_HR = 0.2, w_AR = 0.8, exact solver, linear plant, "
        f"{n_upd} updates, one BLAS thread (`python validation/profile_loop.py`).", "",
        "| run | median of " + str(a.repeat) + " [ms] | per update [µs] |", "|---|---:|---:|",
        f"| uncertified | {plain:.2f} | {plain / n_upd * 1e3:.1f} |",
        f"| certified | {cert:.2f} | {cert / n_upd * 1e3:.1f} |",
        f"| certificate alone (difference) | {cert - plain:.2f} | "
        f"{(cert - plain) / n_upd * 1e3:.1f} |", "",
        f"cProfile of {a.profiled} certified runs (profiling slows each call; the ranking, "
        f"not the seconds, is the finding), the {a.top} functions with the most own time:", "",
        "```", *[ln.replace(str(Path.cwd()) + "/", "") for ln in table[start:]], "```", ""]
    text = "\n".join(lines)
    print(text)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
