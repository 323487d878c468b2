"""Tests of :mod:`hsc_verify.util.atomic`.

Oracles: the module docstring's promises, checked on the file system itself
(the target's bytes, its inode, a directory listing with no ``.<name>.*.tmp``
left, ``os.stat`` modes); the permissions a plain ``open(path, "w")`` gives a
new file under the same umask (``0o666 & ~umask``); the file formats' magic
bytes and the PNG header's pixel size (``dpi`` times the figure's inches); a
real SIGTERM sent to a child process in the middle of a write, and a real
``ENOSPC`` on a small tmpfs (mounted only where ``mount`` works, else skipped).
"""

from __future__ import annotations

import errno
import os
import signal
import stat
import struct
import subprocess
from pathlib import Path

import pytest

from hsc_verify.util.atomic import atomic_path, atomic_savefig, atomic_write_text
from hsc_verify.util.outpaths import OutputPathError
from hsc_verify.util.signals import Terminated
from tests.hsc_verify.util.children import python_argv
from tests.processes import REAP_S, spawned, tmpfs

OLD = "previous content\n"


def listing(directory: Path) -> list[str]:
    """The names in ``directory``, sorted."""
    return sorted(os.listdir(directory))


def assert_no_temporary(directory: Path) -> None:
    """No temporary file of an atomic write is left in ``directory``."""
    left = [n for n in os.listdir(directory) if n.startswith(".") or n.endswith(".tmp")]
    assert left == [], left


@pytest.fixture
def umask():
    """Set a umask for the test (``umask(value)``); the previous one is restored."""
    old = os.umask(0o022)
    os.umask(old)

    def set_mask(value: int) -> int:
        os.umask(value)
        return value

    yield set_mask
    os.umask(old)


# ---------------------------------------------------------------- success ---

def test_write_text_creates_the_file_with_the_text(tmp_path):
    target = tmp_path / "out.txt"
    text = "héllo ∑ world\nsecond line\n"
    result = atomic_write_text(target, text)
    assert result == target
    assert target.read_bytes() == text.encode("utf-8")
    assert listing(tmp_path) == ["out.txt"]


def test_write_text_accepts_a_str_path(tmp_path):
    target = tmp_path / "out.txt"
    assert atomic_write_text(str(target), "x") == target
    assert target.read_text() == "x"


def test_write_replaces_by_rename_not_in_place(tmp_path):
    """A reader holding the old file still reads it whole: the new file is a new inode."""
    target = tmp_path / "out.txt"
    target.write_text(OLD)
    old_inode = target.stat().st_ino
    with open(target) as reader:
        atomic_write_text(target, "new\n")
        assert reader.read() == OLD
    assert target.read_text() == "new\n"
    assert target.stat().st_ino != old_inode
    assert listing(tmp_path) == ["out.txt"]


def test_atomic_path_yields_a_temporary_beside_the_target(tmp_path):
    target = tmp_path / "data.bin"
    target.write_text(OLD)
    with atomic_path(target) as tmp:
        assert tmp.parent == target.parent
        assert tmp.name.startswith(".data.bin.") and tmp.name.endswith(".tmp")
        assert tmp.exists()
        tmp.write_bytes(b"\x00\x01new")
        # until the block ends the target is the old file
        assert target.read_text() == OLD
    assert target.read_bytes() == b"\x00\x01new"
    assert not tmp.exists()
    assert listing(tmp_path) == ["data.bin"]


def test_parent_directories_are_created(tmp_path):
    target = tmp_path / "a" / "b" / "c" / "out.txt"
    atomic_write_text(target, "deep")
    assert target.read_text() == "deep"
    assert listing(target.parent) == ["out.txt"]


