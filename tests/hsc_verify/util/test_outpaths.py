"""Tests of :mod:`hsc_verify.util.outpaths`.

Oracles: the docstrings' list of refusals, each provoked for real in a
temporary directory (a regular file, a FIFO, a UNIX socket, a directory, a
symlink to ``/dev/null``, a block device node where root may make one, a
read-only tmpfs where ``mount`` works); the file system's own name limit
(``os.pathconf(..., "PC_NAME_MAX")``) and the temporary name of
:mod:`hsc_verify.util.atomic` (``.<name>.<8 characters>.tmp``, 14 bytes more),
checked by actually writing a name at the limit and failing one byte over
it; :func:`os.strerror` for the reasons; :mod:`pickle` for the error's
round trip. A check must leave no probe file behind and must not create the
output file itself.
"""

from __future__ import annotations

import errno
import os
import pickle
import socket
import stat
from pathlib import Path

import pytest

from hsc_verify.util.atomic import atomic_path, atomic_write_text
from hsc_verify.util.outpaths import (
    OutputPathError,
    check_output_dir,
    check_output_file,
    describe_os_error,
    non_regular_kind,
)
from tests.processes import tmpfs

#: The 14 bytes the atomic write's temporary name adds: '.' + '.' + 8 random + '.tmp'.
TEMP_MARGIN = 14


def name_max(directory: Path) -> int:
    """The file system's limit on a name's bytes in ``directory``."""
    return os.pathconf(directory, "PC_NAME_MAX")


def refusal(call, *args, **kw) -> OutputPathError:
    """The :class:`OutputPathError` that ``call(*args, **kw)`` raises (one line)."""
    with pytest.raises(OutputPathError) as info:
        call(*args, **kw)
    assert "\n" not in str(info.value)
    return info.value


def make_socket(path: Path) -> Path:
    """A UNIX socket file at ``path`` (bound by a relative name: socket paths are short)."""
    cwd = os.getcwd()
    os.chdir(path.parent)
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.bind(path.name)
    finally:
        os.chdir(cwd)
    assert stat.S_ISSOCK(os.lstat(path).st_mode)
    return path


# -------------------------------------------------------- non_regular_kind ---

