"""DDPG checkpoints, ``train`` and ``evaluate`` through the real command line (issue 19).

A tiny checkpoint is trained once (``hsc-verify train``, small networks, a
state every episode) and copies of it are poisoned the way the issue did:

- a sidecar declaring ``hidden = 1e9`` (an 84 GB actor), or shapes that are
  not the weights file's: refused in one line before anything is built;
- NaN weights with the sidecar's SHA-256 recomputed: refused by ``evaluate``
  in one line naming the tensor; finite weights whose output overflows to
  NaN: the run stops (exit 3), never clipped;
- a resume state (``train_state/state.json``) with a negative episode:
  refused in one line, the state left as it was.

``train`` stopped by SIGTERM (or SIGINT inherited as ignored) finishes the
episode, saves, exits 143 (130) with its line, leaves no temporary file and
resumes; ``evaluate`` stopped while writing leaves no temporary file. The
summary line survives an ASCII stdout; a read-only torch cache changes
nothing.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

from hsc_verify.adapt.checkpoint import FORMAT, load_tensors, save_tensors, sha256_file
from hsc_verify.adapt.ddpg import Actor, DDPGSettings, save_policy
from hsc_verify.adapt.env import FEATURES, EpisodeDistribution, ObservationScaling
from hsc_verify.adapt.train import train
from hsc_verify.config import load_config
from tests.hsc_verify.faults.conftest import CLI, Outcome, hsc, refused
from tests.processes import spawned, tmpfs

pytestmark = pytest.mark.timeout(120)

#: ``--set`` values of a training of a few seconds: 8 units, 1 layer, a state every episode.
SETS = ("adapt.learning_starts=20", "adapt.eval_every=2", "adapt.checkpoint_every=1",
        "adapt.batch=16", "adapt.hidden=8", "adapt.layers=1")
TINY = tuple(a for s in SETS for a in ("--set", s))
#: The seed of every training here.
SEED = "1"
#: Longest a stopped command may take to end, and to reach its first checkpoint, s.
STOP_S, START_S = 30.0, 60.0


@dataclass(frozen=True)
class Trained:
    """The module's training: its directory and what the command did."""

    out: Path
    outcome: Outcome


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Trained:
    """2 episodes through the CLI, its stdout ASCII (PYTHONIOENCODING=ascii, issue 19)."""
    out = tmp_path_factory.mktemp("trained") / "ck"
    o = hsc("train", "--out", out, "--episodes", "2", "--seed", SEED, "--quiet", *TINY,
            timeout=120, env={"PYTHONIOENCODING": "ascii"})
    assert o.status == 0, o.lines
    return Trained(out, o)


@pytest.fixture
def ck(trained: Trained, tmp_path: Path) -> Path:
    """A copy of the trained directory, to alter."""
    return Path(shutil.copytree(trained.out, tmp_path / "ck"))


def _temporaries(d: Path) -> list[str]:
    """Entries a writer leaves only when cut short: dot names and ``*.tmp``."""
    return sorted(str(p.relative_to(d)) for p in d.rglob("*")
                  if p.name.startswith(".") or p.name.endswith(".tmp"))


def _sidecar(ck: Path, **arch: object) -> None:
    side = json.loads((ck / "policy.json").read_text())
    side["architecture"].update(arch)
    (ck / "policy.json").write_text(json.dumps(side))


def _nan_weights(ck: Path, name: str) -> None:
    """NaN in one weight tensor, the sidecar's SHA-256 recomputed as checkpoint.py does."""
    w = ck / "actor.safetensors"
    t = load_tensors(w)
    t[name][:] = float("nan")
    save_tensors(t, w, metadata={"format": FORMAT})
    side = json.loads((ck / "policy.json").read_text())
    side["sha256"] = sha256_file(w)  # the hash of the weights file's bytes
    (ck / "policy.json").write_text(json.dumps(side))


