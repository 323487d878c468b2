"""Latency of the explorer's ``/api/simulate`` (issue 14): sequential and concurrent requests.

Starts ``hsc-verify explore --no-browser --port 0`` (the console script, as a
user would), waits for its URL, sends ``warmup`` requests (not counted), then
``sequential`` requests one after the other (exact solver, linear plant, the
three modes in turn, weights drawn from a seeded generator) and prints their
median and 90th-percentile latency, then ``concurrent`` requests at once and
prints whether all were answered and their wall time, then ``rapid``
superseded requests (nonlinear plant, IBR: the page's slowest run), each
sent ``rapid_gap`` s after the one before and closing it, as the page aborts a
request a newer click replaced, and prints the time from the first click to
the last run's answer against one such request alone (issue 24: within 1.5x;
median of ``rapid_repeat`` pairs, interleaved). Latency is measured at
the client: from sending the request to having read the whole response
(the object of ``simulate --json`` plus the time series). Stops the server
with SIGINT at the end.

Usage: ``python validation/explorer_latency.py [--seed 0] [--jobs -1] [--out FILE]``
"""

from __future__ import annotations

import http.client
import json
import re
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.parse
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hsc_verify.params import MODES
from hsc_verify.util.scriptargs import parse_dataclass_args


@dataclass(frozen=True)
class Args:
    seed: int = 0
    """seed of the generator that draws the requests' weights"""
    sequential: int = 20
    """requests sent one after the other (median and p90 latency)"""
    concurrent: int = 8
    """requests sent at once (all must be answered)"""
    warmup: int = 3
    """requests before the timed ones (not counted)"""
    rapid: int = 6
    """superseded clicks (nonlinear + IBR), each closing the request before it"""
    rapid_gap: float = 0.1
    """seconds between two rapid clicks"""
    rapid_repeat: int = 3
    """pairs (one click alone, the rapid clicks) measured, interleaved; the medians count"""
    jobs: int = -1
    """worker processes of the server (-1: all cores)"""
    out: str = ""
    """also write the figures here as JSON (empty: print only)"""


