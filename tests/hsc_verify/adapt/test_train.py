"""Tests of :mod:`hsc_verify.adapt.train`: stop signals, the state's writing and its checks.

Oracles: real signals sent to this process (the handlers under test are
the ones installed; nothing is called by hand); the directory listing of
the output (no temporary entry survives an error or a signal); a state saved
by a real tiny training, altered one part at a time, and refused in one line
naming that part, while the unaltered copy resumes.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from hsc_verify.adapt import train as train_mod
from hsc_verify.adapt.action import NonFiniteAction
from hsc_verify.adapt.checkpoint import CheckpointError, load_tensors, save_tensors, sha256_file
from hsc_verify.adapt.train import STATE_DIR, _StopFlag, _swap_in, train
from hsc_verify.config import load_config
from hsc_verify.util.signals import Terminated

#: A training of a few seconds: small networks, early learning, a state every episode.
SETS = ["adapt.learning_starts=20", "adapt.eval_every=2", "adapt.checkpoint_every=1",
        "adapt.batch=16", "adapt.hidden=8", "adapt.layers=1"]

pytestmark = pytest.mark.timeout(120)


def _temporaries(d: Path) -> list[str]:
    """Entries under ``d`` a writer leaves only when it fails: dot names and ``*.tmp``."""
    return sorted(str(p.relative_to(d)) for p in d.rglob("*")
                  if p.name.startswith(".") or p.name.endswith(".tmp"))


class UnhandledSignal(Exception):
    """A stop signal reached the test's own handler: the code under test did not take it."""


def _unhandled(signum: int, frame: object) -> None:
    raise UnhandledSignal(signal.Signals(signum).name)


@pytest.fixture(autouse=True)
def _handlers_restored() -> Iterator[None]:
    """During a test a stop signal nobody else handles fails it (rather than ending or
    interrupting the test run); afterwards the previous handlers are back."""
    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    old = [signal.signal(s, _unhandled) for s in sigs]
    yield
    for s, h in zip(sigs, old, strict=True):
        signal.signal(s, h)


# ------------------------------------------------------------------ signals
@pytest.mark.parametrize(("signum", "exc"), [(signal.SIGINT, KeyboardInterrupt),
                                             (signal.SIGTERM, Terminated),
                                             (signal.SIGHUP, Terminated)])
def test_first_signal_flags_second_interrupts(signum: int, exc: type) -> None:
    with _StopFlag() as flag:
        os.kill(os.getpid(), signum)
        assert flag.stop and flag.signum == signum
        with pytest.raises(exc) as ei:
            os.kill(os.getpid(), signum)
    assert isinstance(ei.value, Terminated) == (signum != signal.SIGINT)
    if signum != signal.SIGINT:
        assert ei.value.signum == signum


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, None),
                                                (signal.SIGTERM, signal.SIGTERM),
                                                (signal.SIGHUP, signal.SIGHUP)])
def test_raise_if_stopped_raises_the_signals_exception(signum: int, status: int | None) -> None:
    with _StopFlag() as flag:
        flag.raise_if_stopped()  # nothing yet
        os.kill(os.getpid(), signum)
    with pytest.raises(KeyboardInterrupt) as ei:
        flag.raise_if_stopped()
    assert getattr(ei.value, "signum", None) == status


def test_sigint_is_handled_when_inherited_as_ignored() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with _StopFlag() as flag:
        os.kill(os.getpid(), signal.SIGINT)
        assert flag.signum == signal.SIGINT
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN  # restored


def test_sighup_inherited_as_ignored_stays_ignored() -> None:
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    with _StopFlag() as flag:
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGHUP)
        assert not flag.stop
        assert signal.getsignal(signal.SIGTERM) == flag._handle


# ------------------------------------------------------------------ training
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
    assert _temporaries(out) == []
    monkeypatch.setattr(train_mod, "_episode", real)
    assert train(tiny_cfg, out, episodes=2, seed=1, quiet=True).resumed_from == 1


