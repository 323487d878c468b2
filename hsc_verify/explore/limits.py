"""The bounds of one explorer server (:class:`Limits`), so that a stuck or
greedy client cannot hold the server:

- work: at most :data:`~hsc_verify.explore.mapjobs.MAX_MAP_JOBS` maps
  computing and :data:`~hsc_verify.explore.workers.MAX_WAITING_RUNS` runs
  waiting for a worker; past that, HTTP 503 with one line and
  ``Retry-After`` (s). A map no one waits for any more is cancelled, and so
  is a run still queued when its client disconnects
  (:mod:`hsc_verify.explore.mapjobs` gives the rule).
- connections: a listen backlog of 64 (a browser opens several connections
  at once; the standard library's default is 5); the request line and
  headers must arrive within :data:`HEAD_TIMEOUT_S` of the connection (a
  connection that sent nothing, or part of its request line, is closed; one
  whose headers do not end gets HTTP 408), and any other read or write may
  block at most :data:`IO_TIMEOUT_S`. An HTTP/0.9 request line (``GET /``,
  no version) is refused at once with HTTP 400 (there would be no headers
  to wait for, and no way to send a status), and so is a request with more
  than one ``Host`` header.

A connection's reads go through :class:`BoundedReader`, which enforces both
timeouts; :func:`client_closed` tells a waiting request that its client left.
"""

from __future__ import annotations

import io
import select
import socket
import time
from dataclasses import dataclass
from typing import Any

from .mapjobs import ABANDON_AFTER_S, MAX_MAP_JOBS
from .workers import MAX_WAITING_RUNS

__all__ = ["BACKLOG", "HEAD_TIMEOUT_S", "IO_TIMEOUT_S", "BoundedReader", "Limits",
           "client_closed"]

#: Longest the request line and headers may take to arrive, from the connection on, s.
HEAD_TIMEOUT_S = 10.0
#: Longest any other read or write of a connection may block, s.
IO_TIMEOUT_S = 30.0
#: Listen backlog (the standard library's default is 5).
BACKLOG = 64


@dataclass(frozen=True)
class Limits:
    """The bounds of one server (module docstring).

    Parameters
    ----------
    head_timeout
        The request line and headers must arrive within this many seconds
        of the connection.
    io_timeout
        Longest any other read or write of a connection may block, s.
    backlog
        Listen backlog (connections accepted by the kernel, not yet served).
    max_map_jobs
        Maps computed at once (:class:`~hsc_verify.explore.mapjobs.MapStore`).
    max_waiting_runs
        Runs that may wait for a worker beyond one per worker
        (:class:`~hsc_verify.explore.workers.WorkerPool`).
    abandon_after
        Grace of a map whose last waiter disconnected, s.
    """

    head_timeout: float = HEAD_TIMEOUT_S
    io_timeout: float = IO_TIMEOUT_S
    backlog: int = BACKLOG
    max_map_jobs: int = MAX_MAP_JOBS
    max_waiting_runs: int = MAX_WAITING_RUNS
    abandon_after: float = ABANDON_AFTER_S

    def __post_init__(self) -> None:
        for name in ("head_timeout", "io_timeout"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} = {getattr(self, name)!r}: must be > 0")
        for name, lo in (("backlog", 1), ("max_map_jobs", 1), ("max_waiting_runs", 0)):
            if getattr(self, name) < lo:
                raise ValueError(f"{name} = {getattr(self, name)!r}: must be >= {lo}")
        if self.abandon_after < 0:
            raise ValueError(f"abandon_after = {self.abandon_after!r}: must be >= 0")


class BoundedReader(io.RawIOBase):
    """A connection's reads: each blocks at most ``io_timeout`` s, and none past
    ``deadline`` (a :func:`time.monotonic` time, or None) while the head is read."""

    def __init__(self, sock: socket.socket, io_timeout: float) -> None:
        super().__init__()
        self.sock = sock
        self.io_timeout = io_timeout
        self.deadline: float | None = None
        self.received = 0  # bytes read since the deadline was set
        self.timed_out = False

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: Any) -> int:
        timeout = self.io_timeout
        if self.deadline is not None:
            timeout = min(timeout, self.deadline - time.monotonic())
            if timeout <= 0:
                self.timed_out = True
                raise TimeoutError("the request's head did not arrive in time")
        self.sock.settimeout(timeout)
        try:
            n = self.sock.recv_into(buffer)
        except TimeoutError:
            self.timed_out = True
            raise
        self.received += n
        return n


def client_closed(sock: socket.socket) -> bool:
    """True when the peer of ``sock`` closed (or half-closed) the connection; never blocks."""
    try:
        if hasattr(select, "poll"):
            poller = select.poll()
            poller.register(sock, select.POLLIN)
            readable = bool(poller.poll(0))
        else:  # pragma: no cover - not on Linux
            readable = bool(select.select([sock], [], [], 0)[0])
        if not readable:
            return False
        return sock.recv(1, socket.MSG_PEEK) == b""
    except (OSError, ValueError):  # reset, or already closed
        return True
