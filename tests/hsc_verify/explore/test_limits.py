"""The explorer's bounds (issue 19, item 7): servers with small :class:`Limits`, in
this process, talked to over raw sockets where a browser would not behave.

Oracles: the module docstring of :mod:`hsc_verify.explore.limits` and of
:mod:`hsc_verify.explore.mapjobs` (503 with ``Retry-After`` when the map jobs
or the run queue are full; a map whose only waiter disconnected is cancelled
after its grace; the head read within ``head_timeout``; HTTP/0.9 and two
``Host`` headers refused with 400; a backlog of 64).
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Iterator

import pytest

from hsc_verify.config import load_config
from hsc_verify.explore.limits import BACKLOG, Limits
from hsc_verify.explore.queries import MapQuery
from hsc_verify.explore.server import make_server
from tests.hsc_verify.explore.conftest import Running, get
from tests.processes import listen_backlog


@pytest.fixture
def small() -> Iterator[Running]:
    """An in-process server (one thread of work) with tight bounds."""
    limits = Limits(head_timeout=0.5, io_timeout=5, max_map_jobs=1, max_waiting_runs=0,
                    abandon_after=0.5)
    srv = Running(make_server(load_config(), "127.0.0.1", 0, jobs=0, quiet=True,
                              limits=limits))
    try:
        yield srv
    finally:
        srv.close()


def _connect(srv: Running) -> socket.socket:
    host, port = srv.server.server_address[:2]
    return socket.create_connection((host, port), timeout=10)


def _answer(sock: socket.socket) -> tuple[str, dict[str, str], bytes]:
    """Read a whole answer (the server closes the connection after it)."""
    data = b""
    while chunk := sock.recv(65536):
        data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    lines = head.decode("iso-8859-1").split("\r\n")
    headers = dict(line.split(": ", 1) for line in lines[1:])
    return lines[0], headers, body


def _raw(srv: Running, request: bytes) -> tuple[str, dict[str, str], bytes]:
    with _connect(srv) as s:
        s.sendall(request)
        return _answer(s)


def _wait_for(cond: object, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if cond():  # type: ignore[operator]
            return True
        time.sleep(0.05)
    return bool(cond())  # type: ignore[operator]


def test_a_second_map_while_the_jobs_are_full_is_503_with_retry_after(small: Running) -> None:
    job = small.server.maps.job(MapQuery("neutral", 41))  # the one job allowed, computing
    assert job.state == "running"
    status, headers, body = _raw(small, b"GET /api/map?mode=assistive&grid=11 HTTP/1.0\r\n\r\n")
    assert status.startswith("HTTP/1.0 503"), status
    assert headers["Retry-After"] == "5"
    line = json.loads(body)["error"]
    assert line.startswith("1 maps are being computed, at most 1 at once"), line
    # asking for the map being computed is not refused (its progress here)
    code, obj = get(small.url + "api/map/progress?mode=neutral&grid=41")
    assert code == 200 and obj["state"] == "running"


def test_a_map_is_cancelled_when_its_only_client_disconnects(small: Running) -> None:
    q = MapQuery("neutral", 41)
    job = small.server.maps.job(q)  # started ahead: no waiter yet, so kept as it is
    with _connect(small) as s:
        s.sendall(b"GET /api/map?mode=neutral&grid=41 HTTP/1.0\r\n\r\n")
        assert _wait_for(lambda: job.waiters == 1, 10), "the request never waited"
        time.sleep(1.0)  # longer than the grace: with its waiter there, it keeps computing
        assert job.state == "running"
    # the client is gone: detached within a poll (0.25 s), cancelled after the grace (0.5 s)
    assert _wait_for(lambda: job.state == "cancelled", 5), job.progress()
    assert job.waiters == 0
    done = job.progress()["done"]
    time.sleep(0.6)  # no further chunk runs (one in flight may finish)
    assert job.progress()["done"] <= done + 6
    assert job.progress()["done"] < job.progress()["total"]
    # asking again starts it anew
    assert small.server.maps.job(q) is not job


def test_a_run_beyond_the_queue_is_503(small: Running) -> None:
    """One worker thread, no waiting room: with the worker held and one run waiting
    for it, a third request is refused at once."""
    hold = threading.Event()
    small.server.pool.submit(hold.wait, 30)  # the one worker thread is busy
    first: list[tuple[int, object]] = []
    t = threading.Thread(target=lambda: first.append(
        get(small.url + "api/simulate?mode=neutral&w_hr=0.2&w_ar=0.8")))
    t.start()
    try:
        time.sleep(1.0)  # the first run is now waiting for the worker
        t0 = time.monotonic()
        status, headers, body = _raw(
            small, b"GET /api/simulate?mode=neutral&w_hr=0.3&w_ar=0.8 HTTP/1.0\r\n\r\n")
        assert time.monotonic() - t0 < 2.0
        assert status.startswith("HTTP/1.0 503"), status
        assert headers["Retry-After"] == "2"
        assert json.loads(body)["error"].startswith("1 runs are already running or waiting")
    finally:
        hold.set()
        t.join(120)
    assert first and first[0][0] == 200, first


def test_a_request_line_that_does_not_arrive_is_closed(small: Running) -> None:
    with _connect(small) as s:
        s.sendall(b"GET /api/inf")  # and nothing more
        t0 = time.monotonic()
        assert s.recv(1024) == b""  # closed, no answer
        assert 0.3 < time.monotonic() - t0 < 3.0


def test_headers_that_do_not_end_are_408(small: Running) -> None:
    with _connect(small) as s:
        s.sendall(b"GET /api/info HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # no blank line
        t0 = time.monotonic()
        status, _, body = _answer(s)
        assert 0.3 < time.monotonic() - t0 < 3.0
    assert status.startswith("HTTP/1.0 408"), status
    assert "did not end within 0.5 s" in json.loads(body)["error"]


def test_a_slow_client_cannot_extend_the_head_by_trickling(small: Running) -> None:
    """A byte every 0.2 s: the deadline is from the connection on, not per read."""
    with _connect(small) as s:
        t0 = time.monotonic()
        try:
            for b in b"GET /api/info HTTP/1.1\r\nX-Slow: aaaaaaaaaaaaaaaaaaaaaaaa":
                s.sendall(bytes([b]))
                time.sleep(0.2)
        except (BrokenPipeError, ConnectionResetError):
            pass
        assert time.monotonic() - t0 < 0.5 + 0.2 * 60
        s.settimeout(5)
        try:
            data = s.recv(65536)
        except ConnectionResetError:
            data = b""
    assert data == b"" or data.startswith(b"HTTP/1.0 408"), data[:80]


def test_http_0_9_is_400_at_once(small: Running) -> None:
    t0 = time.monotonic()
    status, _, body = _raw(small, b"GET /\r\n")
    assert time.monotonic() - t0 < 0.4  # not the head timeout
    assert status.startswith("HTTP/1.0 400"), status
    assert "has no HTTP version (HTTP/0.9 is not served" in json.loads(body)["error"]


def test_two_host_headers_are_400(small: Running) -> None:
    status, _, body = _raw(small, b"GET /api/info HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                                  b"Host: evil.example\r\n\r\n")
    assert status.startswith("HTTP/1.0 400"), status
    assert json.loads(body)["error"] == "2 Host headers: a request has at most one"
    status, _, body = _raw(small, b"GET /api/info HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
    assert status.startswith("HTTP/1.0 200"), status


def test_the_listen_backlog_is_the_documented_one(small: Running) -> None:
    assert BACKLOG == 64 and small.server.request_queue_size == BACKLOG
    assert listen_backlog(small.server.server_address[1]) == BACKLOG


def test_limits_are_checked() -> None:
    for bad in ({"head_timeout": 0}, {"io_timeout": -1}, {"backlog": 0},
                {"max_map_jobs": 0}, {"max_waiting_runs": -1}, {"abandon_after": -1}):
        with pytest.raises(ValueError):
            Limits(**bad)
