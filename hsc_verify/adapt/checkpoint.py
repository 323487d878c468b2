"""Checkpoints as safetensors weights plus a JSON sidecar; loading never unpickles.

A policy checkpoint is a directory with

- ``actor.safetensors``: the actor's weights (float32 tensors, safetensors
  format: an 8-byte header length, a JSON header, raw little-endian data);
- ``policy.json``: the sidecar: format tag (:data:`FORMAT`; format 1,
  :data:`FORMAT_V1`, still loads), network architecture, observation
  scaling, action parameterisation, training settings and episode
  distribution, package versions and the SHA-256 of the weights file.

Loading reads the JSON with :func:`json.loads` and the tensors with
:func:`safetensors.torch.load_file`; nothing is ever unpickled (no
``torch.load``, no ``np.load(allow_pickle=True)``). A file that is a pickle or a
``torch.save`` archive, a truncated or altered weights file (SHA-256
mismatch, bad header), or a malformed sidecar is refused with one
:class:`CheckpointError` line, which the command line reports with exit
status 2.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..config import ConfigError
from ..util.atomic import atomic_path, atomic_write_text

__all__ = [
    "FORMAT",
    "FORMAT_V1",
    "CheckpointError",
    "check_safetensors_file",
    "load_tensors",
    "policy_paths",
    "read_json",
    "save_tensors",
    "sha256_file",
    "versions",
]

#: Format tag written into every policy sidecar. Format 2: the observation of
#: :data:`~hsc_verify.adapt.env.FEATURES` (with the intent filter's belief) and
#: the sidecar's ``"action"`` parameterisation (:mod:`hsc_verify.adapt.action`).
FORMAT = "hsc_verify.ddpg.policy/2"
#: Format 1 (still loaded, acts as before): the 17 features of
#: :data:`~hsc_verify.adapt.env.FEATURES_V1`, a sigmoid actor whose output is w_AR.
FORMAT_V1 = "hsc_verify.ddpg.policy/1"
WEIGHTS = "actor.safetensors"
SIDECAR = "policy.json"


class CheckpointError(ConfigError):
    """A checkpoint file was refused; the message names the file and the reason."""

    def __init__(self, path: str | os.PathLike[str], reason: str) -> None:
        super().__init__("checkpoint", str(path), reason)


def sha256_file(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def versions() -> dict[str, str]:
    """Versions of the packages that produced a checkpoint."""
    import gymnasium
    import numpy
    import safetensors
    import torch

    from .._version import __version__

    return {"hsc_verify": __version__, "torch": torch.__version__, "numpy": numpy.__version__,
            "safetensors": safetensors.__version__, "gymnasium": gymnasium.__version__,
            "python": platform.python_version()}


def check_safetensors_file(path: str | os.PathLike[str]) -> None:
    """Refuse anything that is not structurally a safetensors file, before parsing it.

    Raises
    ------
    CheckpointError
        For a missing file, a pickle (protocol 2+ starts with 0x80), a
        ``torch.save`` zip archive, or a header that does not fit the file.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(path, "file not found")
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(9)
    if len(head) == 9:
        (n,) = struct.unpack("<Q", head[:8])
        if n <= size - 8 and head[8:9] == b"{":
            return  # structurally a safetensors file; load_file checks the rest
    # not a safetensors file: say what it is when it is recognisably dangerous
    if head[:1] == b"\x80" and head[1:2] in (b"\x02", b"\x03", b"\x04", b"\x05"):
        raise CheckpointError(path, "is a Python pickle: refused (checkpoints are safetensors "
                                    "and are never unpickled)")
    if head.startswith(b"PK\x03\x04"):
        raise CheckpointError(path, "is a zip archive (torch.save format, which holds a pickle): "
                                    "refused (checkpoints are safetensors, never unpickled)")
    if len(head) < 9:
        raise CheckpointError(path, f"is {size} bytes: too short for a safetensors file "
                                    "(truncated?)")
    raise CheckpointError(path, "is not a safetensors file (its header does not fit the file: "
                                "truncated or corrupted?)")


def save_tensors(tensors: Mapping[str, Any], path: str | os.PathLike[str],
                 metadata: Mapping[str, str] | None = None) -> Path:
    """Write torch tensors as safetensors, atomically (contiguous copies)."""
    from safetensors.torch import save_file

    clean = {k: v.detach().contiguous().clone() for k, v in tensors.items()}
    with atomic_path(path) as tmp:
        save_file(clean, str(tmp), metadata=dict(metadata) if metadata else None)
    return Path(path)


def load_tensors(path: str | os.PathLike[str], sha256: str | None = None) -> dict[str, Any]:
    """Load a safetensors file to torch tensors, refusing anything else.

    Parameters
    ----------
    path
        The ``.safetensors`` file.
    sha256
        Expected SHA-256 (from the sidecar); a mismatch is refused.

    Raises
    ------
    CheckpointError
        When the file is not an intact safetensors file.
    """
    from safetensors.torch import load_file

    check_safetensors_file(path)
    if sha256 is not None:
        got = sha256_file(path)
        if got != sha256:
            raise CheckpointError(path, f"SHA-256 {got[:12]}... does not match the sidecar's "
                                        f"{sha256[:12]}... (corrupted or replaced)")
    try:
        return load_file(str(path))
    except Exception as exc:  # safetensors raises SafetensorError; any failure is a refusal
        msg = " ".join(str(exc).split())
        raise CheckpointError(path, f"is not a valid safetensors file ({msg})") from None


def read_json(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a JSON object file, refusing anything else with a :class:`CheckpointError`."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise CheckpointError(path, "file not found") from None
    except OSError as exc:
        raise CheckpointError(path, f"cannot be read ({exc.strerror})") from None
    if raw[:1] == b"\x80" or raw.startswith(b"PK\x03\x04"):
        raise CheckpointError(path, "is a pickle or zip archive, not JSON: refused")
    try:
        obj = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(path, f"is not valid JSON ({exc})") from None
    if not isinstance(obj, dict):
        raise CheckpointError(path, "must hold a JSON object")
    return obj


def write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Write an object as indented JSON, atomically."""
    return atomic_write_text(path, json.dumps(obj, indent=1, sort_keys=False) + "\n")


def policy_paths(checkpoint: str | os.PathLike[str]) -> tuple[Path, Path]:
    """(weights, sidecar) of a checkpoint given as its directory or one of its files."""
    p = Path(checkpoint)
    if p.is_dir():
        return p / WEIGHTS, p / SIDECAR
    if p.suffix == ".json":
        return p.parent / WEIGHTS, p
    if p.exists():
        return p, p.parent / SIDECAR
    raise CheckpointError(p, "not found (give the checkpoint directory, e.g. models/ddpg_default)")