def test_kind_of_a_regular_file_is_none(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    assert non_regular_kind(f) is None
    assert non_regular_kind(str(f)) is None


def test_kind_of_a_missing_path_is_none(tmp_path):
    assert non_regular_kind(tmp_path / "missing") is None
    assert non_regular_kind(tmp_path / "missing" / "deeper") is None


def test_kind_of_a_path_below_a_regular_file_is_none(tmp_path):
    """``stat`` fails with ENOTDIR: left to the write to report."""
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(NotADirectoryError):
        os.stat(f / "x")
    assert non_regular_kind(f / "x") is None


def test_kind_of_a_dangling_link_and_a_loop_is_none(tmp_path):
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    assert non_regular_kind(dangling) is None
    assert non_regular_kind(loop) is None


def test_kind_of_a_directory(tmp_path):
    assert non_regular_kind(tmp_path) == "a directory"


def test_kind_of_a_fifo_and_a_link_to_it(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    link = tmp_path / "link"
    link.symlink_to(fifo)
    assert non_regular_kind(fifo) == "a FIFO"
    assert non_regular_kind(link) == "a FIFO"  # symlinks followed


def test_kind_of_a_link_to_a_regular_file_is_none(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    link = tmp_path / "link"
    link.symlink_to(f)
    assert non_regular_kind(link) is None


def test_kind_of_a_socket(tmp_path):
    assert non_regular_kind(make_socket(tmp_path / "sock")) == "a socket"


def test_kind_of_a_character_device(tmp_path):
    if not stat.S_ISCHR(os.stat("/dev/null").st_mode):
        pytest.skip("/dev/null is not a character device here")
    link = tmp_path / "null"
    link.symlink_to("/dev/null")
    assert non_regular_kind("/dev/null") == "a character device"
    assert non_regular_kind(link) == "a character device"


def test_kind_of_a_block_device(tmp_path):
    node = tmp_path / "blk"
    try:
        os.mknod(node, 0o600 | stat.S_IFBLK, os.makedev(7, 0))
    except OSError as exc:
        pytest.skip(f"cannot make a block device node here ({exc.strerror or exc})")
    assert non_regular_kind(node) == "a block device"


# ------------------------------------------------------- check_output_dir ---

def test_dir_is_created_with_its_parents(tmp_path):
    target = tmp_path / "a" / "b" / "c"
    assert check_output_dir(target) == target
    assert target.is_dir()
    assert os.listdir(target) == []  # the probe file is removed


def test_existing_dir_is_accepted_and_left_as_it_was(tmp_path):
    (tmp_path / "keep.txt").write_text("k")
    assert check_output_dir(str(tmp_path)) == tmp_path
    assert os.listdir(tmp_path) == ["keep.txt"]


def test_link_to_a_dir_is_accepted(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "link"
    link.symlink_to(real)
    assert check_output_dir(link) == link
    assert os.listdir(real) == []


def test_dir_empty_path_is_refused():
    err = refusal(check_output_dir, "", option="--maps-dir")
    assert err.option == "--maps-dir" and err.path == "" and err.reason == "an empty path"
    assert str(err).startswith("--maps-dir ")
    assert str(err).endswith(": an empty path")


def test_dir_where_a_regular_file_is_is_refused(tmp_path):
    f = tmp_path / "f"
    f.write_text("data")
    err = refusal(check_output_dir, f, "--out")
    assert str(err) == f"--out {f}: is a regular file, not a directory"
    assert f.read_text() == "data"


def test_dir_where_a_fifo_is_is_refused(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    err = refusal(check_output_dir, fifo)
    assert err.reason == "is a FIFO, not a directory"
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_dir_where_a_socket_is_is_refused(tmp_path):
    sock = make_socket(tmp_path / "sock")
    assert refusal(check_output_dir, sock).reason == "is a socket, not a directory"


def test_dir_below_a_regular_file_is_refused(tmp_path):
    f = tmp_path / "f"
    f.write_text("data")
    err = refusal(check_output_dir, f / "sub" / "deeper")
    assert err.reason == f"{f} is not a directory"
    assert f.read_text() == "data"


def test_dir_name_longer_than_the_file_system_allows_is_refused(tmp_path):
    limit = name_max(tmp_path)
    ok = tmp_path / ("d" * limit)
    assert check_output_dir(ok) == ok and ok.is_dir()
    long = "d" * (limit + 1)
    err = refusal(check_output_dir, tmp_path / "a" / long / "b")
    assert f"longer than the file system's {limit} bytes" in err.reason
    assert long not in str(err.reason)  # the name is shortened
    assert f"({limit + 1} characters)" in err.reason
    assert not (tmp_path / "a" / long).exists()


def test_dir_name_counted_in_bytes(tmp_path):
    """``é`` is two bytes in UTF-8: half the limit in characters is already too long."""
    limit = name_max(tmp_path)
    name = "é" * (limit // 2 + 1)
    assert len(name) <= limit < len(os.fsencode(name))
    err = refusal(check_output_dir, tmp_path / "a" / name)
    assert f"{limit} bytes" in err.reason
    assert not (tmp_path / "a").exists()


@pytest.mark.parametrize("check, parts", [
    (check_output_dir, ("LONG",)), (check_output_dir, ("LONG", "sub")),
    (check_output_file, ("LONG", "out.json")),
], ids=["dir", "dir-below", "file-below"])
def test_too_long_name_directly_in_an_existing_directory_is_refused(tmp_path, check, parts):
    """The common case (``--out /tmp/<long name>``): the limit's own refusal is promised."""
    limit = name_max(tmp_path)
    long = "d" * (limit + 1)
    target = tmp_path.joinpath(*(long if p == "LONG" else p for p in parts))
    err = refusal(check, target)
    assert f"longer than the file system's {limit} bytes" in err.reason


def test_dir_that_cannot_be_created_is_refused(tmp_path):
    with tmpfs(tmp_path / "ro", "ro", "size=64k") as ro:
        err = refusal(check_output_dir, ro / "sub")
        assert err.reason == f"cannot create the directory: {os.strerror(errno.EROFS)}"
        assert not (ro / "sub").exists()


def test_dir_where_no_file_can_be_created_is_refused(tmp_path):
    """A read-only file system: the directory exists, the probe file cannot be made
    (what a mode check would miss under root, which ignores modes)."""
    with tmpfs(tmp_path / "ro", "ro", "size=64k") as ro:
        err = refusal(check_output_dir, ro)
        assert err.reason == f"cannot create files in {ro}: {os.strerror(errno.EROFS)}"


def test_dir_without_write_permission_is_refused(tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root ignores directory modes (the read-only tmpfs test covers the probe)")
    d = tmp_path / "locked"
    d.mkdir()
    d.chmod(0o500)
    try:
        err = refusal(check_output_dir, d)
        assert err.reason.startswith(f"cannot create files in {d}: ")
        assert os.strerror(errno.EACCES) in err.reason
    finally:
        d.chmod(0o700)


# ------------------------------------------------------ check_output_file ---

def test_file_parent_is_created_and_the_file_is_not(tmp_path):
    target = tmp_path / "a" / "b" / "out.json"
    assert check_output_file(target) == target
    assert target.parent.is_dir()
    assert os.listdir(target.parent) == []


def test_existing_regular_file_is_accepted_and_untouched(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("old")
    inode = target.stat().st_ino
    assert check_output_file(str(target)) == target
    assert target.read_text() == "old" and target.stat().st_ino == inode
    assert os.listdir(tmp_path) == ["out.json"]


def test_file_in_the_current_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert check_output_file("out.json") == Path("out.json")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("path", ["", ".", "..", "/", "a/.."])
def test_file_without_a_name_is_refused(path):
    err = refusal(check_output_file, path, "--report")
    assert err.reason == "is not a file name" and err.option == "--report"
    assert str(err).startswith("--report ")


def test_file_where_a_directory_is_is_refused(tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    err = refusal(check_output_file, d)
    assert str(err) == (f"--out {d}: is a directory, not a regular file "
                        "(an output is never written over one)")
    assert d.is_dir()


@pytest.mark.parametrize("kind", ["FIFO", "link to a FIFO", "socket"])
def test_file_where_a_fifo_or_socket_is_is_refused(tmp_path, kind):
    if kind == "socket":
        target = make_socket(tmp_path / "sock")
        expected = "a socket"
    else:
        fifo = tmp_path / "pipe"
        os.mkfifo(fifo)
        target = fifo
        if kind == "link to a FIFO":
            target = tmp_path / "link"
            target.symlink_to(fifo)
        expected = "a FIFO"
    mode = os.lstat(target).st_mode
    err = refusal(check_output_file, target)
    assert err.reason.startswith(f"is {expected}, not a regular file")
    assert os.lstat(target).st_mode == mode


def test_file_where_a_character_device_is_is_refused(tmp_path):
    if not stat.S_ISCHR(os.stat("/dev/null").st_mode):
        pytest.skip("/dev/null is not a character device here")
    link = tmp_path / "null"
    link.symlink_to("/dev/null")
    err = refusal(check_output_file, link)
    assert err.reason.startswith("is a character device, not a regular file")


def test_file_below_a_regular_file_is_refused(tmp_path):
    f = tmp_path / "f"
    f.write_text("data")
    err = refusal(check_output_file, f / "out.json")
    assert err.reason == f"{f} is not a directory"
    assert f.read_text() == "data"


def test_file_name_at_the_atomic_limit_is_accepted_and_writable(tmp_path):
    """The longest accepted name leaves room for the atomic write's temporary name:
    writing it really works."""
    limit = name_max(tmp_path)
    target = tmp_path / ("n" * (limit - TEMP_MARGIN))
    assert check_output_file(target) == target
    atomic_write_text(target, "fits")
    assert target.read_text() == "fits"
    assert os.listdir(tmp_path) == [target.name]


def test_file_name_one_byte_over_the_atomic_limit_is_refused(tmp_path):
    """One byte more is refused: its temporary name would exceed the limit (the write
    itself shows it)."""
    limit = name_max(tmp_path)
    n = limit - TEMP_MARGIN + 1
    target = tmp_path / ("n" * n)
    err = refusal(check_output_file, target)
    assert err.reason == (f"the name is longer than the file system allows "
                          f"({n} bytes; at most {limit - TEMP_MARGIN} here)")
    with pytest.raises(OSError) as info, atomic_path(target):
        pass
    assert info.value.errno == errno.ENAMETOOLONG
    assert os.listdir(tmp_path) == []


def test_file_name_counted_in_bytes(tmp_path):
    limit = name_max(tmp_path)
    most = limit - TEMP_MARGIN
    accepted = "é" * (most // 2) + "x" * (most % 2)
    assert len(os.fsencode(accepted)) == most
    assert check_output_file(tmp_path / accepted) == tmp_path / accepted
    refused = "é" * (most // 2 + 1)
    assert len(refused) < most < len(os.fsencode(refused))
    err = refusal(check_output_file, tmp_path / refused)
    assert f"({len(os.fsencode(refused))} bytes; at most {most} here)" in err.reason


def test_file_name_longer_than_any_name_is_refused(tmp_path):
    limit = name_max(tmp_path)
    err = refusal(check_output_file, tmp_path / ("z" * (limit + 50)))
    assert "longer than the file system allows" in err.reason


def test_file_in_a_long_directory_name_is_refused(tmp_path):
    limit = name_max(tmp_path)
    err = refusal(check_output_file, tmp_path / "a" / ("d" * (limit + 1)) / "out.json")
    assert f"longer than the file system's {limit} bytes" in err.reason
    assert not (tmp_path / "a").exists()


def test_file_on_a_read_only_file_system_is_refused(tmp_path):
    with tmpfs(tmp_path / "ro", "ro", "size=64k") as ro:
        err = refusal(check_output_file, ro / "out.json")
        assert err.reason == f"cannot create files in {ro}: {os.strerror(errno.EROFS)}"
        err = refusal(check_output_file, ro / "sub" / "out.json")
        assert err.reason == f"cannot create the directory: {os.strerror(errno.EROFS)}"


def test_file_check_leaves_no_probe_on_a_writable_tmpfs(tmp_path):
    with tmpfs(tmp_path / "rw", "size=64k") as rw:
        assert check_output_file(rw / "out.json") == rw / "out.json"
        assert os.listdir(rw) == []


# -------------------------------------------------------- OutputPathError ---

def test_error_message_and_attributes():
    err = OutputPathError("--out", Path("/x/y.json"), "is a FIFO")
    assert isinstance(err, ValueError)
    assert str(err) == "--out /x/y.json: is a FIFO"
    assert (err.option, err.path, err.reason) == ("--out", "/x/y.json", "is a FIFO")


def test_error_pickles():
    err = OutputPathError("--maps", "/a/b", "cannot create files in /a: Read-only file system")
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is OutputPathError
    assert (back.option, back.path, back.reason) == (err.option, err.path, err.reason)
    assert str(back) == str(err)


def test_error_short_path_in_full():
    path = "/p/" + "x" * 100
    assert str(OutputPathError("--out", path, "r")) == f"--out {path}: r"


def test_error_long_path_shortened_in_the_message():
    path = "/" + "p" * 999
    err = OutputPathError("--out", path, "the reason")
    text = str(err)
    assert path not in text
    assert len(text) < 300
    assert text.startswith("--out /ppp")
    assert "(1000 characters)" in text
    assert text.endswith(": the reason")
    assert err.path == path  # the attribute keeps the whole path


def test_refusal_of_a_long_path_is_shortened(tmp_path):
    """Through a check: a deep missing path below a regular file."""
    f = tmp_path / "f"
    f.write_text("x")
    deep = f.joinpath(*["segment" * 5] * 20)
    err = refusal(check_output_dir, deep)
    assert str(deep) not in str(err)
    assert f"({len(str(deep))} characters)" in str(err)
    assert err.path == str(deep)


# ------------------------------------------------------ describe_os_error ---

def test_describe_names_the_file_and_the_reason():
    exc = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "/x/y")
    assert describe_os_error(exc) == f"cannot write /x/y: {os.strerror(errno.ENOSPC)}"


def test_describe_without_a_file():
    exc = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert describe_os_error(exc) == f"I/O error: {os.strerror(errno.ENOSPC)}"


def test_describe_without_strerror_names_the_errno():
    assert describe_os_error(OSError(errno.EIO, None)) == "I/O error: EIO"


def test_describe_without_errno_is_still_one_nonempty_line():
    text = describe_os_error(OSError("no errno"))
    assert text.startswith("I/O error: ") and len(text) > len("I/O error: ")
    assert "\n" not in text


def test_describe_a_real_error(tmp_path):
    target = tmp_path / "missing" / "out.txt"
    with pytest.raises(OSError) as info:
        open(target, "w")
    assert describe_os_error(info.value) == \
        f"cannot write {target}: {os.strerror(errno.ENOENT)}"


def test_describe_shortens_a_long_file_name():
    name = "/" + "q" * 499
    text = describe_os_error(OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), name))
    assert name not in text and "(500 characters)" in text
    assert text.startswith("cannot write /qqq")
    assert text.endswith(f": {os.strerror(errno.ENOSPC)}")
    assert len(text) < 300 and "\n" not in text