def test_relative_path_in_the_current_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert atomic_write_text("rel.txt", "r") == Path("rel.txt")
    assert (tmp_path / "rel.txt").read_text() == "r"
    assert listing(tmp_path) == ["rel.txt"]


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002, 0o027, 0o000], ids=oct)
def test_permissions_are_those_of_a_plain_open(tmp_path, umask, mask):
    umask(mask)
    target = tmp_path / "out.txt"
    atomic_write_text(target, "x")
    plain = tmp_path / "plain.txt"
    with open(plain, "w") as f:
        f.write("x")
    mode = stat.S_IMODE(target.stat().st_mode)
    assert mode == 0o666 & ~mask, oct(mode)
    assert mode == stat.S_IMODE(plain.stat().st_mode)
    assert stat.S_ISREG(target.stat().st_mode)


@pytest.mark.parametrize("mode", [0o600, 0o640, 0o444], ids=oct)
def test_an_existing_file_keeps_its_permissions(tmp_path, umask, mode):
    """As ``open(path, "w")`` does: a private file rewritten stays private."""
    umask(0o022)
    target, plain = tmp_path / "out.txt", tmp_path / "plain.txt"
    for p in (target, plain):
        p.write_text(OLD)
        p.chmod(mode)
    atomic_write_text(target, "x")
    with open(plain, "w") as f:  # root may write a 0o444 file
        f.write("x")
    assert stat.S_IMODE(target.stat().st_mode) == mode == stat.S_IMODE(plain.stat().st_mode)
    assert target.read_text() == "x"


def test_a_stop_right_after_the_temporary_is_made_leaves_none(tmp_path, monkeypatch):
    """Ctrl-C between ``mkstemp`` and the block (here raised by ``os.close``)."""
    real = os.close

    def close_then_interrupt(fd: int) -> None:
        real(fd)
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "close", close_then_interrupt)
    with pytest.raises(KeyboardInterrupt), atomic_path(tmp_path / "out.txt"):
        pass
    monkeypatch.undo()
    assert listing(tmp_path) == []


def test_an_error_without_a_name_is_raised_naming_the_target(tmp_path):
    """A full disk while writing has no file name: the target's is added, the type and
    errno kept (an ``except TimeoutError`` still catches a TimeoutError)."""
    target = tmp_path / "out.txt"
    for exc in (OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)), TimeoutError("timed out")):
        with pytest.raises(type(exc)) as info, atomic_path(target):
            raise exc
        assert type(info.value) is type(exc) and info.value.errno == exc.errno
        assert info.value.filename == str(target)
        assert info.value.__cause__ is exc
    assert listing(tmp_path) == []


def test_umask_of_the_process_is_unchanged(tmp_path, umask):
    umask(0o037)
    atomic_write_text(tmp_path / "out.txt", "x")
    current = os.umask(0o022)
    os.umask(current)
    assert current == 0o037


# -------------------------------------------------- failures in the block ---

@pytest.mark.parametrize("error", [ValueError("boom"), KeyboardInterrupt(), Terminated(),
                                   Terminated(signal.SIGHUP), OSError(errno.ENOSPC, "full")],
                         ids=["ValueError", "KeyboardInterrupt", "Terminated-SIGTERM",
                              "Terminated-SIGHUP", "OSError"])
def test_error_in_block_keeps_the_previous_file(tmp_path, error):
    target = tmp_path / "out.txt"
    target.write_text(OLD)
    inode = target.stat().st_ino
    with pytest.raises(type(error)) as info, atomic_path(target) as tmp:
        tmp.write_text("half-writ")
        assert tmp.exists()
        raise error
    if isinstance(error, OSError):  # the same error (atomic_path may name the target in it)
        assert type(info.value) is type(error) and info.value.errno == error.errno
    else:
        assert info.value is error
    assert target.read_text() == OLD
    assert target.stat().st_ino == inode
    assert listing(tmp_path) == ["out.txt"]
    assert_no_temporary(tmp_path)


@pytest.mark.parametrize("error", [RuntimeError("boom"), KeyboardInterrupt(), Terminated()],
                         ids=["RuntimeError", "KeyboardInterrupt", "Terminated"])