# --------------------------------------------------------------- output text
def test_train_summary_survives_an_ascii_stdout(trained: Trained) -> None:
    o = trained.outcome
    assert o.stdout.isascii() and o.stdout.startswith("trained 2 episodes"), o.stdout
    assert "clairvoyant's: geometric mean" in o.stdout and o.lines == []


@pytest.mark.slow  # 8 s: two more training runs
def test_read_only_caches_and_a_c_locale_change_nothing(ck: Path, tmp_path: Path) -> None:
    """XDG_CACHE_HOME, XDG_CONFIG_HOME and TORCH_HOME on a read-only mount (matplotlib
    would warn in two lines: the command gives it a private temporary directory) and a C
    locale without UTF-8 mode (stdout ASCII with errors ``surrogateescape``, which fails
    on ``∫``): the training resumes as usual, its summary in ASCII stand-ins."""
    env = {"XDG_CACHE_HOME": "RO", "XDG_CONFIG_HOME": "RO", "TORCH_HOME": "RO/torch",
           "LC_ALL": "C", "LANG": "C", "PYTHONUTF8": "0", "PYTHONIOENCODING": "",
           "MPLCONFIGDIR": ""}
    with tmpfs(tmp_path / "ro", "ro", "size=64k") as ro:
        o = hsc("train", "--out", ck, "--episodes", "3", "--seed", SEED, "--quiet", *TINY,
                timeout=120, env={k: v.replace("RO", str(ro)) for k, v in env.items()})
    assert o.status == 0 and o.lines == [], o.lines
    assert o.stdout.startswith("trained 3 episodes (resumed at episode 2")
    assert "int|tau_T| / clairvoyant's" in o.stdout, o.stdout


# ------------------------------------------------------------------ sidecars
def test_huge_hidden_in_the_sidecar_is_refused_at_once(ck: Path) -> None:
    _sidecar(ck, hidden=10**9)
    o = hsc("simulate", "--policy", "ddpg", "--checkpoint", ck, "--json")
    refused(o, "policy.json", "architecture.hidden = 1000000000", "[1, 4096]")
    assert o.stdout == "" and o.seconds < STOP_S


def test_sidecar_shapes_are_checked_against_the_weights_header(ck: Path) -> None:
    _sidecar(ck, hidden=16)
    o = hsc("simulate", "--policy", "ddpg", "--checkpoint", ck, "--json")
    refused(o, "actor.safetensors", "'net.0.bias' is F32 [8], not F32 [16]",
            "the sidecar's architecture")


# ------------------------------------------------------------------ NaN
def test_nan_weights_with_a_valid_hash_are_refused_by_evaluate(ck: Path,
                                                               tmp_path: Path) -> None:
    """The issue's case: evaluate ran the NaN actor as a policy (its action clipped to -1)."""
    _nan_weights(ck, "net.0.weight")
    ev = tmp_path / "ev"
    o = hsc("evaluate", "--checkpoint", ck, "--out", ev, "--seeds", "0", "--humans", "0.2",
            "--modes", "neutral", "--no-paper", "--quiet")
    refused(o, "actor.safetensors", "tensor 'net.0.weight' holds 168 non-finite values")
    assert not (ev / "evaluation.json").exists()


def _overflowing(out: Path) -> Path:
    """A checkpoint of finite weights whose actor outputs NaN: 7 layers of 3e38 overflow
    even in float64 (about 1e311), and the mirror-equivariant output is inf - inf."""
    cfg = load_config()
    actor = Actor(len(FEATURES), 8, 7, "tanh", equivariant=True)
    with torch.no_grad():
        for i, lin in enumerate(m for m in actor.net if isinstance(m, torch.nn.Linear)):
            lin.bias.fill_(3e38)
            lin.weight.fill_(0.0 if i == 0 else 3e38)
    return save_policy(out, actor, ObservationScaling.from_config(cfg),
                       DDPGSettings.from_config(cfg), EpisodeDistribution(), 0, cfg)


