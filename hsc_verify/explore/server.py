"""``hsc-verify explore``: the explorer's HTTP server (stdlib, threaded) and its command.

Routes (all ``GET``; every answer of ``/api/`` is one JSON object):

- ``/``: the page; ``/static/app.js``, ``/static/style.css``; and
  ``/static/plotly.min.js``, Plotly.js (MIT) as the ``plotly`` Python package
  ships it, so the page needs no network.
- ``/api/info``: the modes, solvers, plants and policies (with their
  labels), the configuration's defaults, the map grids offered.
- ``/api/simulate?mode=M&w_hr=X&w_ar=Y[&solver=S][&plant=P][&policy=Q][&seed=N]``:
  exactly the object of ``hsc-verify simulate --json`` for that run
  (:func:`hsc_verify.api.simulate_json`), plus ``series`` (the time
  histories, :func:`~hsc_verify.explore.workers.run_series`) and ``scene``
  (obstacle, collision zone, interaction class, policy label).
- ``/api/map?mode=M&grid=N``: the convention map (every variable of
  :data:`~hsc_verify.maps.dataset.MAP_VARIABLES` per cell, among them
  J_coop, J_comp and collision, and the interaction class), computed once
  per server and then served from memory; the request waits for it.
- ``/api/map/progress?mode=M&grid=N``: runs done of that map so far.

A refused query is HTTP 400 with ``{"error": line}`` (the command line's
rules, :mod:`hsc_verify.explore.queries`), a failed solve HTTP 422 with the
solver's line, anything unexpected HTTP 500 with one line; the server logs
one line on stderr for each, and never sends a traceback. So is every
refusal of the HTTP layer (a malformed request line, a method other than
GET: the standard library's HTML error pages are replaced by that JSON
line). Runs and maps go to a pool of worker processes
(:mod:`hsc_verify.explore.workers`), so concurrent requests are served side
by side.

Bounds (:class:`Limits`), so that a stuck or greedy client cannot hold the
server:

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

The ``Host`` guard (DNS rebinding: a page of another site makes the browser
reach this server under the site's own name, which the ``Host`` header then
carries). A server bound to loopback answers only ``Host`` values that are
loopback addresses or ``localhost`` (any port), and requests without the
header. A server bound to another address (``--host 0.0.0.0``, a LAN
address) keeps a guard instead of dropping it: it answers a ``Host`` that is
an IP address (any: a rebinding page cannot bring an address literal, as
its origin would then be that address, not its own site), ``localhost``,
this machine's name (:func:`socket.gethostname`) or the name given to
``--host``; every other name is refused with HTTP 403 and one line. The
command warns, in one line on stderr, that such a server is open to anyone
who can reach it, and names the guard.

Signals: the command handles SIGINT (Ctrl-C) and SIGTERM itself, whatever it
inherited (:func:`hsc_verify.util.signals.handle_stop_signals`; a server
started from a background shell inherits SIGINT ignored), stops serving,
cancels the queued work, lets the running tasks finish (a second signal
stops without waiting for them), stops the workers, prints ``hsc-verify
explore: stopped`` last on stderr and exits with status 0. The workers die
with the server even when it is killed with SIGKILL
(:mod:`hsc_verify.explore.workers`).
"""

from __future__ import annotations

import argparse
import importlib.resources
import importlib.util
import io
import ipaddress
import json
import os
import select
import socket
import sys
import threading
import time
import webbrowser
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from .._version import __version__
from ..adapt.policies import POLICY_LABELS, POLICY_NAMES
from ..api import PLANTS
from ..config import MAX_GRID, Config, ConfigError
from ..maps.conventions import CLASSES
from ..params import MODES
from ..solvers.registry import solver_names
from ..util.signals import stop_signals_handled
from .mapjobs import ABANDON_AFTER_S, MAX_MAP_JOBS, MapStore
from .queries import QueryError, parse_map, parse_progress, parse_simulate
from .workers import MAX_WAITING_RUNS, Busy, WorkerPool

