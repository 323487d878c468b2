"""Tests of :mod:`hsc_verify.adapt.resume`: the checks of a resumable training state.

Oracles: numpy's own PCG64 states (a well-formed one restores the exact
stream of draws); the ``.npy`` header format as numpy writes it
(:func:`numpy.savez` of a real replay buffer); the per-episode log the
training loop starts from (:func:`hsc_verify.adapt.training_log.new_log`); the
optimizer groups of a real agent.
"""

from __future__ import annotations

import copy
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest

from hsc_verify.adapt.checkpoint import CheckpointError
from hsc_verify.adapt.ddpg import DDPGAgent, DDPGSettings, ReplayBuffer
from hsc_verify.adapt.resume import (
    LOG_VALUES,
    check_episode,
    check_log,
    check_number,
    check_opt_groups,
    check_replay,
    check_replay_specs,
    check_rng_state,
    generator_from,
    npz_specs,
)
from hsc_verify.adapt.training_log import new_log

P = "state.json"


# ------------------------------------------------------------------ episode
@pytest.mark.parametrize("ep", [0, 3, 5])
def test_episode_within_the_configured_range(ep: int) -> None:
    assert check_episode(P, ep, 5) == ep


@pytest.mark.parametrize("bad", [-1, -3, 6, 2.0, True, "3", None])
def test_episode_outside_or_not_an_integer_is_refused(bad: object) -> None:
    with pytest.raises(CheckpointError, match=r"episode = .* not an integer within \[0, 5\]"):
        check_episode(P, bad, 5)


def test_episode_beyond_the_target_says_how_to_continue() -> None:
    with pytest.raises(CheckpointError, match="give --episodes >= 9"):
        check_episode(P, 9, 5)


# ----------------------------------------------------------------------- rng
def _state(seed: int = 3) -> dict:
    return copy.deepcopy(np.random.default_rng(seed).bit_generator.state)


def test_a_real_state_passes_and_restores_the_same_draws() -> None:
    g = np.random.default_rng(11)
    g.standard_normal(5)
    st = copy.deepcopy(g.bit_generator.state)
    check_rng_state(P, "agent_rng", st)
    np.testing.assert_array_equal(generator_from(st).standard_normal(7), g.standard_normal(7))


def _mutations() -> list:
    def put(path: tuple, value: object):
        def f(st: dict) -> dict:
            d = st
            for k in path[:-1]:
                d = d[k]
            d[path[-1]] = value
            return st
        return f

    return [
        pytest.param(lambda st: None, "not an object", id="null"),
        pytest.param(lambda st: [st], "not an object", id="list"),
        pytest.param(put(("bit_generator",), "MT19937"), "'MT19937' is not 'PCG64'", id="kind"),
        pytest.param(put(("extra",), 1), "keys", id="extra-key"),
        pytest.param(put(("state",), {"state": 1}), "not {state, inc}", id="inner-keys"),
        pytest.param(put(("state", "inc"), "7"), "integers in", id="inc-str"),
        pytest.param(put(("state", "state"), -1), "integers in", id="negative"),
        pytest.param(put(("state", "state"), 2**128), "integers in", id="too-big"),
        pytest.param(put(("state", "inc"), 2), "inc must be odd", id="even-inc"),
        pytest.param(put(("has_uint32",), 2), "has_uint32", id="has_uint32"),
        pytest.param(put(("has_uint32",), True), "has_uint32", id="has_uint32-bool"),
        pytest.param(put(("uinteger",), 2**32), "uinteger", id="uinteger"),
    ]


@pytest.mark.parametrize(("mutate", "match"), _mutations())
def test_malformed_rng_state_is_refused(mutate, match: str) -> None:
    with pytest.raises(CheckpointError, match=match) as ei:
        check_rng_state(P, "env_rng", mutate(_state()))
    assert "env_rng is not a numpy PCG64 bit-generator state" in str(ei.value)