def test_a_nan_action_stops_the_run_instead_of_being_clipped(tmp_path: Path) -> None:
    o = hsc("simulate", "--policy", "ddpg", "--checkpoint", _overflowing(tmp_path / "ov"),
            "--json")
    refused(o, "the DDPG actor failed", "a = nan at decision k = 200", "never clipped",
            status=3)
    assert o.stdout == ""


# ------------------------------------------------------------- resume state
def test_negative_episode_in_the_resume_state_is_refused(ck: Path) -> None:
    state = ck / "train_state" / "state.json"
    st = json.loads(state.read_text())
    st["episode"] = -1
    state.write_text(json.dumps(st))
    before = state.read_bytes()
    o = hsc("train", "--out", ck, "--episodes", "3", "--seed", SEED, "--quiet", *TINY)
    refused(o, "train_state/state.json", "episode = -1 is not an integer within [0, 3]")
    assert state.read_bytes() == before and _temporaries(ck) == []


# ------------------------------------------------------------------ signals
def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_training(out: Path, signum: int,
                   preexec: Callable[[], None] | None = None) -> tuple[int, list[str]]:
    """Start a 500-episode training, send ``signum`` once its first state is saved:
    (exit status, stderr lines)."""
    if not CLI.exists():
        pytest.skip(f"console script {CLI} is not installed (pip install -e .)")
    state = out / "train_state" / "state.json"
    with spawned([CLI, "train", "--out", out, "--episodes", "500", "--seed", SEED, "--quiet",
                  *TINY], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                 preexec_fn=preexec) as proc:
        deadline = time.monotonic() + START_S
        while not state.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None and state.exists(), proc.communicate(timeout=STOP_S)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=STOP_S)
    return proc.returncode, err.splitlines()


def _saved(out: Path) -> int:
    """The episodes the stopped training saved: its checkpoint and state agree, and no
    temporary file is left."""
    done = json.loads((out / "train_state" / "state.json").read_text())["episode"]
    assert 1 <= done < 500
    assert json.loads((out / "policy.json").read_text())["episodes_done"] == done
    assert _temporaries(out) == []
    return done


def test_sigterm_saves_the_checkpoint_and_exits_143(tmp_path: Path) -> None:
    out = tmp_path / "ck"
    status, lines = _stop_training(out, signal.SIGTERM)
    assert (status, lines) == (143, ["hsc-verify: stopped by SIGTERM"])
    done = _saved(out)
    resumed = train(load_config(sets=list(SETS)), out, episodes=done + 1, seed=int(SEED),
                    quiet=True)
    assert resumed.resumed_from == done and resumed.episodes_done == done + 1


def test_sigint_inherited_as_ignored_still_saves(tmp_path: Path) -> None:
    out = tmp_path / "ck"
    status, lines = _stop_training(out, signal.SIGINT, preexec=_ignore_sigint)
    assert (status, lines) == (130, ["hsc-verify: interrupted"])
    _saved(out)


def test_evaluate_stopped_while_writing_leaves_no_temporary(trained: Trained,
                                                           tmp_path: Path) -> None:
    """SIGTERM as soon as the first entry (a temporary file) appears in --out."""
    if not CLI.exists():
        pytest.skip(f"console script {CLI} is not installed (pip install -e .)")
    ev = tmp_path / "ev"
    with spawned([CLI, "evaluate", "--checkpoint", trained.out, "--out", ev, "--seeds", "0",
                  "--humans", "0.2", "--modes", "neutral", "--no-paper", "--quiet"],
                 stdout=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        deadline = time.monotonic() + START_S
        while proc.poll() is None and time.monotonic() < deadline and not (
                ev.is_dir() and any(ev.iterdir())):
            time.sleep(0.01)
        assert proc.poll() is None, proc.communicate(timeout=STOP_S)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=STOP_S)
    assert (proc.returncode, err.splitlines()) == (143, ["hsc-verify: stopped by SIGTERM"]), err
    assert _temporaries(ev) == []