__all__ = ["BACKLOG", "GRIDS", "HEAD_TIMEOUT_S", "IO_TIMEOUT_S", "ExploreServer", "Limits",
           "allowed_host_names", "explore_command", "host_header_allowed", "is_loopback",
           "make_server", "plotly_js_path"]

#: The map grids the page offers: coarse first, refined on request.
GRIDS: tuple[int, ...] = (11, 21, 41)
#: Longest the request line and headers may take to arrive, from the connection on, s.
HEAD_TIMEOUT_S = 10.0
#: Longest any other read or write of a connection may block, s.
IO_TIMEOUT_S = 30.0
#: Listen backlog (the standard library's default is 5).
BACKLOG = 64
#: Poll period of a waiting request's check on its client, s.
_CLIENT_POLL_S = 0.25
#: Status of each worker outcome (see :mod:`hsc_verify.explore.workers`).
_STATUS: Mapping[str, HTTPStatus] = {
    "solver": HTTPStatus.UNPROCESSABLE_ENTITY,
    "config": HTTPStatus.BAD_REQUEST,
    "internal": HTTPStatus.INTERNAL_SERVER_ERROR,
}
#: The page's own files: URL path -> (file under static/, content type).
_STATIC: Mapping[str, tuple[str, str]] = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/static/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/static/style.css": ("style.css", "text/css; charset=utf-8"),
}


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


def plotly_js_path() -> Path | None:
    """``plotly.min.js`` of the installed ``plotly`` package (not imported), or None."""
    spec = importlib.util.find_spec("plotly")
    if spec is None or not spec.submodule_search_locations:
        return None
    for root in spec.submodule_search_locations:
        path = Path(root) / "package_data" / "plotly.min.js"
        if path.is_file():
            return path
    return None


def is_loopback(host: str) -> bool:
    """True when every address ``host`` names is a loopback address."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    return bool(infos) and all(ipaddress.ip_address(i[4][0]).is_loopback for i in infos)


def _normal_name(name: str) -> str:
    return name.strip().rstrip(".").lower()


def allowed_host_names(host: str) -> frozenset[str]:
    """The names a server bound to the non-loopback ``host`` answers to, besides
    IP addresses and ``localhost``: this machine's name and ``host`` (lower case).

    Parameters
    ----------
    host
        The address or name given to ``--host``.
    """
    names = {_normal_name(socket.gethostname()), _normal_name(host)}
    return frozenset(n for n in names if n)


def host_header_allowed(host_header: str | None,
                        names: Collection[str] | None = None) -> bool:
    """True when the server answers a request with this ``Host`` header (module docstring).

    A page on another site can make the browser send requests to this
    server under its own domain name (DNS rebinding); the ``Host`` header
    then carries that name. A request without the header (HTTP/1.0) is
    answered.

    Parameters
    ----------
    host_header
        The header's value, or None when the request has none.
    names
        None for a server bound to loopback: only loopback addresses and
        ``localhost`` (any port) are answered. For a server bound to another
        address, the names it answers to besides any IP address and
        ``localhost`` (:func:`allowed_host_names`; compared in lower case,
        without a trailing dot).
    """
    if host_header is None:
        return True
    try:
        name = urlsplit("//" + host_header.strip()).hostname
    except ValueError:  # e.g. an unclosed IPv6 bracket
        return False
    if not name:
        return False
    name = _normal_name(name)
    if name == "localhost" or name.endswith(".localhost"):
        return True
    try:
        address = ipaddress.ip_address(name)
    except ValueError:
        return names is not None and name in {_normal_name(n) for n in names}
    return names is not None or address.is_loopback


def _guard_text(names: Collection[str]) -> str:
    """The open server's guard, for its warning and its 403 line."""
    return "an IP address, localhost" + "".join(f", {n}" for n in sorted(names))


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


