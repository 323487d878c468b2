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
one line on stderr for each, and never sends a traceback. Runs and maps go
to a pool of worker processes (:mod:`hsc_verify.explore.workers`), so
concurrent requests are served side by side.
"""

from __future__ import annotations

import argparse
import importlib.resources
import importlib.util
import ipaddress
import json
import os
import signal
import socket
import sys
import threading
import time
import webbrowser
from collections.abc import Mapping
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from .._version import __version__
from ..adapt.policies import POLICY_LABELS, POLICY_NAMES
from ..api import PLANTS, SIMULATE_SOLVERS
from ..config import MAX_GRID, Config, ConfigError
from ..maps.conventions import CLASSES
from ..params import MODES
from .mapjobs import MapStore
from .queries import QueryError, parse_map, parse_progress, parse_simulate
from .workers import WorkerPool

__all__ = ["GRIDS", "ExploreServer", "explore_command", "is_loopback", "make_server",
           "plotly_js_path"]

#: The map grids the page offers: coarse first, refined on request.
GRIDS: tuple[int, ...] = (11, 21, 41)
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


def host_header_allowed(host_header: str | None) -> bool:
    """True when an HTTP ``Host`` header names this machine's loopback.

    A page on another site can make the browser send requests to
    127.0.0.1:P under its own domain name (DNS rebinding); the ``Host`` header
    then carries that name. A server bound to loopback answers only ``Host``
    values that are loopback addresses or ``localhost`` (any port), and
    requests without the header (HTTP/1.0).
    """
    if host_header is None:
        return True
    try:
        name = urlsplit("//" + host_header.strip()).hostname
    except ValueError:  # e.g. an unclosed IPv6 bracket
        return False
    if not name:
        return False
    if name == "localhost" or name.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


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
    """

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, address: tuple[str, int], cfg: Config, pool: WorkerPool,
                 quiet: bool = False, info: Mapping[str, Any] | None = None) -> None:
        if ":" in address[0]:
            self.address_family = socket.AF_INET6
        self.cfg = cfg
        self.pool = pool
        self.maps = MapStore(pool)
        self.quiet = quiet
        self.static = {path: (_read_static(name), ctype)
                       for path, (name, ctype) in _STATIC.items()}
        js = plotly_js_path()
        self.plotly_js = None if js is None else js.read_bytes()
        self.info = self._info(dict(info or {}))
        #: Bound to loopback: answer only requests whose Host is loopback (DNS rebinding).
        self.check_host = is_loopback(address[0])
        super().__init__(address, _Handler)

    @property
    def url(self) -> str:
        """The page's address."""
        host, port = self.server_address[:2]
        host = f"[{host}]" if ":" in str(host) else host
        return f"http://{host}:{port}/"

    def log(self, line: str) -> None:
        """One line on stderr."""
        sys.stderr.write(f"hsc-verify explore: {line}\n")
        sys.stderr.flush()

    def handle_error(self, request: Any, client_address: Any) -> None:
        """An error outside a handler's own guard: one line, no traceback."""
        exc = sys.exc_info()[1]
        if isinstance(exc, ConnectionError):
            return  # the browser went away
        self.log(f"error serving {client_address}: {_one_line(exc) if exc else 'unknown'}")

    def _info(self, extra: dict[str, Any]) -> dict[str, Any]:
        cfg = self.cfg
        return {
            "version": __version__,
            "modes": list(MODES), "solvers": list(SIMULATE_SOLVERS), "plants": list(PLANTS),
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


class _Handler(BaseHTTPRequestHandler):
    server: ExploreServer
    server_version = f"hsc-verify-explore/{__version__}"

    def log_message(self, format: str, *args: Any) -> None:
        """Quiet: the server logs failures itself, one line each."""

    def do_GET(self) -> None:
        try:
            self._route()
        except ConnectionError:
            pass  # the client went away mid-answer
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

    def _route(self) -> None:
        if self.server.check_host and not host_header_allowed(self.headers.get("Host")):
            self._json({"error": f"Host {self.headers.get('Host')!r} is not this loopback "
                        f"server (a guard against DNS rebinding): open {self.server.url}"},
                       HTTPStatus.FORBIDDEN)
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

    def _simulate(self, qs: str) -> None:
        try:
            q = parse_simulate(qs)
        except QueryError as exc:
            self._json({"error": str(exc)}, HTTPStatus.BAD_REQUEST)
            return
        kind, payload = self.server.pool.simulate(q)
        if kind == "ok":  # JSON text, encoded by the worker
            self._send((payload + "\n").encode(), "application/json", "no-store")
        else:
            self._json({"error": payload}, _STATUS[kind])

    def _map(self, qs: str) -> None:
        try:
            q = parse_map(qs)
        except QueryError as exc:
            self._json({"error": str(exc)}, HTTPStatus.BAD_REQUEST)
            return
        job = self.server.maps.job(q)
        job.wait()
        if job.result is not None:
            self._json(job.result)
            return
        kind, line = job.error or ("internal", "the map did not finish")
        self.server.maps.forget(job)
        self._json({"error": line}, _STATUS[kind])

    def _json(self, obj: Mapping[str, Any], status: HTTPStatus = HTTPStatus.OK,
              logged: bool = False) -> None:
        body = (json.dumps(obj, allow_nan=False) + "\n").encode()
        if status >= 400 and not logged and not self.server.quiet:
            self.server.log(f"{int(status)} GET {self.path}: {obj.get('error', '')}")
        self._send(body, "application/json", "no-store", status)

    def _send(self, body: bytes, ctype: str, cache: str,
              status: HTTPStatus = HTTPStatus.OK) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", cache)
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        if body:
            self.wfile.write(body)


def make_server(cfg: Config, host: str = "127.0.0.1", port: int = 0, jobs: int = 1,
                quiet: bool = False, info: Mapping[str, Any] | None = None
                ) -> ExploreServer:
    """A server with its own worker pool, bound but not yet serving.

    Serve with ``serve_forever()`` (e.g. in a thread); stop with
    ``shutdown()``, then ``server_close()`` and ``pool.shutdown()``.

    Raises
    ------
    OSError
        The address cannot be bound (the pool is shut down first).
    """
    pool = WorkerPool(cfg, jobs)
    try:
        return ExploreServer((host, port), cfg, pool, quiet, info)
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


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def explore_command(cfg: Config, args: argparse.Namespace) -> int:
    """``hsc-verify explore``: serve the page until Ctrl-C (or SIGTERM), then stop cleanly.

    Exit status 0 after a stop, 2 when the address cannot be bound (one line).
    """
    if args.jobs < -1:
        raise ConfigError("--jobs", args.jobs, "must be -1 (all cores), 0 (in-process) or >= 1")
    if not is_loopback(args.host):
        sys.stderr.write(f"hsc-verify explore: warning: {args.host} is not a loopback address: "
                         "anyone who can reach it can use this server\n")
    jobs = _jobs(args.jobs)
    t0 = time.perf_counter()
    try:
        server = make_server(cfg, args.host, args.port, jobs, args.quiet,
                             {"config": args.config or "default", "sets": list(args.sets)})
    except OSError as exc:
        sys.stderr.write(f"hsc-verify: error: cannot serve on {args.host}:{args.port}: "
                         f"{exc.strerror or exc}\n")
        return 2
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        print(f"hsc-verify explore: serving {server.url} ({jobs or 'in-process'} worker"
              f"{'s' if jobs != 1 else ''}, started in {time.perf_counter() - t0:.1f} s); "
              "Ctrl-C stops it", flush=True)
        if not args.no_browser:
            threading.Thread(target=webbrowser.open, args=(server.url,), daemon=True).start()
        server.serve_forever(poll_interval=0.25)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        server.maps.stop()
        server.server_close()
        server.pool.shutdown()
    sys.stderr.write("hsc-verify explore: stopped\n")
    return 0