def test_a_nan_action_in_training_raises(tiny_cfg, tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """A diverged actor (NaN output) stops the training; it is never clipped to -1."""
    monkeypatch.setattr(train_mod.DDPGAgent, "act", lambda self, obs: float("nan"))
    with pytest.raises(NonFiniteAction, match="a = nan"):
        train(tiny_cfg, tmp_path / "ck", episodes=1, seed=1, quiet=True)


# ------------------------------------------------------------------ writing
def test_an_error_while_saving_leaves_no_temporary_and_the_old_state(
        copy: Path, tiny_cfg, monkeypatch: pytest.MonkeyPatch) -> None:
    before = {p.name: p.read_bytes() for p in (copy / STATE_DIR).iterdir()}

    def interrupted(*args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(train_mod, "write_json", interrupted)  # state.json, the last file
    with pytest.raises(KeyboardInterrupt):
        train(tiny_cfg, copy, episodes=4, seed=1, quiet=True)
    assert _temporaries(copy) == []
    assert {p.name: p.read_bytes() for p in (copy / STATE_DIR).iterdir()} == before


def test_swap_in_puts_the_previous_state_back_when_the_rename_fails(tmp_path: Path) -> None:
    cur, old = tmp_path / STATE_DIR, tmp_path / f".{STATE_DIR}.old"
    cur.mkdir()
    (cur / "state.json").write_text("previous")
    with pytest.raises(FileNotFoundError):
        _swap_in(tmp_path / ".missing.tmp", cur, old)
    assert (cur / "state.json").read_text() == "previous" and not old.exists()


def test_stale_temporary_states_are_removed_on_the_next_save(copy: Path, tiny_cfg) -> None:
    stale = [copy / f".{STATE_DIR}.123.abcd.tmp", copy / f".{STATE_DIR}.new"]
    for d in stale:
        d.mkdir()
        (d / "state.json").write_text("{}")
    train(tiny_cfg, copy, episodes=3, seed=1, quiet=True)
    assert _temporaries(copy) == []


def test_the_state_directory_has_the_umask_permissions(trained: Path) -> None:
    mask = os.umask(0o022)
    os.umask(mask)
    assert (trained / STATE_DIR).stat().st_mode & 0o777 == 0o777 & ~mask


# ------------------------------------------------------------------ checks
def _edit_state(d: Path, **changes: object) -> None:
    p = d / STATE_DIR / "state.json"
    st = json.loads(p.read_text())
    st.update(changes)
    p.write_text(json.dumps(st))


def _rehash(d: Path, name: str, key: str) -> None:
    """Recompute a state file's SHA-256 in state.json, as an attacker would."""
    _edit_state(d, **{key: sha256_file(d / STATE_DIR / name)})


def test_the_unaltered_copy_resumes(copy: Path, tiny_cfg) -> None:
    assert train(tiny_cfg, copy, episodes=3, seed=1, quiet=True).resumed_from == 2


@pytest.mark.parametrize(("changes", "match"), [
    ({"episode": -1}, r"episode = -1 is not an integer within \[0, 3\]"),
    ({"episode": 2.5}, "episode = 2.5"),
    ({"agent_rng": {"bit_generator": "MT19937"}}, "agent_rng is not a numpy PCG64"),
    ({"env_rng": "seed"}, "env_rng is not a numpy PCG64"),
    ({"ou": {"x": None}}, "ou.x = None"),
    ({"elapsed_s": -5.0}, "elapsed_s = -5.0"),
    ({"log": {"episode": {}}}, "log.episode.return has no entries"),
    ({"settings": "x"}, "malformed settings"),
])
def test_a_malformed_state_json_is_refused(copy: Path, tiny_cfg, changes: dict,
                                           match: str) -> None:
    _edit_state(copy, **changes)
    with pytest.raises(CheckpointError, match=match) as ei:
        train(tiny_cfg, copy, episodes=3, seed=1, quiet=True)
    assert "state.json" in str(ei.value) and "\n" not in str(ei.value)


def test_nan_networks_with_a_matching_hash_are_refused(copy: Path, tiny_cfg) -> None:
    p = copy / STATE_DIR / "networks.safetensors"
    t = load_tensors(p)
    t["critic.net.0.weight"][0, 0] = float("nan")
    save_tensors(t, p)
    _rehash(copy, "networks.safetensors", "networks_sha256")
    with pytest.raises(CheckpointError, match=r"'critic\.net\.0\.weight' holds 1 non-finite"):
        train(tiny_cfg, copy, episodes=3, seed=1, quiet=True)


def test_networks_of_other_shapes_are_refused_from_the_header(copy: Path, tiny_cfg) -> None:
    p = copy / STATE_DIR / "networks.safetensors"
    t = load_tensors(p)
    t["actor_target.net.0.weight"] = torch.zeros(9, t["actor_target.net.0.weight"].shape[1])
    save_tensors(t, p)
    _rehash(copy, "networks.safetensors", "networks_sha256")
    with pytest.raises(CheckpointError, match=r"'actor_target.net.0.weight' is F32 \[9, 21\], "
                                              r"not F32 \[8, 21\] as in the configured networks"):
        train(tiny_cfg, copy, episodes=3, seed=1, quiet=True)


def test_a_replay_buffer_that_does_not_fit_the_networks_is_refused(copy: Path,
                                                                    tiny_cfg) -> None:
    p = copy / STATE_DIR / "replay.npz"
    with np.load(p) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["next_obs"] = arrays["next_obs"][:, :5]
    np.savez(p, **arrays)
    _rehash(copy, "replay.npz", "replay_sha256")
    with pytest.raises(CheckpointError, match=r"next_obs is float32 \[\d+, 5\] where the "
                                              r"networks need float32 \[\d+, 21\]"):
        train(tiny_cfg, copy, episodes=3, seed=1, quiet=True)
