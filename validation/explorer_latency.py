"""Latency of the explorer's ``/api/simulate`` (issue 14): sequential and concurrent requests.

Starts ``hsc-verify explore --no-browser --port 0`` (the console script, as a
user would), waits for its URL, sends ``warmup`` requests (not counted), then
``sequential`` requests one after the other (exact solver, linear plant, the
three modes in turn, weights drawn from a seeded generator) and prints their
median and 90th-percentile latency, then ``concurrent`` requests at once and
prints whether all were answered and their wall time. Latency is measured at
the client: from sending the request to having read the whole response
(the object of ``simulate --json`` plus the time series). Stops the server
with SIGINT at the end.

Usage: ``python validation/explorer_latency.py [--seed 0] [--jobs -1] [--out FILE]``
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
import urllib.error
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
    s, c = figures["sequential"], figures["concurrent"]
    print(f"sequential: {s['n']} requests (exact, linear), median {s['median_ms']:.1f} ms, "
          f"p90 {s['p90_ms']:.1f} ms (min {s['min_ms']:.1f}, max {s['max_ms']:.1f})"
          f"{'' if s['all_200'] else ', NOT ALL ANSWERED 200'}")
    print(f"concurrent: {c['answered']} of {c['n']} answered with 200 in {c['wall_ms']:.0f} ms "
          f"wall (slowest {c['max_latency_ms']:.0f} ms)")
    print(json.dumps(figures))
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(figures, indent=2) + "\n")
    ok = s["all_200"] and c["answered"] == c["n"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
