"""Fixtures of the training tests: a tiny configuration and training, signal handlers."""

from __future__ import annotations

import shutil
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from hsc_verify.adapt.train import train
from hsc_verify.config import load_config

#: A training of a few seconds: small networks, early learning, a state every episode.
SETS = ["adapt.learning_starts=20", "adapt.eval_every=2", "adapt.checkpoint_every=1",
        "adapt.batch=16", "adapt.hidden=8", "adapt.layers=1"]


def temporaries(d: Path) -> list[str]:
    """Entries under ``d`` a writer leaves only when it fails: dot names and ``*.tmp``."""
    return sorted(str(p.relative_to(d)) for p in d.rglob("*")
                  if p.name.startswith(".") or p.name.endswith(".tmp"))


class UnhandledSignal(Exception):
    """A stop signal reached the test's own handler: the code under test did not take it."""


def _unhandled(signum: int, frame: object) -> None:
    raise UnhandledSignal(signal.Signals(signum).name)


@pytest.fixture
def handlers_restored() -> Iterator[None]:
    """During a test a stop signal nobody else handles fails it (rather than ending or
    interrupting the test run); afterwards the previous handlers are back."""
    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    old = [signal.signal(s, _unhandled) for s in sigs]
    yield
    for s, h in zip(sigs, old, strict=True):
        signal.signal(s, h)



@pytest.fixture(scope="module")
def tiny_cfg():
    return load_config(sets=SETS)


@pytest.fixture(scope="module")
def trained(tiny_cfg, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-episode training's output directory (copy it before altering it)."""
    out = tmp_path_factory.mktemp("trained") / "ck"
    train(tiny_cfg, out, episodes=2, seed=1, quiet=True)
    return out


@pytest.fixture
def copy(trained: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(trained, tmp_path / "ck"))
