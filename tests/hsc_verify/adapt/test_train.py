"""Tests of :mod:`hsc_verify.adapt.train`: a training stopped by a signal, a diverged one.

Oracles: a real signal sent to this process during a real tiny training (the
handlers under test are the ones installed); the directory listing of the
output (no temporary entry survives a signal); the saved state's episode.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest

from hsc_verify.adapt import train as train_mod
from hsc_verify.adapt.action import NonFiniteAction
from hsc_verify.adapt.train import STATE_DIR, train
from hsc_verify.util.signals import Terminated
from tests.hsc_verify.adapt.conftest import temporaries

pytestmark = [pytest.mark.timeout(120), pytest.mark.usefixtures("handlers_restored")]


# ------------------------------------------------------------------ training
def test_sigterm_finishes_the_episode_saves_and_raises(tiny_cfg, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """SIGTERM during episode 1 of 50: episode 1 is finished and saved, then Terminated."""
    real = train_mod._episode

    def episode_then_sigterm(*args, **kw):
        out = real(*args, **kw)
        os.kill(os.getpid(), signal.SIGTERM)
        return out

    monkeypatch.setattr(train_mod, "_episode", episode_then_sigterm)
    out = tmp_path / "ck"
    with pytest.raises(Terminated) as ei:
        train(tiny_cfg, out, episodes=50, seed=1, quiet=True)
    assert ei.value.signum == signal.SIGTERM
    st = json.loads((out / STATE_DIR / "state.json").read_text())
    assert st["episode"] == 1 == json.loads((out / "policy.json").read_text())["episodes_done"]
    assert temporaries(out) == []
    monkeypatch.setattr(train_mod, "_episode", real)
    assert train(tiny_cfg, out, episodes=2, seed=1, quiet=True).resumed_from == 1


def test_a_nan_action_in_training_raises(tiny_cfg, tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """A diverged actor (NaN output) stops the training; it is never clipped to -1."""
    monkeypatch.setattr(train_mod.DDPGAgent, "act", lambda self, obs: float("nan"))
    with pytest.raises(NonFiniteAction, match="a = nan"):
        train(tiny_cfg, tmp_path / "ck", episodes=1, seed=1, quiet=True)
