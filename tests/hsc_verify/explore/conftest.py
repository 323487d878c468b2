"""Fixtures of the explorer's tests: one server for the session, the CLI's answers.

The server runs in this process (a thread serving, two worker processes);
the expected values come from ``hsc-verify simulate --json``: the installed
console script in a subprocess (started first, so that it runs while the
server's workers start) and :func:`hsc_verify.cli.main` in this process.
"""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import threading
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from hsc_verify import cli as cli_module
from hsc_verify.config import load_config
from hsc_verify.explore.queries import MapQuery
from hsc_verify.explore.server import ExploreServer, make_server
from tests.processes import spawned

#: Points checked against ``simulate --json``: (mode, w_hr, w_ar, solver, plant, policy).
#: The first is the map cell the browser test clicks (grid 11: w = 0.2, 0.8).
POINTS: tuple[tuple[str, str, str, str, str, str], ...] = (
    ("neutral", "0.2", "0.8", "exact", "linear", "fixed"),
    ("assistive", "1", "0", "ibr", "linear", "rule"),
    ("active_safety", "0.3", "0.6", "cgmres", "linear", "infer"),
    ("neutral", "0.7", "0.4", "exact", "nonlinear", "clairvoyant"),
)


def point_query(p: tuple[str, ...]) -> str:
    """The query string of a point of :data:`POINTS`."""
    mode, w_hr, w_ar, solver, plant, policy = p
    return (f"mode={mode}&w_hr={w_hr}&w_ar={w_ar}&solver={solver}&plant={plant}"
            f"&policy={policy}")


def get(url: str, timeout: float = 120.0) -> tuple[int, Any]:
    """GET ``url``: (status, parsed JSON body)."""
    try:
        with urllib.request.urlopen(url, timeout=timeout) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


class Running:
    """A server serving in a thread; ``url`` is its page."""

    def __init__(self, server: ExploreServer) -> None:
        self.server = server
        self.url = server.url
        self.thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.1},
                                       daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.maps.stop()
        self.server.server_close()
        self.server.pool.shutdown()
        self.thread.join(timeout=10)


def _argv(p: tuple[str, ...]) -> list[str]:
    return ["simulate", "--mode", p[0], "--w-hr", p[1], "--w-ar", p[2], "--solver", p[3],
            "--plant", p[4], "--policy", p[5], "--json"]


@pytest.fixture(scope="session")
def cli_runs(cli: Path) -> Iterator[subprocess.Popen]:
    """The console script's ``simulate --json`` of ``POINTS[0]``, started now."""
    with spawned([cli, *_argv(POINTS[0])], stdout=subprocess.PIPE,
                 stderr=subprocess.PIPE) as proc:
        yield proc


@pytest.fixture(scope="session")
def cli_json(cli_runs: subprocess.Popen) -> dict[tuple[str, ...], dict]:
    """The parsed object ``simulate --json`` prints for each point.

    ``POINTS[0]`` (the one the browser clicks) through the installed console
    script in a subprocess; the others through :func:`hsc_verify.cli.main`
    in this process (the same code, without another interpreter's start-up).
    """
    out = {}
    for p in POINTS[1:]:
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            status = cli_module.main(_argv(p))
        assert status == 0
        out[p] = json.loads(buf.getvalue())
    stdout, stderr = cli_runs.communicate(timeout=300)
    assert cli_runs.returncode == 0, stderr
    out[POINTS[0]] = json.loads(stdout)
    return out


@pytest.fixture(scope="session")
def explorer(cli_runs: subprocess.Popen) -> Iterator[Running]:
    """The explorer on a free loopback port with two worker processes (default config).

    The map the browser test opens (neutral, 11 x 11) starts computing at
    once, in the background, while the other tests run.
    """
    srv = Running(make_server(load_config(), "127.0.0.1", 0, jobs=2, quiet=True))
    srv.server.maps.job(MapQuery("neutral", 11))
    try:
        yield srv
    finally:
        srv.close()


@pytest.fixture(scope="session")
def failing_explorer() -> Iterator[Running]:
    """An in-process explorer (``jobs=0``) whose C/GMRES fails at update 1 (no fallback)."""
    cfg = load_config(sets=["cgmres.residual_bound=1e-12", "cgmres.fallback=false"])
    srv = Running(make_server(cfg, "127.0.0.1", 0, jobs=0, quiet=True))
    try:
        yield srv
    finally:
        srv.close()
