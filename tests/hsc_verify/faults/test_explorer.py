"""The explorer's limits through the real command (issue 19, items 1, 7 and 8).

``hsc-verify explore`` is started as a user starts it (its own session, the
group reaped) and met as a careless or hostile client would: more maps than
it computes at once (HTTP 503 with ``Retry-After``), clients that drop their
map requests (the maps are cancelled), an HTTP/0.9 request line, two
``Host`` headers, Unicode digits, and a server bound to every address (the
guard is kept, and said so). The read timeout of the head (10 s by default)
and the run queue are measured with small limits in
``tests/hsc_verify/explore/test_limits.py``; the signals and SIGKILL of the
command in ``tests/hsc_verify/explore/test_command.py``.
"""

from __future__ import annotations

import json
import re
import socket
import subprocess
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from typing import Any

import pytest

from hsc_verify.explore.limits import BACKLOG
from hsc_verify.explore.mapjobs import ABANDON_AFTER_S, MAX_MAP_JOBS
from tests.hsc_verify.faults.conftest import CLI
from tests.processes import listen_backlog, spawned

pytestmark = pytest.mark.timeout(120)


class Served:
    """A running ``explore`` command: its process, host and port."""

    def __init__(self, proc: subprocess.Popen[str], host: str, port: int) -> None:
        self.proc, self.host, self.port = proc, host, port

    def raw(self, request: bytes) -> tuple[str, dict[str, str], bytes]:
        """Send ``request`` on a new connection; read the whole answer."""
        with socket.create_connection((self.host, self.port), timeout=30) as s:
            s.sendall(request)
            data = b""
            while chunk := s.recv(65536):
                data += chunk
        head, _, body = data.partition(b"\r\n\r\n")
        lines = head.decode("iso-8859-1").split("\r\n")
        return lines[0], dict(ln.split(": ", 1) for ln in lines[1:]), body

    def get(self, path: str, host: str | None = None) -> tuple[int, Any]:
        req = urllib.request.Request(f"http://{self.host}:{self.port}{path}",
                                     headers={} if host is None else {"Host": host})
        try:
            with urllib.request.urlopen(req, timeout=60) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as exc:
            return exc.code, json.loads(exc.read())


def _start(*args: str) -> Iterator[tuple[Served, str]]:
    if not CLI.exists():
        pytest.skip(f"console script {CLI} is not installed (pip install -e .)")
    with spawned([CLI, "explore", "--no-browser", "--port", "0", "--jobs", "1", *args],
                 stdout=-1, stderr=-1) as proc:
        line = proc.stdout.readline()
        m = re.search(r"http://([^/]+):(\d+)/", line)
        assert m, (line, proc.stderr.read() if proc.poll() is not None else "")
        host = m.group(1).strip("[]")
        yield Served(proc, "127.0.0.1" if host == "0.0.0.0" else host, int(m.group(2))), line


@pytest.fixture(scope="module")
def served() -> Iterator[Served]:
    for s, _ in _start():
        yield s


def test_maps_beyond_the_limit_are_503_and_dropped_maps_are_cancelled(served: Served) -> None:
    asked = [("neutral", 41), ("assistive", 41), ("active_safety", 41), ("neutral", 21)]
    assert len(asked) == MAX_MAP_JOBS
    conns = []
    try:
        for mode, grid in asked:  # four clients wait for four maps
            s = socket.create_connection((served.host, served.port), timeout=30)
            s.sendall(f"GET /api/map?mode={mode}&grid={grid} HTTP/1.0\r\n\r\n".encode())
            conns.append(s)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            states = [served.get(f"/api/map/progress?mode={m}&grid={g}")[1]["state"]
                      for m, g in asked]
            if states == ["running"] * len(asked):
                break
            time.sleep(0.2)
        assert states == ["running"] * len(asked), states
        status, headers, body = served.raw(b"GET /api/map?mode=assistive&grid=21 HTTP/1.0"
                                           b"\r\n\r\n")
        assert status.endswith("503 Service Unavailable"), status
        assert int(headers["Retry-After"]) > 0
        assert json.loads(body)["error"].startswith(f"{MAX_MAP_JOBS} maps are being computed")
    finally:
        for s in conns:  # the clients go away
            s.close()
    time.sleep(ABANDON_AFTER_S + 1.5)  # a poll (0.25 s), the grace, one tick
    states = [served.get(f"/api/map/progress?mode={m}&grid={g}")[1] for m, g in asked]
    assert [s["state"] for s in states] == ["cancelled"] * len(asked), states
    assert all(s["done"] < s["total"] for s in states), states
    # a new map can start now
    status, _, _ = served.raw(b"GET /api/map/progress?mode=assistive&grid=21 HTTP/1.0\r\n\r\n")
    assert status.endswith("200 OK")


def test_http_0_9_is_answered_400_at_once(served: Served) -> None:
    t0 = time.monotonic()
    status, _, body = served.raw(b"GET /\r\n")
    assert time.monotonic() - t0 < 2.0
    assert status.startswith("HTTP/1.0 400"), status
    assert "HTTP/0.9 is not served" in json.loads(body)["error"]


def test_two_host_headers_are_400(served: Served) -> None:
    status, _, body = served.raw(b"GET /api/info HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                                 b"Host: evil.example\r\n\r\n")
    assert status.startswith("HTTP/1.0 400"), status
    assert json.loads(body)["error"] == "2 Host headers: a request has at most one"


@pytest.mark.parametrize("digits", ["%EF%BC%90.5", "0.%D9%A5"], ids=["fullwidth", "arabic"])
def test_unicode_digits_are_400(served: Served, digits: str) -> None:
    code, obj = served.get(f"/api/simulate?mode=neutral&w_hr={digits}&w_ar=0.8")
    assert code == 400 and "ASCII digits only" in obj["error"], obj


def test_the_backlog_suits_a_browser(served: Served) -> None:
    assert listen_backlog(served.port) == BACKLOG == 64


def test_every_address_keeps_a_guard_and_says_so() -> None:
    """``--host 0.0.0.0``: one warning line naming the guard; a foreign name is 403,
    an address literal and localhost are answered."""
    for s, _ in _start("--host", "0.0.0.0"):
        code, obj = s.get("/api/info", host="evil.example")
        assert code == 403 and "not a name of this server" in obj["error"], obj
        assert s.get("/api/info", host=f"127.0.0.1:{s.port}")[0] == 200
        assert s.get("/api/info", host="localhost")[0] == 200
        s.proc.terminate()
        _, err = s.proc.communicate(timeout=60)
        lines = err.splitlines()
        assert lines[0].startswith("hsc-verify explore: warning: 0.0.0.0 is not a loopback "
                                   "address: anyone who can reach it can use this server "
                                   "(Host guard: only an IP address, localhost"), lines
        assert lines[-1] == "hsc-verify explore: stopped" and s.proc.returncode == 0