class ExploreServer(ThreadingHTTPServer):
    """The explorer's threaded HTTP server.

    Parameters
    ----------
    address
        ``(host, port)``; port 0 picks a free one (see ``server_port``).
    cfg
        The configuration of every run and map.
    pool
        The workers (owned by the caller, who shuts it down).
    quiet
        Log only failures of the server itself, not refused or failed requests.
    info
        Extra entries of ``/api/info`` (e.g. the configuration's name).
    limits
        The bounds of connections and maps (:class:`Limits`; those of the
        runs are the pool's).
    """

    daemon_threads = True
    allow_reuse_address = True
    request_queue_size = BACKLOG

    def __init__(self, address: tuple[str, int], cfg: Config, pool: WorkerPool,
                 quiet: bool = False, info: Mapping[str, Any] | None = None,
                 limits: Limits | None = None) -> None:
        if ":" in address[0]:
            self.address_family = socket.AF_INET6
        self.limits = limits or Limits()
        self.request_queue_size = self.limits.backlog
        self.cfg = cfg
        self.pool = pool
        self.maps = MapStore(pool, self.limits.max_map_jobs, self.limits.abandon_after)
        self.quiet = quiet
        self.static = {path: (_read_static(name), ctype)
                       for path, (name, ctype) in _STATIC.items()}
        js = plotly_js_path()
        self.plotly_js = None if js is None else js.read_bytes()
        self.info = self._info(dict(info or {}))
        #: None when bound to loopback (only loopback Host values are answered), else the
        #: names answered besides IP addresses and localhost (the guard against DNS rebinding)
        self.host_names: frozenset[str] | None = (
            None if is_loopback(address[0]) else allowed_host_names(address[0]))
        self._log_lock = threading.Lock()
        self._log_closed = False
        super().__init__(address, _Handler)

    @property
    def url(self) -> str:
        """The page's address."""
        host, port = self.server_address[:2]
        host = f"[{host}]" if ":" in str(host) else host
        return f"http://{host}:{port}/"

    def log(self, line: str) -> None:
        """One line on stderr (none once :meth:`log_last` has written its line)."""
        with self._log_lock:
            if self._log_closed:
                return
            sys.stderr.write(f"hsc-verify explore: {line}\n")
            sys.stderr.flush()

    def log_last(self, line: str) -> None:
        """The server's last line on stderr: any later :meth:`log` writes nothing."""
        with self._log_lock:
            if not self._log_closed:
                sys.stderr.write(f"hsc-verify explore: {line}\n")
                sys.stderr.flush()
            self._log_closed = True

    def handle_error(self, request: Any, client_address: Any) -> None:
        """An error outside a handler's own guard: one line, no traceback."""
        exc = sys.exc_info()[1]
        if isinstance(exc, (ConnectionError, TimeoutError)):
            return  # the browser went away, or stalled
        self.log(f"error serving {client_address}: {_one_line(exc) if exc else 'unknown'}")

    def _info(self, extra: dict[str, Any]) -> dict[str, Any]:
        cfg = self.cfg
        return {
            "version": __version__,
            "modes": list(MODES), "solvers": list(solver_names()), "plants": list(PLANTS),
            "policies": [{"name": p, "label": POLICY_LABELS.get(p, p),
                          "reference": p == "clairvoyant"} for p in POLICY_NAMES],
            "defaults": {"mode": "neutral", "w_hr": float(cfg["human.w_R"]),
                         "w_ar": float(cfg["automation.w_R"]), "solver": "exact",
                         "plant": "linear", "policy": cfg["adapt.policy"], "grid": GRIDS[0]},
            "grids": list(GRIDS), "max_grid": MAX_GRID, "classes": list(CLASSES),
            "estimation": bool(cfg["estimation.enabled"]), "workers": self.pool.jobs,
            "plotly": self.plotly_js is not None, "config": "default", "sets": [], **extra,
        }


def _read_static(name: str) -> bytes:
    return (importlib.resources.files(__package__) / "static" / name).read_bytes()


class _Reader(io.RawIOBase):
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


def _client_closed(sock: socket.socket) -> bool:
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


