"""``hsc-verify benchmark`` of an earlier commit against the working tree, interleaved.

The VM's speed drifts by tens of percent between runs, so two benchmarks taken
minutes apart say little about a change. This script checks the ``base`` commit
out in a temporary git worktree and runs ``hsc-verify benchmark`` of the base
and of this checkout alternately, ``rounds`` times each, every run in a fresh
interpreter with one BLAS thread (the base through ``PYTHONPATH``, so both use
this environment's numpy, scipy and solvers). For every timing both JSONs hold
(seconds, keys ending in ``_s``) it prints the median over the rounds of each
side and their ratio new/base, and the median of the per-round ratios (each
round's two runs are next to each other in time, so drift cancels best there).
Ratios that the two versions define alike are compared; keys only one side has
are listed apart.

Usage: ``python validation/compare_benchmark.py --base COMMIT [--rounds 5]
[--new COMMIT] [--repeat 7] [--out validation/reports/benchmark_compare.md]``
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from worktrees import checked_out, short

from hsc_verify.util.atomic import atomic_write_text
from hsc_verify.util.scriptargs import parse_dataclass_args

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Args:
    base: str = "HEAD"
    """the commit to compare against (any git revision)"""
    new: str = ""
    """a commit to measure instead of the working tree (checked out like the base)"""
    rounds: int = 5
    """benchmark runs of each side, alternating"""
    repeat: int = 7
    """the benchmark's own --repeat (runs per whole-run timing)"""
    out: str = ""
    """where the Markdown table is written (printed always)"""


def _timings(doc: dict, prefix: str = "") -> dict[str, float]:
    """Every timing in seconds of a benchmark JSON, by dotted key."""
    found: dict[str, float] = {}
    for key, value in doc.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            found.update(_timings(value, f"{name}."))
        elif isinstance(value, (int, float)) and not isinstance(value, bool) and (
                name.endswith("_s") or "_s." in name):
            found[name] = float(value)
    return found


def _run(root: Path, repeat: int) -> dict[str, float]:
    """One ``hsc-verify benchmark`` of the package under ``root``, its timings."""
    env = dict(os.environ, PYTHONPATH=str(root), OPENBLAS_NUM_THREADS="1",
               OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.json"
        code = ("import sys; from hsc_verify.cli import main; "
                "sys.exit(main(sys.argv[1:]))")
        subprocess.run([sys.executable, "-c", code, "benchmark", "--repeat", str(repeat),
                        "--out", str(out)], cwd=root, env=env, check=True,
                       stdout=subprocess.DEVNULL)
        return _timings(json.loads(out.read_text()))


def compare(base_root: Path, new_root: Path, rounds: int, repeat: int) -> str:
    """Alternate the two benchmarks and return the Markdown table."""
    base_runs: list[dict[str, float]] = []
    new_runs: list[dict[str, float]] = []
    for k in range(rounds):
        first, second = ((base_root, base_runs), (new_root, new_runs))[:: 1 if k % 2 == 0 else -1]
        for root, runs in (first, second):
            runs.append(_run(root, repeat))
        print(f"round {k + 1}/{rounds} done", file=sys.stderr, flush=True)
    common = sorted(set(base_runs[0]) & set(new_runs[0]))
    lines = ["| timing | base median | new median | new/base | median of round ratios |",
             "|---|---:|---:|---:|---:|"]
    for key in common:
        b = statistics.median(r[key] for r in base_runs)
        n = statistics.median(r[key] for r in new_runs)
        pairs = zip(base_runs, new_runs, strict=True)
        per_round = statistics.median(nr[key] / br[key] for br, nr in pairs)
        lines.append(f"| `{key}` | {b * 1e3:.4g} ms | {n * 1e3:.4g} ms | {n / b:.3f} | "
                     f"{per_round:.3f} |")
    only_base = sorted(set(base_runs[0]) - set(new_runs[0]))
    only_new = sorted(set(new_runs[0]) - set(base_runs[0]))
    lines += ["", f"Only in the base: {', '.join(only_base) or 'none'}.",
              f"Only in the new: {', '.join(only_new) or 'none'}."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    a = parse_dataclass_args(Args, argv, __doc__.splitlines()[0])
    if a.rounds < 1 or a.repeat < 1:
        print("compare_benchmark: --rounds and --repeat must be at least 1", file=sys.stderr)
        return 2
    sha = short(a.base)
    head = short(a.new or "HEAD")
    new_name = head if a.new else f"the working tree at {head}"
    with checked_out([sha, head if a.new else ""]) as trees:
        table = compare(trees[0], trees[1], a.rounds, a.repeat)
    text = (f"# Benchmark: {sha} (base) against {new_name} (new)\n\n"
            f"{a.rounds} rounds of `hsc-verify benchmark --repeat {a.repeat}` per side, "
            "alternating, each in a fresh interpreter with one BLAS thread, in one run of "
            "`validation/compare_benchmark.py`.\n\n" + table + "\n")
    print(text)
    if a.out:
        atomic_write_text(a.out, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
