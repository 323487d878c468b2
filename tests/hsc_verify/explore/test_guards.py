"""Tests of :mod:`hsc_verify.explore.guards`: the ``Host`` guard and loopback addresses.

Oracle: the module docstring's rule (DNS rebinding): a loopback server answers
only loopback addresses and ``localhost``; one bound to another address
answers any IP address, ``localhost`` and its own names, never another name.
"""

from __future__ import annotations

import pytest

from hsc_verify.explore.guards import host_header_allowed, is_loopback


@pytest.mark.parametrize(("host", "loop"), [("127.0.0.1", True), ("::1", True),
                                            ("localhost", True), ("0.0.0.0", False),
                                            ("192.0.2.7", False)])
def test_loopback_hosts(host: str, loop: bool) -> None:
    assert is_loopback(host) is loop


@pytest.mark.parametrize(("host", "allowed"), [
    (None, True), ("127.0.0.1:8000", True), ("localhost:8000", True), ("LOCALHOST", True),
    ("[::1]:8000", True), ("127.5.6.7", True), ("app.localhost:1", True),
    ("evil.example:8000", False), ("127.0.0.1.evil.example", False), ("10.0.0.1:80", False),
    ("", False), ("[::1", False)])
def test_host_header_rule(host: str | None, allowed: bool) -> None:
    assert host_header_allowed(host) is allowed


@pytest.mark.parametrize(("host", "allowed"), [
    ("192.0.2.7:8050", True), ("10.1.2.3", True), ("[2001:db8::1]:80", True),
    ("localhost:8050", True), ("workstation", True), ("WorkStation.", True),
    ("lab-pc", True), ("evil.example", False), ("workstation.evil.example", False),
    (None, True)])
def test_the_guard_of_a_non_loopback_server(host: str | None, allowed: bool) -> None:
    """Bound to a LAN address, the server answers any IP address, localhost and its own
    names (here ``workstation`` and ``lab-pc``), never another name."""
    assert host_header_allowed(host, {"workstation", "lab-pc"}) is allowed