# ------------------------------------------------------------------- numbers
@pytest.mark.parametrize("bad", [math.nan, math.inf, "1", None, True, -1.0])
def test_check_number_refuses_non_finite_or_below(bad: object) -> None:
    with pytest.raises(CheckpointError, match="elapsed_s"):
        check_number(P, "elapsed_s", bad, lo=0.0)


def test_check_number_passes_finite_numbers() -> None:
    assert check_number(P, "ou.x", -0.5) == -0.5
    assert check_number(P, "elapsed_s", 0, lo=0.0) == 0.0


# ----------------------------------------------------------------------- log
def _log(n: int) -> dict:
    log = new_log()
    row = {"return": -1.5, "mode": "neutral", "w_hr": 0.2, "w_ar0": 0.8, "collision": False,
           "final_w_AR": 0.3, "critic_loss": None, "actor_loss": 0.1, "wall_s": 0.2}
    for _ in range(n):
        for k, v in row.items():
            log["episode"][k].append(v)
    log["eval"].append({"episode": n, "mean_return": -2.0, "collisions": 0})
    log["agree_reference"] = {"mean_return": -1.0}
    return log


def test_log_values_cover_the_training_log() -> None:
    assert set(LOG_VALUES) == set(new_log()["episode"])


def test_a_consistent_log_passes() -> None:
    check_log(P, _log(3), 3)
    check_log(P, new_log(), 0)


@pytest.mark.parametrize(("edit", "match"), [
    (lambda log: log["episode"]["return"].pop(), r"log.episode.return has 2 entries for 3"),
    (lambda log: log["episode"].pop("mode"), "log.episode.mode has no entries"),
    (lambda log: log["episode"]["collision"].__setitem__(0, 1), "not true or false"),
    (lambda log: log["episode"]["return"].__setitem__(1, "x"), "not a number"),
    (lambda log: log["eval"].append({"mean_return": "x", "collisions": 0}), "log.eval"),
    (lambda log: log.__setitem__("sessions", {}), "log.sessions"),
    (lambda log: log.__setitem__("agree_reference", []), "agree_reference"),
    (lambda log: log.__setitem__("episode", []), "per-episode log"),
])
def test_an_inconsistent_log_is_refused(edit, match: str) -> None:
    log = _log(3)
    edit(log)
    with pytest.raises(CheckpointError, match=match):
        check_log(P, log, 3)


# ---------------------------------------------------------------- optimizers
@pytest.fixture(scope="module")
def agent() -> DDPGAgent:
    return DDPGAgent(6, DDPGSettings(hidden=4, layers=1, equivariant=False))


def test_the_agents_own_groups_pass(agent: DDPGAgent) -> None:
    check_opt_groups(P, agent.opt_groups(), agent.opt_groups())


@pytest.mark.parametrize(("edit", "match"), [
    (lambda g: g["actor_opt"][0].__setitem__("lr", 5.0), "actor_opt: lr = 5.0"),
    (lambda g: g["critic_opt"][0].__setitem__("params", [0, 1]), "critic_opt: params"),
    (lambda g: g["actor_opt"][0].pop("betas"), "actor_opt: betas = None"),
    (lambda g: g["actor_opt"].append({}), "must be 1 group"),
    (lambda g: g.pop("critic_opt"), "must hold exactly"),
])
def test_other_groups_are_refused(agent: DDPGAgent, edit, match: str) -> None:
    g = agent.opt_groups()
    edit(g)
    with pytest.raises(CheckpointError, match=match):
        check_opt_groups(P, g, agent.opt_groups())


# -------------------------------------------------------------------- replay
def _buffer(n: int, capacity: int = 10, obs_dim: int = 3) -> ReplayBuffer:
    b = ReplayBuffer(capacity, obs_dim)
    for i in range(n):
        b.add(np.full(obs_dim, i, np.float32), 0.1, -1.0, np.full(obs_dim, i + 1, np.float32),
              i % 2 == 0)
    return b


