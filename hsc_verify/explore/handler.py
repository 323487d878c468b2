"""The explorer's request handler: its routes, refusals and answers, every one JSON.

Routes (all ``GET``; every answer of ``/api/`` is one JSON object):

- ``/``: the page; ``/static/app.js``, ``/static/style.css``; and
  ``/static/plotly.min.js``, Plotly.js (MIT) as the ``plotly`` Python package
  ships it, so the page needs no network.
- ``/api/info``: the modes, solvers (with the predictions each solves),
  plants and policies (with their labels), the configuration's defaults, the
  parameter panel (:func:`~hsc_verify.explore.panel.panel_info`), the map
  grids offered.
- ``/api/simulate?mode=M&w_hr=X&w_ar=Y[&solver=S][&plant=P][&policy=Q][&seed=N]``
  ``[&KEY=VALUE...]`` (KEY a panel key, as ``--set`` takes it):
  exactly the object of ``hsc-verify simulate --json`` for that run
  (:func:`hsc_verify.api.simulate_json`), plus ``series`` (the time
  histories, :func:`~hsc_verify.sim.series.run_series`) and ``scene``
  (obstacle, collision zone, interaction class, policy and driver labels).
- ``/api/map?mode=M&grid=N[&KEY=VALUE...]``: the convention map (every variable of
  :data:`~hsc_verify.maps.dataset.MAP_VARIABLES` per cell, among them
  J_coop, J_comp and collision, and the interaction class) with the panel
  keys given, computed once per server and then served from memory; the
  request waits for it.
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

The bounds of each connection are in :mod:`hsc_verify.explore.limits`, the
``Host`` guard in :mod:`hsc_verify.explore.guards`; the server that owns the
handler is :class:`hsc_verify.explore.server.ExploreServer`.
"""

from __future__ import annotations

import io
import json
import time
from collections.abc import Mapping
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

from .._version import __version__
from ..sim.series import series_csv
from .guards import guard_text, host_header_allowed
from .limits import BoundedReader, client_closed
from .queries import QueryError, parse_map, parse_progress, parse_simulate
from .workers import Busy

if TYPE_CHECKING:
    from .server import ExploreServer

__all__ = ["Handler", "one_line"]

#: Poll period of a waiting request's check on its client, s.
_CLIENT_POLL_S = 0.25
#: Status of each worker outcome (see :mod:`hsc_verify.explore.workers`).
_STATUS: Mapping[str, HTTPStatus] = {
    "solver": HTTPStatus.UNPROCESSABLE_ENTITY,
    "config": HTTPStatus.BAD_REQUEST,
    "internal": HTTPStatus.INTERNAL_SERVER_ERROR,
}


def one_line(exc: BaseException) -> str:
    """``Type: first line`` of an exception, for the log and the client (never a traceback)."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


class Handler(BaseHTTPRequestHandler):
    """One connection of :class:`~hsc_verify.explore.server.ExploreServer` (module docstring)."""

    server: ExploreServer
    server_version = f"hsc-verify-explore/{__version__}"
    #: Refusals of a malformed request line carry a status line (module docstring).
    default_request_version = "HTTP/1.0"

    def setup(self) -> None:
        """The connection's streams: reads through :class:`BoundedReader`, every I/O bounded."""
        super().setup()
        limits = self.server.limits
        self.connection.settimeout(limits.io_timeout)
        self._reader = BoundedReader(self.connection, limits.io_timeout)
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
            self.server.log(f"500 GET {self.path}: {one_line(exc)}")
            try:
                self._json({"error": f"internal error: {one_line(exc)}"},
                           HTTPStatus.INTERNAL_SERVER_ERROR, logged=True)
            except Exception:  # the answer had started, or the client is gone
                pass

    def _refuse_method(self) -> None:
        self._json({"error": f"method {self.command} not allowed (GET only)"},
                   HTTPStatus.METHOD_NOT_ALLOWED)

    do_POST = do_PUT = do_DELETE = do_PATCH = _refuse_method

    def _client_gone(self) -> bool:
        """True once the client closed its connection (never blocks)."""
        return client_closed(self.connection)

    def _route(self) -> None:
        names = self.server.host_names
        host = self.headers.get("Host")
        if not host_header_allowed(host, names):
            if names is None:
                line = (f"Host {host!r} is not this loopback server (a guard against DNS "
                        f"rebinding): open {self.server.url}")
            else:
                line = (f"Host {host!r} is not a name of this server (a guard against DNS "
                        f"rebinding): use {guard_text(names)}")
            self._json({"error": line}, HTTPStatus.FORBIDDEN)
            return
        url = urlsplit(self.path)
        path, qs = url.path, url.query
        if path in self.server.static:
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
        elif path in ("/api/simulate.csv", "/api/simulate.json"):
            self._simulate(qs, download=path.rsplit(".", 1)[1])
        elif path == "/api/map":
            self._map(qs)
        elif path == "/api/map.nc":
            self._map(qs, netcdf=True)
        elif path == "/api/map/progress":
            try:
                q = parse_progress(qs, self.server.cfg)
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

    def _simulate(self, qs: str, download: str | None = None) -> None:
        """A run for the page, or (``download`` "csv" / "json") its file at every plant
        step: the JSON of ``simulate --json --series`` plus the scene, or the CSV of
        ``simulate --csv``."""
        try:
            q = parse_simulate(qs, self.server.cfg)
        except QueryError as exc:
            self._json({"error": str(exc)}, HTTPStatus.BAD_REQUEST)
            return
        try:
            kind, payload = self.server.pool.simulate(q, client_gone=self._client_gone,
                                                      full=download is not None)
        except Busy as exc:
            self._busy(exc)
            return
        if kind == "gone":  # the client left before its run started: it was cancelled
            self.close_connection = True
        elif kind != "ok":
            self._json({"error": payload}, _STATUS[kind])
        elif download is None:  # JSON text, encoded by the worker
            self._send((payload + "\n").encode(), "application/json", "no-store")
        else:
            name = "hsc_verify_run_" + "_".join(
                str(v) for v in (q.mode, q.w_hr, q.w_ar, q.solver, q.plant, q.policy or "default"))
            body = (series_csv(json.loads(payload)["series"]) if download == "csv"
                    else payload + "\n").encode()
            ctype = "text/csv; charset=utf-8" if download == "csv" else "application/json"
            self._send(body, ctype, "no-store", headers={
                "Content-Disposition": f'attachment; filename="{name}.{download}"'})

    def _map(self, qs: str, netcdf: bool = False) -> None:
        """A map for the page, or (``netcdf``) its NetCDF file (that of ``hsc-verify map``)."""
        try:
            q = parse_map(qs, self.server.cfg)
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
        if job.result is not None and netcdf:
            name = f"hsc_verify_map_{q.mode}_{q.grid}.nc"
            self._send(job.netcdf(), "application/x-netcdf", "no-store", headers={
                "Content-Disposition": f'attachment; filename="{name}"'})
            return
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
