"""Inputs without a bound, through the real command line (issue 19, items 3 and 8).

Every hostile input is refused in one line, exit status 2, within seconds,
naming what is wrong: a FIFO or a device as ``--config`` is never opened (a
FIFO would block for ever, ``/dev/zero`` would be read until the kernel kills
the process), a file above ``MAX_CONFIG_BYTES`` is not read, a byte-order mark
is named, a long value is cut in the line, a 5001-digit integer and Unicode
digits are refused, a derived-parameter refusal names the key the user wrote,
and a wrong ``HSC_VERIFY_MODELS`` is named as such. Devices are stood in by
nodes of the same kind in a temporary directory (a FIFO; a character device
1:5, the kernel's ``zero``, made with mknod as root).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from hsc_verify.config import MAX_CONFIG_BYTES, MAX_SHOWN
from tests.hsc_verify.faults.conftest import hsc, mknod_or_skip, refused

pytestmark = pytest.mark.timeout(120)

#: A refusal of an input comes at once: no run, no read of a whole device, s.
PROMPT_S = 20.0


def test_a_fifo_as_config_does_not_block(tmp_path: Path) -> None:
    fifo = tmp_path / "c.toml"
    os.mkfifo(fifo)
    o = hsc("simulate", "--config", fifo, timeout=60)
    refused(o, "--config", "is a FIFO", "only regular files are read")
    assert o.seconds < PROMPT_S


def test_a_zero_device_as_config_is_not_read(tmp_path: Path) -> None:
    zero = mknod_or_skip(tmp_path / "zero", 1, 5)
    o = hsc("simulate", "--config", zero, timeout=60)
    refused(o, "--config", "is a character device")
    assert o.seconds < PROMPT_S


def test_a_config_above_the_limit_is_not_read(tmp_path: Path) -> None:
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * MAX_CONFIG_BYTES + "\n")
    o = hsc("simulate", "--config", big)
    refused(o, "--config", f"{big.stat().st_size} bytes",
            f"above the limit of {MAX_CONFIG_BYTES} bytes")


def test_a_config_at_the_limit_is_read(tmp_path: Path) -> None:
    """The bound is ``<=``: a comment-padded file of exactly the limit is a configuration."""
    ok = tmp_path / "ok.toml"
    head = "[human]\nw_R = 0.3\n"
    ok.write_text(head + "#" * (MAX_CONFIG_BYTES - len(head) - 1) + "\n")
    assert ok.stat().st_size == MAX_CONFIG_BYTES
    o = hsc("simulate", "--config", ok, "--json", timeout=120)
    assert o.status == 0, o.lines
    assert '"w_hr": 0.3' in o.stdout


def test_a_byte_order_mark_is_named(tmp_path: Path) -> None:
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf[human]\nw_R = 0.3\n")
    o = hsc("simulate", "--config", bom)
    refused(o, "--config", "byte-order mark (BOM)", "without BOM")


def test_a_value_of_100000_characters_is_cut_in_the_line() -> None:
    o = hsc("simulate", "--set", "human.w_R=" + "1" * 100_000)
    refused(o, "human.w_R", "(100000 characters)")
    assert len(o.first) < 2 * MAX_SHOWN + 100


def test_a_5001_digit_integer_is_one_line() -> None:
    o = hsc("simulate", "--set", "human.w_R=1" + "0" * 5000)
    refused(o, "human.w_R", "(5001 characters)", "too many digits")


@pytest.mark.parametrize("digits", ["０.５", "٠.٥"], ids=["fullwidth", "arabic-indic"])
def test_unicode_digits_are_refused_like_set_refuses_them(digits: str) -> None:
    o = hsc("simulate", "--w-hr", digits)
    refused(o, "--w-hr", "ASCII digits")
    o = hsc("simulate", "--set", f"human.w_R={digits}")
    refused(o, "human.w_R")


def test_a_derived_parameter_refusal_names_the_key() -> None:
    o = hsc("simulate", "--set", "modes.active_safety=1e6")
    refused(o, "modes.active_safety = 1000000.0", "k_A")
    assert o.first.startswith("hsc-verify: error: modes.active_safety")


def test_a_wrong_models_directory_is_named() -> None:
    o = hsc("simulate", env={"HSC_VERIFY_MODELS": "/nonexistent"})
    refused(o, "HSC_VERIFY_MODELS = '/nonexistent'", "is not a directory")
    assert "--config" not in o.first


def test_an_ascii_terminal_runs_simulate() -> None:
    o = hsc("simulate", timeout=120, env={"PYTHONIOENCODING": "ascii"})
    assert o.status == 0, o.lines
    o.stdout.encode("ascii")  # what was printed could be printed