def _npz(tmp_path: Path, arrays: dict) -> Path:
    p = tmp_path / "replay.npz"
    np.savez(p, **arrays)
    return p


@pytest.mark.parametrize("n", [0, 4, 10, 13])
def test_npz_specs_read_from_the_headers(tmp_path: Path, n: int) -> None:
    b = _buffer(n)
    specs = npz_specs(_npz(tmp_path, b.arrays()))
    assert specs["obs"] == ("float32", (min(n, 10), 3))
    assert specs["ptr"][1] == () and np.issubdtype(np.dtype(specs["ptr"][0]), np.integer)
    assert check_replay_specs("r", specs, 3, 10) == min(n, 10)
    check_replay("r", b.arrays(), 10)


def test_npz_specs_refuse_what_is_not_an_npz(tmp_path: Path) -> None:
    p = tmp_path / "x.npz"
    p.write_bytes(b"not a zip")
    with pytest.raises(CheckpointError, match="not a valid replay file"):
        npz_specs(p)
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("obs.txt", "hello")
    with pytest.raises(CheckpointError, match=r"not a \.npy array"):
        npz_specs(p)
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("obs.npy", "hello")
    with pytest.raises(CheckpointError, match="not a valid replay file"):
        npz_specs(p)


@pytest.mark.parametrize(("edit", "match"), [
    (lambda a: a.__setitem__("obs", a["obs"][:, :2]), r"obs has the shape \[4, 2\]|obs is"),
    (lambda a: a.__setitem__("next_obs", a["next_obs"][:, :2]), "next_obs is float32 \\[4, 2\\]"),
    (lambda a: a.__setitem__("act", a["act"].astype(np.float64)), "act is float64"),
    (lambda a: a.__setitem__("rew", a["rew"][:3]), r"rew is float32 \[3, 1\]"),
    (lambda a: a.__setitem__("size", np.array(4.0)), "size is float64"),
    (lambda a: a.pop("done"), "holds the arrays"),
    (lambda a: a.__setitem__("extra", np.zeros(1)), "holds the arrays"),
])
def test_replay_shapes_that_do_not_fit_are_refused(tmp_path: Path, edit, match: str) -> None:
    a = _buffer(4).arrays()
    edit(a)
    with pytest.raises(CheckpointError, match=match):
        check_replay_specs("r", npz_specs(_npz(tmp_path, a)), 3, 10)


def test_more_transitions_than_the_capacity_are_refused(tmp_path: Path) -> None:
    a = _buffer(10, capacity=10).arrays()
    with pytest.raises(CheckpointError, match=r"n <= 6 \(adapt.buffer\)"):
        check_replay_specs("r", npz_specs(_npz(tmp_path, a)), 3, 6)


@pytest.mark.parametrize(("edit", "match"), [
    (lambda a: a.__setitem__("capacity", np.array(11)), "capacity = 11 where adapt.buffer"),
    (lambda a: a.__setitem__("size", np.array(3)), "size = 3 for 4"),
    (lambda a: a.__setitem__("ptr", np.array(2)), "ptr = 2 does not fit"),
    (lambda a: a.__setitem__("ptr", np.array(-1)), "ptr = -1"),
    (lambda a: a["rew"].__setitem__((1, 0), np.nan), "rew holds NaN"),
    (lambda a: a["obs"].__setitem__((0, 0), np.inf), "obs holds NaN or infinity"),
    (lambda a: a["done"].__setitem__((0, 0), 0.5), "done holds values other"),
])
def test_inconsistent_replay_values_are_refused(edit, match: str) -> None:
    a = {k: np.array(v, copy=True) for k, v in _buffer(4).arrays().items()}
    edit(a)
    with pytest.raises(CheckpointError, match=match):
        check_replay("r", a, 10)


def test_a_full_buffer_may_point_anywhere() -> None:
    b = _buffer(13)  # full, ptr = 3
    assert b.ptr == 3 and len(b) == 10
    check_replay("r", b.arrays(), 10)