def test_error_in_block_creates_no_file(tmp_path, error):
    target = tmp_path / "new.txt"
    with pytest.raises(type(error)), atomic_path(target) as tmp:
        tmp.write_text("partial")
        raise error
    assert listing(tmp_path) == []


def test_temporary_removed_by_the_block_is_not_an_error(tmp_path):
    """The clean-up tolerates a temporary already gone (``missing_ok``): the block's error
    is the one raised."""
    target = tmp_path / "out.txt"
    target.write_text(OLD)
    with pytest.raises(ZeroDivisionError), atomic_path(target) as tmp:
        tmp.unlink()
        1 / 0  # noqa: B018
    assert target.read_text() == OLD
    assert listing(tmp_path) == ["out.txt"]


def test_real_sigterm_during_the_write_keeps_the_previous_file(tmp_path):
    """A child writing under :func:`handle_stop_signals` is sent SIGTERM mid-block:
    exit status 143, the old file intact, the temporary (which existed) gone."""
    target = tmp_path / "out.txt"
    target.write_text(OLD)
    code = """
import sys
from hsc_verify.util.atomic import atomic_path
from hsc_verify.util.signals import exit_status, handle_stop_signals
handle_stop_signals()
try:
    with atomic_path(sys.argv[1]) as tmp:
        tmp.write_text("half-writ")
        print(tmp, flush=True)
        sys.stdin.readline()  # blocks until the test's signal
        print("not interrupted", flush=True)
except KeyboardInterrupt as exc:
    print(type(exc).__name__, flush=True)
    sys.exit(exit_status(exc))
"""
    with spawned(python_argv(code, target), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                 stderr=subprocess.PIPE) as proc:
        line = proc.stdout.readline().strip()
        assert line, proc.stderr.read()
        tmp = Path(line)
        assert tmp.parent == tmp_path and tmp.read_text() == "half-writ"
        os.kill(proc.pid, signal.SIGTERM)
        status = proc.wait(REAP_S)
        rest = proc.stdout.read()
    assert status == 143, (status, rest)
    assert rest.strip() == "Terminated"
    assert not tmp.exists()
    assert target.read_text() == OLD
    assert listing(tmp_path) == ["out.txt"]


def test_full_disk_keeps_the_previous_file(tmp_path):
    """A real ENOSPC on a 64 KiB tmpfs: the error propagates, the old file stays, no temporary."""
    with tmpfs(tmp_path / "small", "size=64k") as where:
        target = where / "out.txt"
        target.write_text(OLD)
        with pytest.raises(OSError) as info:
            atomic_write_text(target, "x" * (1 << 20))
        assert info.value.errno == errno.ENOSPC
        assert target.read_text() == OLD
        assert listing(where) == ["out.txt"]


# ------------------------------------------------- non-regular targets -----

def _refused(target: Path, kind: str) -> OutputPathError:
    ran = []
    with pytest.raises(OutputPathError) as info, atomic_path(target):
        ran.append(True)
    assert ran == [], "the block ran although the target is not a regular file"
    err = info.value
    assert kind in str(err) and "not a regular file" in str(err)
    assert err.path == str(target)
    assert "\n" not in str(err)
    return err


@pytest.mark.timeout(20)  # writing into a FIFO would block: fail, do not hang
def test_fifo_target_is_refused_and_kept(tmp_path):
    target = tmp_path / "pipe"
    os.mkfifo(target)
    _refused(target, "a FIFO")
    with pytest.raises(OutputPathError):
        atomic_write_text(target, "x")
    assert stat.S_ISFIFO(os.lstat(target).st_mode)
    assert listing(tmp_path) == ["pipe"]


def test_directory_target_is_refused_and_kept(tmp_path):
    target = tmp_path / "dir"
    target.mkdir()
    (target / "inside.txt").write_text("keep")
    _refused(target, "a directory")
    with pytest.raises(OutputPathError):
        atomic_write_text(target, "x")
    assert target.is_dir() and (target / "inside.txt").read_text() == "keep"
    assert listing(tmp_path) == ["dir"]


