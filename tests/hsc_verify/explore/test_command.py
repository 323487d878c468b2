"""``hsc-verify explore`` as a user starts it: the console script in a subprocess.

Oracles: the issue's acceptance (``--no-browser --port P`` answers on
127.0.0.1:P; Ctrl-C stops it cleanly, without a traceback, and the workers
exit with it), issue 19 (SIGINT handled even when inherited as ignored, as
from a background shell; SIGTERM stops it the same way; after SIGKILL the
workers do not outlive it) and interface.md (a refusal is one line, exit
status 2). Every process is started in its own session and its group reaped
(:mod:`tests.processes`).
"""

from __future__ import annotations

import json
import re
import signal
import socket
import sys
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path

import pytest

from hsc_verify import cli
from tests.conftest import REPO
from tests.processes import run_process, spawned


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(p) for p in path.read_text().split()] if path.exists() else []


def _alive(pids: list[int]) -> list[int]:
    out = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/status").read_text()
        except OSError:
            continue
        if "(zombie)" not in state:
            out.append(pid)
    return out


def _wait_gone(pids: list[int], seconds: float) -> list[int]:
    deadline = time.monotonic() + seconds
    while _alive(pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    return _alive(pids)


def _ignore_sigint() -> None:
    """What a background shell (``cmd &``) does to its children before exec."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _serve_then_signal(cli: Path, signum: int, preexec: Callable[[], None] | None = None
                       ) -> tuple[int, str, list[int]]:
    """Start ``explore`` with one worker, answer one run, send ``signum``: (status,
    stderr, worker pids)."""
    port = _free_port()
    with spawned([cli, "explore", "--no-browser", "--port", port, "--jobs", "1"],
                 stdout=-1, stderr=-1, preexec_fn=preexec) as proc:
        line = proc.stdout.readline()
        assert f"http://127.0.0.1:{port}/" in line, (line, proc.stderr.read())
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/simulate?mode=neutral"
                                    "&w_hr=0.2&w_ar=0.8", timeout=120) as r:
            obj = json.loads(r.read())
        assert obj["w_hr"] == 0.2 and obj["collision"] is True and "series" in obj
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=30) as r:
            assert b"hsc_verify explorer" in r.read()
        workers = _children(proc.pid)
        assert workers  # the worker (and multiprocessing's resource tracker)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
        return proc.returncode, err, workers


@pytest.mark.parametrize(("signum", "preexec"), [
    (signal.SIGINT, None), (signal.SIGINT, _ignore_sigint), (signal.SIGTERM, None)],
    ids=["ctrl-c", "ctrl-c-with-SIGINT-inherited-ignored", "sigterm"])
def test_serves_on_the_port_and_stops_cleanly_on_a_signal(
        cli: Path, signum: int, preexec: Callable[[], None] | None) -> None:
    status, err, workers = _serve_then_signal(cli, signum, preexec)
    assert status == 0, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert err.strip().splitlines()[-1] == "hsc-verify explore: stopped"
    left = _wait_gone(workers, 10)  # the resource tracker exits once it sees EOF
    assert not left, [Path(f"/proc/{p}/cmdline").read_bytes() for p in left]


def test_the_workers_die_with_a_killed_server(cli: Path) -> None:
    """SIGKILL gives the server no chance to stop its pool: the workers' parent-death
    signal does (issue 19: they stayed alive as orphans)."""
    port = _free_port()
    with spawned([cli, "explore", "--no-browser", "--port", port, "--jobs", "2"],
                 stdout=-1, stderr=-1) as proc:
        assert f":{port}/" in proc.stdout.readline()
        deadline = time.monotonic() + 60
        while len(_children(proc.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        workers = _children(proc.pid)
        assert len(workers) >= 2, workers
        proc.kill()
        proc.wait(10)
        # 15 s, not 5: on this 2-core machine under a parallel test run the workers (and
        # the resource tracker, which exits on EOF) were seen to need over 5 s to go
        left = _wait_gone(workers, 15)
        assert not left, [Path(f"/proc/{p}/cmdline").read_bytes() for p in left]


def test_port_in_use_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        status = cli.main(["explore", "--no-browser", "--port", str(port), "--jobs", "0"])
    err = capsys.readouterr().err
    assert status == 2
    assert re.fullmatch(rf"hsc-verify: error: cannot serve on 127\.0\.0\.1:{port}: .+\n",
                        err), err


def test_a_non_loopback_host_is_warned_about(capsys: pytest.CaptureFixture[str]) -> None:
    """Served with a one-line warning naming the guard kept (here 192.0.2.7, TEST-NET-1,
    cannot be bound: exit 2)."""
    status = cli.main(["explore", "--no-browser", "--host", "192.0.2.7", "--port", "0",
                       "--jobs", "0"])
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith("hsc-verify explore: warning: 192.0.2.7 is not a loopback "
                               "address: anyone who can reach it can use this server (Host "
                               "guard: only an IP address, localhost, 192.0.2.7"), lines[0]
    assert lines[0].endswith(" are answered)"), lines[0]
    assert status == 2 and lines[1].startswith("hsc-verify: error: cannot serve on 192.0.2.7:0")


def test_bad_options_are_refused_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    for argv, line in ((["--port", "70000"], "--port = 70000: must lie in [0, 65535]"),
                       (["--jobs", "-3"], "--jobs = -3: must be -1 (all cores)")):
        try:
            status = cli.main(["explore", "--no-browser", *argv])
        except SystemExit as exc:
            status = exc.code
        err = capsys.readouterr().err
        assert status == 2 and line in err and err.count("\n") == 1, err


@pytest.mark.slow  # 11 s: a validation script's run (the server's own tests stay default)
def test_latency_script_runs_with_a_tiny_budget(tmp_path: Path) -> None:
    """``validation/explorer_latency.py`` as a user runs it (2 + 2 requests, two rapid
    clicks measured once, one worker)."""
    out = tmp_path / "latency.json"
    p = run_process([sys.executable, REPO / "validation" / "explorer_latency.py",
                     "--sequential", "2", "--concurrent", "2", "--warmup", "0", "--jobs", "1",
                     "--rapid", "2", "--rapid-repeat", "1", "--out", out], cwd=REPO,
                    timeout=180)
    assert p.returncode == 0, p.stderr[-2000:]
    figures = json.loads(out.read_text())
    assert figures["sequential"]["n"] == 2 and figures["sequential"]["all_200"]
    assert figures["concurrent"]["answered"] == 2
    assert figures["sequential"]["median_ms"] > 0 and "Traceback" not in p.stderr
    assert figures["rapid"]["all_200"] and figures["rapid"]["clicks"] == 2
    assert figures["rapid"]["one_click_ms"] > 0 and figures["rapid"]["ratio"] > 0
