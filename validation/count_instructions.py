"""Instructions per closed-loop run, of an earlier commit against another, by callgrind.

Wall-clock timings on these VMs drift by tens of percent between minutes and
with the other core's load; an instruction count does not (valgrind's
callgrind counts the instructions executed, the same for the same binary and
inputs whatever else runs). For each workload this script runs the package of
each commit (a temporary git worktree, through ``PYTHONPATH``, in this
environment) under ``valgrind --tool=callgrind`` twice: once with one run of
the workload and once with ``1 + repeat``, after the same imports and set-up;
the difference over ``repeat`` is the instructions of one run, imports and
the first (cold) run excluded. It prints them and their ratio new/base.

Workloads (the default case of ``hsc-verify benchmark``: neutral, w_HR = 0.2,
w_AR0 = 0.8, exact solver, linear plant, 450 updates): ``exact`` (uncertified),
``certified``, ``infer`` (the infer policy, uncertified).

Usage: ``python validation/count_instructions.py --base COMMIT [--new COMMIT]
[--repeat 5] [--workloads exact,certified,infer] [--out FILE]``
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from worktrees import checked_out, short

from hsc_verify.util.atomic import atomic_write_text
from hsc_verify.util.scriptargs import parse_dataclass_args

REPO = Path(__file__).resolve().parents[1]

#: The program each count runs: imports, the set-up, one cold run, then n more.
PROGRAM = """
import sys
from hsc_verify.config import load_config
from hsc_verify.sim import Setup, run
from hsc_verify.solvers.exact import ExactSolver
workload, n = sys.argv[1], int(sys.argv[2])
cfg = load_config()
setup = Setup.build(cfg, "neutral")
solver = ExactSolver()
def one():
    if workload == "infer":
        from hsc_verify.adapt.policies import make_policy
        policy = make_policy("infer", cfg)
    else:
        policy = None
    run(setup, 0.2, 0.8, solver, "linear", certify=workload == "certified", policy=policy)
for _ in range(n):
    one()
"""
WORKLOADS = ("exact", "certified", "infer")


@dataclass(frozen=True)
class Args:
    base: str = "HEAD"
    """the commit to compare against"""
    new: str = ""
    """the commit measured against it (default: the working tree)"""
    repeat: int = 5
    """runs counted beyond the first (the difference of two counts over this)"""
    workloads: str = ",".join(WORKLOADS)
    """comma-separated workloads"""
    out: str = ""
    """where the Markdown table is written (printed always)"""


def _count(root: Path, workload: str, n: int) -> int:
    """Instructions of the whole program with ``n`` runs of the workload."""
    env = dict(os.environ, PYTHONPATH=str(root), OPENBLAS_NUM_THREADS="1",
               OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as tmp:
        prog = Path(tmp) / "count.py"
        prog.write_text(PROGRAM)
        r = subprocess.run(["valgrind", "--tool=callgrind",
                            f"--callgrind-out-file={tmp}/cg.out", sys.executable, str(prog),
                            workload, str(n)], cwd=root, env=env, capture_output=True,
                           text=True, check=True)
    m = re.search(r"Collected : (\d+)", r.stderr)
    if m is None:
        raise RuntimeError(f"callgrind printed no count:\n{r.stderr[-2000:]}")
    return int(m.group(1))


def per_run(root: Path, workload: str, repeat: int) -> float:
    """Instructions of one warm run of the workload."""
    return (_count(root, workload, 1 + repeat) - _count(root, workload, 1)) / repeat


def main(argv: list[str] | None = None) -> int:
    a = parse_dataclass_args(Args, argv, __doc__.splitlines()[0])
    loads = [w.strip() for w in a.workloads.split(",") if w.strip()]
    bad = [w for w in loads if w not in WORKLOADS]
    if bad or a.repeat < 1:
        print(f"count_instructions: workloads among {', '.join(WORKLOADS)}, --repeat >= 1",
              file=sys.stderr)
        return 2

    base, new = short(a.base), (short(a.new) if a.new else "")
    rows = ["| workload | base, instructions per run | new | new/base |", "|---|---:|---:|---:|"]
    with checked_out([base, new]) as trees:
        for w in loads:
            b, n = (per_run(t, w, a.repeat) for t in trees)
            rows.append(f"| {w} | {b:.4g} | {n:.4g} | {n / b:.3f} |")
            print(rows[-1], file=sys.stderr, flush=True)
    text = (f"# Instructions per run: {base} (base) against {new or 'the working tree'} "
            "(new)\n\n"
            f"valgrind --tool=callgrind, the difference of {1 + a.repeat} runs and 1 run over "
            f"{a.repeat} (imports, set-up and the cold run excluded), one BLAS thread.\n\n"
            + "\n".join(rows) + "\n")
    print(text)
    if a.out:
        atomic_write_text(a.out, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
