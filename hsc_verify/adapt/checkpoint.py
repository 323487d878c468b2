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

Nothing is allocated from what a file declares before it is checked: the
sidecar's sizes are bounded (:data:`MAX_OBS_DIM`, :data:`MAX_HIDDEN`,
:data:`MAX_LAYERS`), and the dtype and shape of every tensor, read from the
safetensors header alone (:func:`read_header`), must be those of the network
the sidecar declares (:func:`check_specs`) before any tensor is loaded or
network built. Tensors holding NaN or infinity are refused
(:func:`check_finite`, in :func:`load_tensors`): a NaN actor would otherwise
run, its output clipped to a bound of the action range.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeAlias

from ..config import ConfigError
from ..util.atomic import atomic_path, atomic_write_text

__all__ = [
    "DTYPE_BYTES",
    "FORMAT",
    "FORMAT_V1",
    "FORMAT_V3",
    "MAX_HEADER_BYTES",
    "MAX_HIDDEN",
    "MAX_LAYERS",
    "MAX_OBS_DIM",
    "CheckpointError",
    "TensorSpec",
    "bounded_int",
    "check_finite",
    "check_safetensors_file",
    "check_specs",
    "dtype_name",
    "load_tensors",
    "policy_paths",
    "read_header",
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
#: Format 3: the observation of :data:`~hsc_verify.adapt.env.FEATURES_V3` (the
#: robust policy's filter, model confidence and weight, tau_T features), the
#: ``robust_residual`` action and the sidecar's ``"robust"`` settings of the
#: robust policy it runs beside the actor.
FORMAT_V3 = "hsc_verify.ddpg.policy/3"
WEIGHTS = "actor.safetensors"
SIDECAR = "policy.json"

#: Largest ``architecture.hidden`` a sidecar may declare: the bound of
#: ``adapt.hidden`` in the configuration (a sidecar claiming 1e9 units would
#: make the actor ask for 84 GB).
MAX_HIDDEN = 4096
#: Most hidden layers a sidecar may declare: the bound of ``adapt.layers``.
MAX_LAYERS = 16
#: Longest observation a sidecar may declare (format 2 observes 21 features,
#: format 1 17; this bound only keeps a hostile number from sizing anything).
MAX_OBS_DIM = 256
#: Longest safetensors header read, bytes (a checkpoint's is a few kB; the
#: safetensors library itself accepts up to 100 MB).
MAX_HEADER_BYTES = 1 << 20
#: Bytes per element of each safetensors dtype name.
DTYPE_BYTES: dict[str, int] = {"F64": 8, "F32": 4, "F16": 2, "BF16": 2, "I64": 8, "I32": 4,
                               "I16": 2, "I8": 1, "U64": 8, "U32": 4, "U16": 2, "U8": 1,
                               "BOOL": 1}
_TORCH_NAMES = {"float64": "F64", "float32": "F32", "float16": "F16", "bfloat16": "BF16",
                "int64": "I64", "int32": "I32", "int16": "I16", "int8": "I8", "uint64": "U64",
                "uint32": "U32", "uint16": "U16", "uint8": "U8", "bool": "BOOL"}

#: A tensor as a safetensors header declares it: (dtype name, shape).
TensorSpec: TypeAlias = tuple[str, tuple[int, ...]]


#: Longest file name a refusal shows, characters; a longer one keeps its end
#: (``…/train_state/state.json``: which file, not which temporary directory).
MAX_PATH_SHOWN = 70


class CheckpointError(ConfigError):
    """A checkpoint file was refused; the message names the file and the reason."""

    def __init__(self, path: str | os.PathLike[str], reason: str) -> None:
        text = str(path)
        if len(text) > MAX_PATH_SHOWN:
            text = "…" + text[-(MAX_PATH_SHOWN - 1):]
        super().__init__("checkpoint", text, reason)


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


def dtype_name(dtype: Any) -> str:
    """The safetensors name (``"F32"``...) of a torch dtype."""
    return _TORCH_NAMES[str(dtype).removeprefix("torch.")]


def bounded_int(path: str | os.PathLike[str], key: str, value: Any, lo: int, hi: int) -> int:
    """``value`` if it is an integer in [lo, hi], else a :class:`CheckpointError` naming ``key``.

    A float (``1e9`` in JSON), a bool or a string is refused, not converted.
    """
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        shown = repr(value) if len(repr(value)) <= 40 else f"{repr(value)[:30]}..."
        raise CheckpointError(path, f"{key} = {shown}: must be an integer in [{lo}, {hi}]")
    return value


def _header_entry(path: Path, name: str, entry: Any, data_bytes: int) -> TensorSpec:
    """The (dtype, shape) of one header entry, checked against the data it points to."""
    if not isinstance(entry, dict):
        raise CheckpointError(path, f"header entry {name!r} is not an object")
    dtype, shape, offsets = entry.get("dtype"), entry.get("shape"), entry.get("data_offsets")
    if dtype not in DTYPE_BYTES:
        raise CheckpointError(path, f"tensor {name!r} has the unknown dtype {dtype!r}")
    if not (isinstance(shape, list) and all(isinstance(n, int) and not isinstance(n, bool)
                                            and n >= 0 for n in shape)):
        raise CheckpointError(path, f"tensor {name!r} has a malformed shape")
    if not (isinstance(offsets, list) and len(offsets) == 2
            and all(isinstance(n, int) and not isinstance(n, bool) for n in offsets)
            and 0 <= offsets[0] <= offsets[1] <= data_bytes):
        raise CheckpointError(path, f"tensor {name!r} has data offsets outside the file")
    numel = math.prod(shape)
    if offsets[1] - offsets[0] != numel * DTYPE_BYTES[dtype]:
        raise CheckpointError(path, f"tensor {name!r} of shape {shape} does not fit its "
                                    f"{offsets[1] - offsets[0]} data bytes")
    return dtype, tuple(shape)


def read_header(path: str | os.PathLike[str]) -> dict[str, TensorSpec]:
    """The dtype and shape of every tensor of a safetensors file, from its header alone.

    The file's format is an 8-byte little-endian header length, a JSON
    header, the raw data; only the first two are read, so nothing the file
    declares is allocated.

    Raises
    ------
    CheckpointError
        When the file is not a safetensors file, its header is longer than
        :data:`MAX_HEADER_BYTES`, is not JSON, or declares a tensor whose
        dtype, shape or data offsets are malformed or do not fit the file.
    """
    check_safetensors_file(path)
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        (n,) = struct.unpack("<Q", fh.read(8))
        if n > MAX_HEADER_BYTES:
            raise CheckpointError(path, f"header of {n} bytes is longer than "
                                        f"{MAX_HEADER_BYTES} (not a checkpoint)")
        raw = fh.read(n)
    try:
        header = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(path, f"header is not valid JSON ({exc})") from None
    if not isinstance(header, dict):
        raise CheckpointError(path, "header is not a JSON object")
    return {name: _header_entry(path, name, entry, size - 8 - n)
            for name, entry in header.items() if name != "__metadata__"}


def _shown_spec(spec: TensorSpec) -> str:
    return f"{spec[0]} {list(spec[1])}"


def check_specs(path: str | os.PathLike[str], got: Mapping[str, TensorSpec],
                want: Mapping[str, TensorSpec], source: str,
                optional: Mapping[str, TensorSpec] | None = None) -> None:
    """Refuse a file whose tensors are not exactly those ``source`` declares.

    Parameters
    ----------
    path
        The safetensors file (named in the refusal).
    got
        Its tensors, from :func:`read_header`.
    want
        The tensors that must be present, with their (dtype, shape).
    source
        What declared ``want``, for the message (e.g. "the sidecar's architecture").
    optional
        Tensors that may be present (e.g. optimizer moments before the first
        update), with their (dtype, shape).

    Raises
    ------
    CheckpointError
        For the first missing or unexpected tensor, or the first whose dtype
        or shape differs.
    """
    allowed = {**(optional or {}), **want}
    missing = sorted(set(want) - set(got))
    if missing:
        raise CheckpointError(path, f"lacks the tensor {missing[0]!r} of {source} "
                                    f"({len(missing)} missing)")
    extra = sorted(set(got) - set(allowed))
    if extra:
        raise CheckpointError(path, f"holds the tensor {extra[0]!r}, which {source} does not "
                                    f"have ({len(extra)} unexpected)")
    for name in sorted(got):
        if got[name] != allowed[name]:
            raise CheckpointError(path, f"tensor {name!r} is {_shown_spec(got[name])}, not "
                                        f"{_shown_spec(allowed[name])} as in {source}")


def check_finite(path: str | os.PathLike[str], tensors: Mapping[str, Any]) -> None:
    """Refuse torch tensors holding NaN or infinity (the first such, by name).

    Raises
    ------
    CheckpointError
        Naming the tensor and how many of its values are not finite.
    """
    import torch

    for name in sorted(tensors):
        t = tensors[name]
        if t.is_floating_point():
            bad = int((~torch.isfinite(t)).sum())
            if bad:
                raise CheckpointError(path, f"tensor {name!r} holds {bad} non-finite value"
                                            f"{'s' if bad > 1 else ''} (NaN or infinity) of "
                                            f"{t.numel()}: refused")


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
        Expected SHA-256 (from the sidecar, or state.json); a mismatch is refused.

    Raises
    ------
    CheckpointError
        When the file is not an intact safetensors file, or a tensor holds
        NaN or infinity (:func:`check_finite`).
    """
    from safetensors.torch import load_file

    check_safetensors_file(path)
    if sha256 is not None:
        got = sha256_file(path)
        if got != sha256:
            raise CheckpointError(path, f"SHA-256 {got[:12]}... does not match the recorded "
                                        f"{str(sha256)[:12]}... (corrupted or replaced)")
    try:
        tensors = load_file(str(path))
    except Exception as exc:  # safetensors raises SafetensorError; any failure is a refusal
        msg = " ".join(str(exc).split())
        raise CheckpointError(path, f"is not a valid safetensors file ({msg})") from None
    check_finite(path, tensors)
    return tensors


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