class _Handler(BaseHTTPRequestHandler):
    server: ExploreServer
    server_version = f"hsc-verify-explore/{__version__}"
    #: Refusals of a malformed request line carry a status line (module docstring).
    default_request_version = "HTTP/1.0"

    def setup(self) -> None:
        """The connection's streams: reads through :class:`_Reader`, every I/O bounded."""
        super().setup()
        limits = self.server.limits
        self.connection.settimeout(limits.io_timeout)
        self._reader = _Reader(self.connection, limits.io_timeout)
        self.rfile.close()  # the stdlib's unbounded one
        self.rfile = io.BufferedReader(self._reader)
        self._phase = "line"

    def handle_one_request(self) -> None:
        """Read and answer one request, the head within ``head_timeout`` s (module docstring)."""
        limits = self.server.limits
        self._phase = "line"
        self._reader.received, self._reader.timed_out = 0, False
        self._reader.deadline = time.monotonic() + limits.head_timeout
        try:
            super().handle_one_request()  # closes the connection on a TimeoutError
        finally:
            self._end_head()
        if self._phase == "line" and self._reader.timed_out and self._reader.received \
                and not self.server.quiet:
            self.server.log(f"closed a connection from {self.client_address[0]}: no complete "
                            f"request line within {limits.head_timeout:g} s")

    def _end_head(self) -> None:
        """The head is read: back to the plain I/O timeout."""
        self._reader.deadline = None
        try:
            self.connection.settimeout(self.server.limits.io_timeout)
        except OSError:  # already closed
            pass

    def parse_request(self) -> bool:
        """The stdlib's parsing, with the refusals and the header timeout of the module
        docstring; the request line is complete here."""
        self._phase = "headers"
        line = str(self.raw_requestline, "iso-8859-1").rstrip("\r\n")
        if len(line.split()) == 2:  # HTTP/0.9: no headers would follow, refuse at once
            self.command, self.requestline = None, line
            self.request_version = "HTTP/1.0"
            self.close_connection = True
            self.send_error(HTTPStatus.BAD_REQUEST,
                            f"request line {line!r} has no HTTP version (HTTP/0.9 is not "
                            "served: use HTTP/1.0 or 1.1)")
            return False
        try:
            ok = super().parse_request()
        except TimeoutError:
            self.close_connection = True
            self.send_error(HTTPStatus.REQUEST_TIMEOUT,
                            f"the request's headers did not end within "
                            f"{self.server.limits.head_timeout:g} s of the connection")
            return False
        if not ok:
            return False
        self._phase = "body"
        self._end_head()
        hosts = self.headers.get_all("Host") or []
        if len(hosts) > 1:
            self.close_connection = True
            self.send_error(HTTPStatus.BAD_REQUEST,
                            f"{len(hosts)} Host headers: a request has at most one")
            return False
        return True

    def send_error(self, code: int, message: str | None = None,
                   explain: str | None = None) -> None:
        """Every refusal of the HTTP layer as the one-line JSON of the API."""
        status = HTTPStatus(code)
        text = (message or status.phrase).strip().splitlines()
        self.close_connection = True
        self._end_head()
        self._json({"error": text[0] if text else status.phrase}, status,
                   headers={"Connection": "close"})

    def log_message(self, format: str, *args: Any) -> None:
        """Quiet: the server logs failures itself, one line each."""

    def do_GET(self) -> None:
        try:
            self._route()
        except (ConnectionError, TimeoutError):
            self.close_connection = True  # the client went away, or stalled, mid-answer
        except Exception as exc:  # never a traceback: one line to the log and the client
            self.server.log(f"500 GET {self.path}: {_one_line(exc)}")
            try:
                self._json({"error": f"internal error: {_one_line(exc)}"},
                           HTTPStatus.INTERNAL_SERVER_ERROR, logged=True)
            except Exception:  # the answer had started, or the client is gone
                pass

    def _refuse_method(self) -> None:
        self._json({"error": f"method {self.command} not allowed (GET only)"},
                   HTTPStatus.METHOD_NOT_ALLOWED)

    do_POST = do_PUT = do_DELETE = do_PATCH = _refuse_method

    def _client_gone(self) -> bool:
        """True once the client closed its connection (never blocks)."""
        return _client_closed(self.connection)

    def _route(self) -> None:
        names = self.server.host_names
        host = self.headers.get("Host")
        if not host_header_allowed(host, names):
            if names is None:
                line = (f"Host {host!r} is not this loopback server (a guard against DNS "
                        f"rebinding): open {self.server.url}")
            else:
                line = (f"Host {host!r} is not a name of this server (a guard against DNS "
                        f"rebinding): use {_guard_text(names)}")
            self._json({"error": line}, HTTPStatus.FORBIDDEN)
            return
        url = urlsplit(self.path)
        path, qs = url.path, url.query
        if path in _STATIC:
            body, ctype = self.server.static[path]
            self._send(body, ctype, "no-cache")
        elif path == "/static/plotly.min.js":
            if self.server.plotly_js is None:
                self._json({"error": "the plotly package is not installed (pip install "
                            "plotly): the page cannot draw"}, HTTPStatus.NOT_FOUND)
            else:
                self._send(self.server.plotly_js, "text/javascript; charset=utf-8",
                           "max-age=86400")
        elif path == "/api/info":
            self._json(self.server.info)
        elif path == "/api/simulate":
            self._simulate(qs)
        elif path == "/api/map":
            self._map(qs)
        elif path == "/api/map/progress":
            try:
                q = parse_progress(qs)
            except QueryError as exc:
                self._json({"error": str(exc)}, HTTPStatus.BAD_REQUEST)
                return
            self._json(dict(self.server.maps.progress(q)))
        elif path == "/favicon.ico":
            self._send(b"", "image/x-icon", "max-age=86400", HTTPStatus.NO_CONTENT)
        else:
            self._json({"error": f"not found: {path}"}, HTTPStatus.NOT_FOUND)

    def _busy(self, exc: Busy) -> None:
        self._json({"error": str(exc)}, HTTPStatus.SERVICE_UNAVAILABLE,
                   headers={"Retry-After": str(exc.retry_after)})

    def _simulate(self, qs: str) -> None:
        try:
            q = parse_simulate(qs)
        except QueryError as exc:
            self._json({"error": str(exc)}, HTTPStatus.BAD_REQUEST)
            return
        try:
            kind, payload = self.server.pool.simulate(q, client_gone=self._client_gone)
        except Busy as exc:
            self._busy(exc)
            return
        if kind == "gone":  # the client left before its run started: it was cancelled
            self.close_connection = True
        elif kind == "ok":  # JSON text, encoded by the worker
            self._send((payload + "\n").encode(), "application/json", "no-store")
        else:
            self._json({"error": payload}, _STATUS[kind])

    def _map(self, qs: str) -> None:
        try:
            q = parse_map(qs)
        except QueryError as exc:
            self._json({"error": str(exc)}, HTTPStatus.BAD_REQUEST)
            return
        try:
            job = self.server.maps.job(q, waiting=True)
        except Busy as exc:
            self._busy(exc)
            return
        gone = False
        try:
            while not job.wait(_CLIENT_POLL_S):
                if self._client_gone():
                    gone = True
                    self.close_connection = True
                    return
        finally:
            job.detach(gone)
        if job.result is not None:
            self._json(job.result)
            return
        kind, line = job.error or ("internal", "the map did not finish")
        self.server.maps.forget(job)
        self._json({"error": line}, _STATUS[kind])

    def _json(self, obj: Mapping[str, Any], status: HTTPStatus = HTTPStatus.OK,
              logged: bool = False, headers: Mapping[str, str] | None = None) -> None:
        body = (json.dumps(obj, allow_nan=False) + "\n").encode()
        if status >= 400 and not logged and not self.server.quiet:
            what = f"{self.command} {self.path}" if self.command else repr(
                getattr(self, "requestline", ""))
            self.server.log(f"{int(status)} {what}: {obj.get('error', '')}")
        self._send(body, "application/json", "no-store", status, headers)

    def _send(self, body: bytes, ctype: str, cache: str,
              status: HTTPStatus = HTTPStatus.OK,
              headers: Mapping[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", cache)
        self.send_header("X-Content-Type-Options", "nosniff")
        for key, value in (headers or {}).items():
            self.send_header(key, value)
        self.end_headers()
        if body and self.command != "HEAD":
            self.wfile.write(body)


def make_server(cfg: Config, host: str = "127.0.0.1", port: int = 0, jobs: int = 1,
                quiet: bool = False, info: Mapping[str, Any] | None = None,
                limits: Limits | None = None) -> ExploreServer:
    """A server with its own worker pool, bound but not yet serving.

    Serve with ``serve_forever()`` (e.g. in a thread); stop with
    ``shutdown()``, then ``maps.stop()``, ``server_close()`` and
    ``pool.shutdown()``.

    Parameters
    ----------
    cfg
        The configuration of every run and map.
    host, port
        The address to bind (port 0: a free one).
    jobs
        Worker processes, or 0 for one thread of this process.
    quiet
        Log only failures of the server itself.
    info
        Extra entries of ``/api/info``.
    limits
        The server's bounds (default :class:`Limits`).

    Raises
    ------
    OSError
        The address cannot be bound (the pool is shut down first).
    """
    limits = limits or Limits()
    pool = WorkerPool(cfg, jobs, limits.max_waiting_runs)
    try:
        return ExploreServer((host, port), cfg, pool, quiet, info, limits)
    except BaseException:
        pool.shutdown()
        raise


def _jobs(n: int) -> int:
    if n == -1:
        try:
            return len(os.sched_getaffinity(0))
        except AttributeError:  # not on Linux
            return os.cpu_count() or 1
    return n


def _stop(server: ExploreServer) -> None:
    """Stop serving, cancel the queued work, let the running tasks finish, stop the
    workers; a second signal meanwhile stops them without waiting. Logs ``stopped`` last."""
    try:
        server.maps.stop()
        server.server_close()
        server.pool.shutdown(wait=True)
    except KeyboardInterrupt:  # a second signal: do not wait for the running tasks
        server.server_close()
        server.pool.shutdown(wait=False)
    server.log_last("stopped")


def explore_command(cfg: Config, args: argparse.Namespace) -> int:
    """``hsc-verify explore``: serve the page until SIGINT (Ctrl-C), SIGTERM or SIGHUP,
    then stop cleanly (module docstring).

    Exit status 0 after a stop, 2 when the address cannot be bound (one line).
    """
    if args.jobs < -1:
        raise ConfigError("--jobs", args.jobs, "must be -1 (all cores), 0 (in-process) or >= 1")
    if not is_loopback(args.host):
        sys.stderr.write(f"hsc-verify explore: warning: {args.host} is not a loopback address: "
                         "anyone who can reach it can use this server (Host guard: only "
                         f"{_guard_text(allowed_host_names(args.host))} are answered)\n")
    jobs = _jobs(args.jobs)
    with stop_signals_handled():
        t0 = time.perf_counter()
        try:
            server = make_server(cfg, args.host, args.port, jobs, args.quiet,
                                 {"config": args.config or "default", "sets": list(args.sets)})
        except OSError as exc:
            sys.stderr.write(f"hsc-verify: error: cannot serve on {args.host}:{args.port}: "
                             f"{exc.strerror or exc}\n")
            return 2
        except KeyboardInterrupt:  # stopped while starting (make_server stopped the pool)
            sys.stderr.write("hsc-verify explore: stopped\n")
            return 0
        try:
            print(f"hsc-verify explore: serving {server.url} ({jobs or 'in-process'} worker"
                  f"{'s' if jobs != 1 else ''}, started in {time.perf_counter() - t0:.1f} s); "
                  "Ctrl-C stops it", flush=True)
            if not args.no_browser:
                threading.Thread(target=webbrowser.open, args=(server.url,),
                                 daemon=True).start()
            server.serve_forever(poll_interval=0.25)
        except KeyboardInterrupt:
            pass
        finally:
            _stop(server)
    return 0
