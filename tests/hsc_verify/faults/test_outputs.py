"""Output paths through the real command line (issue 19, item 2).

Every refusal comes before any computation: the commands are given work
that would take minutes (a 401 x 401 map, an evaluation, a training run)
and must answer within seconds, in one line, exit 2, leaving the path as it
was. Devices are stood in by nodes of the same kind in a temporary directory
(a FIFO; a character device 1:7, the kernel's ``full`` device, made with
mknod as root); a full disk and a read-only one by small tmpfs mounts.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from tests.hsc_verify.faults.conftest import hsc, mknod_or_skip, refused
from tests.processes import tmpfs

pytestmark = pytest.mark.timeout(120)

#: A map that would run for many minutes (80,401 runs).
BIG_MAP = ("map", "--mode", "neutral", "--grid", "401")
#: Every refusal below must come well before any such work could finish, s.
PROMPT_S = 30.0


def _kind(path: Path) -> str:
    m = path.lstat().st_mode
    return ("fifo" if stat.S_ISFIFO(m) else "char" if stat.S_ISCHR(m)
            else "dir" if stat.S_ISDIR(m) else "file" if stat.S_ISREG(m) else "other")


def test_map_out_fifo_is_refused_and_left_alone(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.nc"
    os.mkfifo(fifo)
    o = hsc(*BIG_MAP, "--out", fifo)
    refused(o, "--out", str(fifo), "FIFO")
    assert o.seconds < PROMPT_S and _kind(fifo) == "fifo"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe.nc"]  # no temporary file


def test_map_out_device_is_refused_and_left_alone(tmp_path: Path) -> None:
    full = mknod_or_skip(tmp_path / "full", 1, 7)
    o = hsc(*BIG_MAP, "--out", full)
    refused(o, "--out", "device")
    assert o.seconds < PROMPT_S and _kind(full) == "char"


def test_map_out_directory_is_refused(tmp_path: Path) -> None:
    o = hsc(*BIG_MAP, "--out", tmp_path)
    refused(o, "--out", "directory")
    assert o.seconds < PROMPT_S


def test_parent_that_is_a_file(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("keep me\n")
    o = hsc(*BIG_MAP, "--out", f / "m.nc")
    refused(o, "--out", "not a directory")
    assert f.read_text() == "keep me\n"


def test_name_too_long(tmp_path: Path) -> None:
    o = hsc(*BIG_MAP, "--out", tmp_path / ("m" * 300 + ".nc"))
    refused(o, "--out", "longer than the file system allows")


def test_simulate_plot_fifo(tmp_path: Path) -> None:
    fifo = tmp_path / "plot.png"
    os.mkfifo(fifo)
    o = hsc("simulate", "--plot", fifo)
    refused(o, "--plot", "FIFO")
    assert _kind(fifo) == "fifo"


@pytest.mark.parametrize("command", ["train", "evaluate", "stability", "conflicts"])
def test_directory_outputs_refuse_a_file(tmp_path: Path, command: str) -> None:
    f = tmp_path / "taken"
    f.write_text("x")
    o = hsc(command, "--out", f)
    refused(o, "--out", "not a directory")
    assert o.seconds < PROMPT_S and f.read_text() == "x"


def test_benchmark_out_directory(tmp_path: Path) -> None:
    o = hsc("benchmark", "--out", tmp_path)
    refused(o, "--out", "directory")


def test_read_only_disk_refused_before_the_work(tmp_path: Path) -> None:
    with tmpfs(tmp_path / "ro", "ro", "size=64k") as ro:
        o = hsc(*BIG_MAP, "--out", ro / "m.nc")
        refused(o, "--out", "Read-only file system")
        assert o.seconds < PROMPT_S
        o = hsc("stability", "--out", ro / "reports")
        refused(o, "--out", "Read-only file system")


def test_full_disk_is_one_line_exit_3_and_no_temporary_file(tmp_path: Path) -> None:
    """A 16 KiB tmpfs: the directory is writable (the check passes), the NetCDF is not."""
    with tmpfs(tmp_path / "small", "size=16k") as small:
        o = hsc("map", "--mode", "neutral", "--grid", "3", "--out", small / "m.nc",
                "--set", "scenario.duration=2.0", timeout=120)
        refused(o, "cannot write", "No space left on device", status=3)
        assert list(small.iterdir()) == []


#: The writers of a report directory (stability), a checkpoint (train) and an evaluation
#: take 6-8 s each: behind the ``slow`` marker (issue 25's 3-minute suite); the figure
#: writer and the NetCDF (test above) keep the full-disk contract in the default run.
_SLOW = pytest.mark.slow


@pytest.mark.parametrize(("argv", "name"), [
    (("simulate", "--plot", "{d}/run.png"), "run.png"),
    pytest.param(("stability", "--out", "{d}/st", "--set", "scenario.duration=2.0"), "st/",
                 marks=_SLOW, id="stability"),
    pytest.param(("train", "--out", "{d}/tr", "--episodes", "2", "--seed", "1", "--quiet",
                  *(a for s in ("adapt.learning_starts=20", "adapt.eval_every=2",
                                "adapt.batch=16", "adapt.checkpoint_every=1",
                                "adapt.hidden=8", "adapt.layers=1")
                    for a in ("--set", s))), "tr/", marks=_SLOW, id="train"),
    pytest.param(("evaluate", "--out", "{d}/ev", "--seeds", "0", "--humans", "0.2", "--modes",
                  "neutral", "--no-paper"), "ev/", marks=_SLOW, id="evaluate"),
], ids=["simulate-plot", "stability", "train", "evaluate"])
def test_full_disk_names_the_file(tmp_path: Path, argv: tuple[str, ...], name: str) -> None:
    """A figure or report that does not fit: one line naming the file, exit 3, no
    temporary file (the directory itself fits)."""
    with tmpfs(tmp_path / "small", "size=16k") as small:
        o = hsc(*(a.format(d=small) for a in argv), timeout=120)
        assert o.status == 3, o.lines
        errors = [ln for ln in o.lines if "error" in ln]  # progress lines come before
        assert errors == [o.lines[-1]], o.lines
        assert o.lines[-1].startswith(f"hsc-verify: error: cannot write {small}/{name}")
        assert o.lines[-1].endswith("No space left on device")
        leftovers = [p for p in small.rglob("*") if p.is_file()]
        assert leftovers == [], leftovers