def _start(jobs: int) -> tuple[subprocess.Popen, str]:
    exe = Path(sys.executable).parent / "hsc-verify"
    proc = subprocess.Popen([str(exe), "explore", "--no-browser", "--port", "0", "--jobs",
                             str(jobs), "--quiet"], stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline() if proc.stdout else ""
    m = re.search(r"http://\S+/", line)
    if m is None:
        proc.kill()
        raise SystemExit(f"explorer_latency: the server did not start: {line!r}")
    return proc, m.group(0)


def _get(url: str) -> tuple[int, float]:
    t0 = time.perf_counter()
    try:
        with urllib.request.urlopen(url, timeout=120) as r:
            r.read()
            status = r.status
    except urllib.error.HTTPError as exc:
        exc.read()
        status = exc.code
    return status, time.perf_counter() - t0


def _rapid(base: str, queries: list[str], gap: float) -> tuple[int, float]:
    """Send each query ``gap`` s after the one before, closing the one before (as the page
    aborts a superseded fetch); (status, seconds from the first send to the last answer)."""
    u = urllib.parse.urlsplit(base)
    t0 = time.perf_counter()
    conn = None
    for k, q in enumerate(queries):
        if conn is not None:
            conn.close()  # the page's AbortController: the server sees the client gone
        conn = http.client.HTTPConnection(u.hostname, u.port, timeout=120)
        conn.request("GET", "/" + q)
        if k < len(queries) - 1:
            time.sleep(gap)
    assert conn is not None
    r = conn.getresponse()
    r.read()
    conn.close()
    return r.status, time.perf_counter() - t0


def _queries(rng: np.random.Generator, n: int, offset: int = 0) -> list[str]:
    w = np.round(rng.uniform(0.0, 1.0, size=(n, 2)), 3)
    return [f"api/simulate?mode={MODES[(offset + i) % len(MODES)]}&w_hr={a:g}&w_ar={b:g}"
            "&solver=exact&plant=linear&policy=fixed" for i, (a, b) in enumerate(w)]


def main(argv: list[str] | None = None) -> int:
    a = parse_dataclass_args(Args, argv, __doc__.splitlines()[0])
    rng = np.random.default_rng(a.seed)
    t0 = time.perf_counter()
    proc, url = _start(a.jobs)
    started = time.perf_counter() - t0
    try:
        for q in _queries(rng, a.warmup):
            _get(url + q)
        seq = [_get(url + q) for q in _queries(rng, a.sequential)]
        qs = _queries(rng, a.concurrent)
        t1 = time.perf_counter()
        with ThreadPoolExecutor(a.concurrent) as ex:
            conc = list(ex.map(lambda q: _get(url + q), qs))
        wall = time.perf_counter() - t1
        slow = [f"api/simulate?mode=neutral&w_hr={0.2 + 0.01 * k:g}&w_ar=0.8&solver=ibr"
                "&plant=nonlinear&policy=fixed" for k in range(a.rapid)]
        _get(url + slow[0])  # warm the nonlinear plant's model in a worker
        one, many = [], []
        for _ in range(a.rapid_repeat):
            one.append(_get(url + slow[-1]))
            many.append(_rapid(url, slow, a.rapid_gap))
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)
    lat = np.array([t for _, t in seq]) * 1e3
    figures = {
        "server_start_s": round(started, 3),
        "jobs": a.jobs, "seed": a.seed,
        "sequential": {"n": len(seq), "all_200": all(s == 200 for s, _ in seq),
                       "median_ms": round(float(np.median(lat)), 2),
                       "p90_ms": round(float(np.percentile(lat, 90)), 2),
                       "min_ms": round(float(lat.min()), 2), "max_ms": round(float(lat.max()), 2)},
        "concurrent": {"n": len(conc), "answered": sum(s == 200 for s, _ in conc),
                       "wall_ms": round(wall * 1e3, 2),
                       "max_latency_ms": round(max(t for _, t in conc) * 1e3, 2)},
    }
    t_one = float(np.median([t for _, t in one]))
    t_many = float(np.median([t for _, t in many]))
    figures["rapid"] = {
        "clicks": a.rapid, "gap_s": a.rapid_gap, "repeat": a.rapid_repeat,
        "all_200": all(st == 200 for st, _ in one + many),
        "one_click_ms": round(t_one * 1e3, 1), "rapid_clicks_ms": round(t_many * 1e3, 1),
        "ratio": round(t_many / t_one, 3),
        "ratio_after_last_click": round((t_many - (a.rapid - 1) * a.rapid_gap) / t_one, 3)}
    s, c = figures["sequential"], figures["concurrent"]
    rp = figures["rapid"]
    print(f"sequential: {s['n']} requests (exact, linear), median {s['median_ms']:.1f} ms, "
          f"p90 {s['p90_ms']:.1f} ms (min {s['min_ms']:.1f}, max {s['max_ms']:.1f})"
          f"{'' if s['all_200'] else ', NOT ALL ANSWERED 200'}")
    print(f"concurrent: {c['answered']} of {c['n']} answered with 200 in {c['wall_ms']:.0f} ms "
          f"wall (slowest {c['max_latency_ms']:.0f} ms)")
    print(f"rapid: {rp['clicks']} clicks {rp['gap_s']:g} s apart (nonlinear, ibr) show the last "
          f"run {rp['rapid_clicks_ms']:.0f} ms after the first, one click alone "
          f"{rp['one_click_ms']:.0f} ms: {rp['ratio']:.2f}x "
          f"({rp['ratio_after_last_click']:.2f}x counted from the last click; medians of "
          f"{rp['repeat']}){'' if rp['all_200'] else ', NOT ALL ANSWERED 200'}")
    print(json.dumps(figures))
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(figures, indent=2) + "\n")
    ok = s["all_200"] and c["answered"] == c["n"] and rp["all_200"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
