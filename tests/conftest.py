"""Shared test configuration: hypothesis profiles and common fixtures.

Profiles (select with ``HYPOTHESIS_PROFILE=name``; ``CI=true`` selects ``ci``):

- ``default``: 25 examples, no deadline (run times vary with machine load);
- ``ci``: as default, derandomized, and failing examples printed as a blob;
- ``slow``: 300 examples, for a thorough run (``-m slow`` or by hand).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# One BLAS/OpenMP thread per process: the suite runs on two xdist workers on the machine's
# two cores, and every process a test starts inherits this environment (torch, OpenBLAS,
# OpenMP read it when they load); more threads only oversubscribe the cores. Set before
# numpy or torch is imported here; the pools of a library already loaded are set below.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# Bytecode: with PYTHONDONTWRITEBYTECODE (set in these machines' environment) each xdist
# worker rewrites the asserts of every test module again and every process a test starts
# compiles the package from source again (it is installed editable, so pip wrote no
# bytecode for it; the other packages have theirs from pip). Let Python keep it, in the
# __pycache__ folders git ignores. (Not under a PYTHONPYCACHEPREFIX: Python would then
# ignore the installed packages' bytecode and compile torch, scipy, ... again there.)
if sys.dont_write_bytecode or os.environ.get("PYTHONDONTWRITEBYTECODE"):
    os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
    sys.dont_write_bytecode = False

import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

from hsc_verify.util.blas import set_blas_threads  # noqa: E402

set_blas_threads(1)

_COMMON = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow]}
settings.register_profile("default", max_examples=25, **_COMMON)
settings.register_profile("ci", max_examples=25, derandomize=True, print_blob=True, **_COMMON)
settings.register_profile("slow", max_examples=300, **_COMMON)


def _profile() -> str:
    name = os.environ.get("HYPOTHESIS_PROFILE")
    if name:
        return name
    if os.environ.get("CI", "").lower() in ("true", "1", "yes"):
        return "ci"
    return "default"


settings.load_profile(_profile())

#: Repository root (tests/ is directly below it).
REPO = Path(__file__).resolve().parents[1]
#: The shared specification and reference values, beside the repository.
SHARED = REPO.parent / "shared"


@pytest.fixture(scope="session")
def cfg():
    """The default configuration (models/default.toml), validated."""
    from hsc_verify.config import load_config

    return load_config()


@pytest.fixture(scope="session")
def cli() -> Path:
    """Path of the installed ``hsc-verify`` console script of this interpreter."""
    path = Path(sys.executable).parent / "hsc-verify"
    if not path.exists():
        pytest.skip(f"console script {path} is not installed (pip install -e .)")
    return path


#: The files of the default run whose tests take longest (about 50-120 s of work each on
#: 2 cores), started first: the two workers take a file at a time in collection order
#: (``--dist loadfile``), and one of these last would leave the other worker idle.
HEAVY_FIRST: tuple[str, ...] = (
    "tests/hsc_verify/adapt/test_ddpg.py",
    "tests/validation/test_scripts.py",
    "tests/hsc_verify/faults/test_checkpoints.py",
    "tests/hsc_verify/reports/test_estimation.py",
    "tests/hsc_verify/faults/test_signals.py",
    "tests/hsc_verify/faults/test_outputs.py",
)


def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config,
                                  items: list[pytest.Item]) -> None:
    """Run :data:`HEAVY_FIRST` first (a stable sort: the order within a file is kept)."""
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}

    def key(item: pytest.Item) -> int:
        rel = Path(str(item.fspath)).resolve().relative_to(REPO).as_posix()
        return rank.get(rel, len(rank))

    items.sort(key=key)
