"""``hsc-verify explore``: the explorer's HTTP server (stdlib, threaded) and its command.

Routes, refusals and answers: :mod:`hsc_verify.explore.handler`; the
bounds of work and connections: :mod:`hsc_verify.explore.limits`; the
``Host`` guard: :mod:`hsc_verify.explore.guards`. This module holds the
server (:class:`ExploreServer`, :func:`make_server`) and the command.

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
import os
import socket
import sys
import threading
import time
import webbrowser
from collections.abc import Mapping
from http.server import ThreadingHTTPServer
from pathlib import Path
from typing import Any

from .._version import __version__
from ..adapt.policies import POLICY_LABELS, POLICY_NAMES
from ..api import PLANTS
from ..config import MAX_GRID, Config, ConfigError
from ..maps.conventions import CLASSES
from ..params import MODES, Prediction
from ..solvers.registry import solver_names
from ..util.signals import stop_signals_handled
from .guards import allowed_host_names, guard_text, is_loopback
from .handler import Handler, one_line
from .limits import BACKLOG, Limits
from .mapjobs import MapStore
from .panel import panel_info
from .workers import WorkerPool

__all__ = ["GRIDS", "ExploreServer", "explore_command", "make_server", "plotly_js_path"]

#: The map grids the page offers: coarse first, refined on request.
GRIDS: tuple[int, ...] = (11, 21, 41)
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
        super().__init__(address, Handler)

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
        self.log(f"error serving {client_address}: {one_line(exc) if exc else 'unknown'}")

    def _info(self, extra: dict[str, Any]) -> dict[str, Any]:
        cfg = self.cfg
        return {
            "version": __version__,
            "modes": list(MODES), "plants": list(PLANTS),
            # each solver with the predictions it solves: the page disables the others
            "solvers": [{"name": n, "predictions": [p.value for p in Prediction
                                                    if n in solver_names(p)]}
                        for n in solver_names()],
            "policies": [{"name": p, "label": POLICY_LABELS.get(p, p),
                          "reference": p == "clairvoyant"} for p in POLICY_NAMES],
            "defaults": {"mode": "neutral", "w_hr": float(cfg["human.w_R"]),
                         "w_ar": float(cfg["automation.w_R"]), "solver": "exact",
                         "plant": "linear", "policy": cfg["adapt.policy"], "grid": GRIDS[0]},
            "panel": panel_info(cfg),
            "grids": list(GRIDS), "max_grid": MAX_GRID, "classes": list(CLASSES),
            "estimation": bool(cfg["estimation.enabled"]), "workers": self.pool.jobs,
            "plotly": self.plotly_js is not None, "config": "default", "sets": [], **extra,
        }


def _read_static(name: str) -> bytes:
    return (importlib.resources.files(__package__) / "static" / name).read_bytes()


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
                         f"{guard_text(allowed_host_names(args.host))} are answered)\n")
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
