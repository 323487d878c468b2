"""Tests of :mod:`hsc_verify.adapt.train_state`: the state's writing and its checks.

Oracles: the directory listing of the output (no temporary entry survives an
error or a signal); a state saved by a real tiny training, altered one part
at a time, and refused in one line naming that part, while the unaltered
copy resumes.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from hsc_verify.adapt import train_state
from hsc_verify.adapt.checkpoint import CheckpointError, load_tensors, save_tensors, sha256_file
from hsc_verify.adapt.train import train
from hsc_verify.adapt.train_state import STATE_DIR, _swap_in
from tests.hsc_verify.adapt.conftest import temporaries

pytestmark = [pytest.mark.timeout(120), pytest.mark.usefixtures("handlers_restored")]


# ------------------------------------------------------------------ writing
def test_an_error_while_saving_leaves_no_temporary_and_the_old_state(
        copy: Path, tiny_cfg, monkeypatch: pytest.MonkeyPatch) -> None:
    before = {p.name: p.read_bytes() for p in (copy / STATE_DIR).iterdir()}

    def interrupted(*args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(train_state, "write_json", interrupted)  # state.json, the last file
    with pytest.raises(KeyboardInterrupt):
        train(tiny_cfg, copy, episodes=4, seed=1, quiet=True)
    assert temporaries(copy) == []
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
    assert temporaries(copy) == []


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
