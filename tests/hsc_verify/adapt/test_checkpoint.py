"""Tests of :mod:`hsc_verify.adapt.checkpoint`: bounds, headers, shapes, finite tensors.

Oracles: the safetensors format as documented (8-byte little-endian header
length, JSON header with dtype, shape and data offsets, raw data) written
here by hand; the configuration's own bounds of ``adapt.hidden`` and
``adapt.layers``; :func:`~hsc_verify.adapt.ddpg.load_actor` with the network
constructor and the tensor loader replaced by traps, which shows that a
refused checkpoint never reaches them.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pytest
import torch

from hsc_verify.adapt import ddpg
from hsc_verify.adapt.checkpoint import (
    MAX_HEADER_BYTES,
    MAX_HIDDEN,
    MAX_LAYERS,
    CheckpointError,
    bounded_int,
    check_finite,
    check_specs,
    load_tensors,
    read_header,
    save_tensors,
    sha256_file,
)
from hsc_verify.adapt.ddpg import Actor, DDPGSettings, load_actor, save_policy
from hsc_verify.adapt.env import FEATURES, EpisodeDistribution, ObservationScaling
from hsc_verify.config import ConfigError, load_config


def _raw_safetensors(path: Path, header: dict, data: bytes) -> Path:
    """A safetensors file written by hand from its documented layout."""
    h = json.dumps(header).encode()
    path.write_bytes(struct.pack("<Q", len(h)) + h + data)
    return path


@pytest.fixture
def ckpt(tmp_path: Path, cfg) -> Path:
    """A small format-2 checkpoint (8 units, 1 hidden layer)."""
    torch.manual_seed(0)
    actor = Actor(len(FEATURES), 8, 1, "tanh", equivariant=True)
    return save_policy(tmp_path / "ck", actor, ObservationScaling.from_config(cfg),
                       DDPGSettings.from_config(cfg), EpisodeDistribution(), 1, cfg)


def _edit_sidecar(ck: Path, **arch: object) -> None:
    side = json.loads((ck / "policy.json").read_text())
    side["architecture"].update(arch)
    (ck / "policy.json").write_text(json.dumps(side))


def _trap(*args: object, **kw: object) -> None:
    raise AssertionError("reached after the refusal should have come")


def _meta_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """Let :class:`Actor` be built on the meta device (shapes only), nowhere else."""
    real = ddpg.Actor

    def guarded(*args: object, **kw: object) -> Actor:
        if torch.empty(0).device.type != "meta":
            _trap()
        return real(*args, **kw)

    monkeypatch.setattr(ddpg, "Actor", guarded)


@pytest.mark.parametrize(("key", "bound"), [("adapt.hidden", MAX_HIDDEN),
                                            ("adapt.layers", MAX_LAYERS)])
def test_sidecar_bounds_are_the_configuration_bounds(key: str, bound: int) -> None:
    """A checkpoint the configuration could train is accepted; one unit more is not."""
    load_config(sets=[f"{key}={bound}"])
    with pytest.raises(ConfigError, match=key):
        load_config(sets=[f"{key}={bound + 1}"])


@pytest.mark.parametrize("bad", [10**9, 1e9, 100.0, True, "100", None, 0, -3])
def test_bounded_int_refuses_everything_but_an_integer_in_range(bad: object) -> None:
    with pytest.raises(CheckpointError, match=r"architecture.hidden = .*\[1, 4096\]") as ei:
        bounded_int("p.json", "architecture.hidden", bad, 1, MAX_HIDDEN)
    assert "\n" not in str(ei.value)


def test_bounded_int_passes_integers_in_range() -> None:
    assert bounded_int("p.json", "k", 1, 1, 5) == 1
    assert bounded_int("p.json", "k", 5, 1, 5) == 5


@pytest.mark.parametrize("hidden", [10**9, 1e9, 4097])
def test_huge_hidden_is_refused_before_any_network_is_built(
        ckpt: Path, hidden: object, monkeypatch: pytest.MonkeyPatch) -> None:
    _edit_sidecar(ckpt, hidden=hidden)
    monkeypatch.setattr(ddpg, "Actor", _trap)
    monkeypatch.setattr(ddpg, "actor_specs", _trap)
    monkeypatch.setattr(ddpg, "load_tensors", _trap)
    with pytest.raises(CheckpointError, match=r"architecture\.hidden"):
        load_actor(ckpt)


def test_sidecar_shapes_are_checked_against_the_header_before_loading(
        ckpt: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """hidden = 16 in the sidecar, 8 in the weights: refused from the header alone."""
    _edit_sidecar(ckpt, hidden=16)
    _meta_only(monkeypatch)
    monkeypatch.setattr(ddpg, "load_tensors", _trap)
    with pytest.raises(CheckpointError, match=r"'net.0.bias' is F32 \[8\], not F32 \[16\] "
                                              r"as in the sidecar's architecture"):
        load_actor(ckpt)


def test_more_layers_in_the_sidecar_than_in_the_weights(ckpt: Path) -> None:
    _edit_sidecar(ckpt, layers=2)
    with pytest.raises(CheckpointError, match="lacks the tensor"):
        load_actor(ckpt)


def test_read_header_gives_the_shapes_without_loading(tmp_path: Path) -> None:
    t = {"a": torch.zeros(3, 4), "b": torch.zeros((), dtype=torch.uint8),
         "c": torch.zeros(0, 2, dtype=torch.float64)}
    p = save_tensors(t, tmp_path / "t.safetensors", metadata={"k": "v"})
    assert read_header(p) == {"a": ("F32", (3, 4)), "b": ("U8", ()), "c": ("F64", (0, 2))}


def test_read_header_of_a_hand_written_file(tmp_path: Path) -> None:
    """Two float32 values, declared (2,): read from the documented layout."""
    p = _raw_safetensors(tmp_path / "h.safetensors",
                         {"w": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]}},
                         struct.pack("<2f", 1.0, 2.0))
    assert read_header(p) == {"w": ("F32", (2,))}
    assert load_tensors(p)["w"].tolist() == [1.0, 2.0]


@pytest.mark.parametrize(("entry", "match"), [
    ({"dtype": "F99", "shape": [2], "data_offsets": [0, 8]}, "unknown dtype"),
    ({"dtype": "F32", "shape": [2, -1], "data_offsets": [0, 8]}, "malformed shape"),
    ({"dtype": "F32", "shape": [2.0], "data_offsets": [0, 8]}, "malformed shape"),
    ({"dtype": "F32", "shape": [2], "data_offsets": [0, 16]}, "outside the file"),
    ({"dtype": "F32", "shape": [10**9, 10**9], "data_offsets": [0, 8]}, "does not fit"),
    ({"dtype": "F32", "shape": [2]}, "outside the file"),
    ([1, 2], "not an object"),
])
def test_read_header_refuses_malformed_entries(tmp_path: Path, entry: object,
                                               match: str) -> None:
    p = _raw_safetensors(tmp_path / "h.safetensors", {"w": entry}, bytes(8))
    with pytest.raises(CheckpointError, match=match):
        read_header(p)


def test_read_header_refuses_a_huge_or_non_json_header(tmp_path: Path) -> None:
    big = tmp_path / "big.safetensors"
    n = MAX_HEADER_BYTES + 1
    big.write_bytes(struct.pack("<Q", n) + b"{" + b" " * n)
    with pytest.raises(CheckpointError, match="longer than"):
        read_header(big)
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(struct.pack("<Q", 4) + b"{no}")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        read_header(bad)


def test_check_specs_names_the_first_difference() -> None:
    want = {"a": ("F32", (2, 3)), "b": ("F32", (3,))}
    check_specs("f", dict(want), want, "the plan")
    with pytest.raises(CheckpointError, match=r"lacks the tensor 'b' of the plan \(1 missing"):
        check_specs("f", {"a": ("F32", (2, 3))}, want, "the plan")
    with pytest.raises(CheckpointError, match="holds the tensor 'z', which the plan"):
        check_specs("f", {**want, "z": ("F32", ())}, want, "the plan")
    with pytest.raises(CheckpointError, match=r"'a' is F32 \[3, 2\], not F32 \[2, 3\] as "
                                              r"in the plan"):
        check_specs("f", {**want, "a": ("F32", (3, 2))}, want, "the plan")
    with pytest.raises(CheckpointError, match=r"'b' is F64 \[3\]"):
        check_specs("f", {**want, "b": ("F64", (3,))}, want, "the plan")


def test_check_specs_optional_tensors_may_be_absent_but_not_wrong() -> None:
    want, opt = {"a": ("F32", (2,))}, {"m": ("F32", (2,))}
    check_specs("f", dict(want), want, "x", optional=opt)
    check_specs("f", {**want, **opt}, want, "x", optional=opt)
    with pytest.raises(CheckpointError, match="'m' is F32 \\[3\\]"):
        check_specs("f", {**want, "m": ("F32", (3,))}, want, "x", optional=opt)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_check_finite_names_the_tensor(value: float) -> None:
    good = torch.ones(3)
    bad = torch.ones(2, 2)
    bad[1, 0] = value
    check_finite("f", {"good": good, "ints": torch.tensor([2**31 - 1])})
    with pytest.raises(CheckpointError, match=r"tensor 'bad' holds 1 non-finite value "
                                              r"\(NaN or infinity\) of 4"):
        check_finite("f", {"good": good, "bad": bad})


def test_nan_weights_with_a_matching_hash_are_refused(ckpt: Path) -> None:
    """The issue's attack: NaN weights, the sidecar's SHA-256 recomputed."""
    w = ckpt / "actor.safetensors"
    t = load_tensors(w)
    t["net.2.weight"][0, 3] = float("nan")
    save_tensors(t, w, metadata={"format": "hsc_verify.ddpg.policy/2"})
    side = json.loads((ckpt / "policy.json").read_text())
    side["sha256"] = sha256_file(w)
    (ckpt / "policy.json").write_text(json.dumps(side))
    with pytest.raises(CheckpointError, match=r"'net\.2\.weight' holds 1 non-finite") as ei:
        load_actor(ckpt)
    assert "\n" not in str(ei.value)


def test_a_long_path_keeps_its_end_in_the_refusal(tmp_path: Path) -> None:
    """Which file is refused stays readable: the start of a long path is cut, not its end."""
    p = tmp_path.joinpath(*["deep" * 5] * 6, "train_state", "state.json")
    msg = str(CheckpointError(p, "episode = -1"))
    assert msg.startswith("checkpoint = '…") and "/train_state/state.json': episode" in msg
    assert len(msg) < 110