@pytest.mark.timeout(20)
def test_symlink_to_a_fifo_is_refused_and_kept(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    link = tmp_path / "link"
    link.symlink_to(fifo)
    _refused(link, "a FIFO")
    with pytest.raises(OutputPathError):
        atomic_write_text(link, "x")
    assert link.is_symlink() and os.readlink(link) == str(fifo)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert listing(tmp_path) == ["link", "pipe"]


def test_symlink_to_a_character_device_is_refused(tmp_path):
    """``/dev/null`` through a link in ``tmp_path`` (were it replaced, only the link would be)."""
    if not stat.S_ISCHR(os.stat("/dev/null").st_mode):
        pytest.skip("/dev/null is not a character device here")
    link = tmp_path / "null"
    link.symlink_to("/dev/null")
    _refused(link, "a character device")
    assert link.is_symlink() and os.readlink(link) == "/dev/null"
    assert listing(tmp_path) == ["null"]


@pytest.mark.timeout(20)
def test_fifo_appearing_during_the_write_is_not_replaced(tmp_path):
    target = tmp_path / "out"
    with pytest.raises(OutputPathError, match="a FIFO"), atomic_path(target) as tmp:
        tmp.write_text("data")
        os.mkfifo(target)
    assert stat.S_ISFIFO(os.lstat(target).st_mode)
    assert listing(tmp_path) == ["out"]


def test_directory_appearing_during_the_write_is_not_replaced(tmp_path):
    target = tmp_path / "out"
    with pytest.raises(OutputPathError, match="a directory"), atomic_path(target) as tmp:
        tmp.write_text("data")
        target.mkdir()
    assert target.is_dir()
    assert listing(tmp_path) == ["out"]


# ---------------------------------------------------------------- savefig ---

@pytest.fixture
def figure():
    """A 2 x 1 inch pyplot figure with a line (closed after the test)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(2, 1))
    fig.add_subplot().plot([0, 1], [1, 0])
    yield fig
    plt.close(fig)


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n", data[:8]
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


@pytest.mark.parametrize(("name", "magic"), [
    ("fig.png", b"\x89PNG\r\n\x1a\n"), ("fig.PNG", b"\x89PNG\r\n\x1a\n"),
    ("fig", b"\x89PNG\r\n\x1a\n"), ("fig.pdf", b"%PDF"), ("fig.svg", None),
], ids=["png", "PNG-upper", "no-suffix", "pdf", "svg"])
def test_savefig_format_from_the_suffix(tmp_path, figure, name, magic):
    target = tmp_path / "sub" / name
    assert atomic_savefig(figure, target) == target
    data = target.read_bytes()
    if magic is None:
        assert b"<svg" in data[:500]
    else:
        assert data.startswith(magic), data[:16]
    assert listing(target.parent) == [name]


def test_savefig_passes_kwargs_and_keeps_the_figure_open(tmp_path, figure):
    import matplotlib.pyplot as plt

    target = tmp_path / "fig.png"
    atomic_savefig(figure, target, dpi=50)
    assert _png_size(target.read_bytes()) == (100, 50)
    atomic_savefig(figure, target, dpi=30)
    assert _png_size(target.read_bytes()) == (60, 30)
    assert plt.fignum_exists(figure.number)


def test_savefig_error_keeps_the_previous_file(tmp_path, figure):
    target = tmp_path / "fig.nosuchformat"
    target.write_text(OLD)
    with pytest.raises(ValueError, match="nosuchformat"):
        atomic_savefig(figure, target)
    assert target.read_text() == OLD
    assert listing(tmp_path) == ["fig.nosuchformat"]


@pytest.mark.timeout(20)
def test_savefig_refuses_a_fifo(tmp_path, figure):
    target = tmp_path / "fig.png"
    os.mkfifo(target)
    with pytest.raises(OutputPathError, match="a FIFO"):
        atomic_savefig(figure, target)
    assert stat.S_ISFIFO(os.lstat(target).st_mode)
    assert listing(tmp_path) == ["fig.png"]

