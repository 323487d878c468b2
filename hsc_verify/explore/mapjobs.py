"""Convention maps for the explorer, computed on the worker pool with progress.

A :class:`MapJob` sweeps one mode's grid as :func:`hsc_verify.maps.sweep.compute_map`
does — the exact solver, :func:`~hsc_verify.maps.sweep.weight_grid`, the
server's configuration with the query's panel keys, and the mirror symmetry
of conventions.md where that configuration keeps it
(:func:`~hsc_verify.maps.sweep.mirror_breaker`: only one point of each
mirror pair runs; the other is filled in with
:data:`~hsc_verify.maps.dataset.MIRRORED_SIGN`) — but in chunks of a few
points of one w_HR row, with at most one chunk per worker in flight, so
that a click's run waits for one chunk at most and the page can show how
many runs are done. The values are those of
``compute_map`` (the tests compare them).

A :class:`MapStore` keeps the jobs of one server by query (mode, grid, panel
keys), at most :data:`MAX_STORED_MAPS` (the oldest finished ones are dropped
first): a map is computed once and served from memory afterwards; a failed
job is forgotten once its error was reported, so that asking again retries. Requests for a
map being computed share its job.

Limits:

- at most ``max_jobs`` (default :data:`MAX_MAP_JOBS`) jobs compute at once;
  a request that would start one more is refused with
  :class:`~hsc_verify.explore.workers.Busy` (HTTP 503, ``Retry-After:``
  :data:`MAP_RETRY_AFTER_S`); joining a job being computed, or asking for a
  finished map, is always served.
- a job no one waits for any more is cancelled. Each ``/api/map`` request
  waiting for a job is counted (:meth:`MapJob.attach`, :meth:`MapJob.detach`;
  the server checks every 0.25 s whether the waiting client has closed its
  connection). When the last waiter has left by disconnecting, the job gets
  ``abandon_after`` seconds (default :data:`ABANDON_AFTER_S`) of grace: a new
  request for it (a page reloaded), or a poll of its ``/api/map/progress``,
  keeps it (each poll restarts the grace); otherwise it is cancelled: no
  further chunk is submitted, those not yet started are cancelled, the
  running ones (a fraction of a second each) finish, its progress reads
  ``state = "cancelled"``, and asking for the map again starts it anew. A
  job that never had a waiter (one started ahead, e.g. by a test) is kept.
  A client that half-closes its connection after the request counts as gone.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping
from concurrent.futures import FIRST_COMPLETED, CancelledError, Future, wait
from typing import Any

import numpy as np

from ..config import validate
from ..maps.conventions import CLASSES, interaction_classes, thresholds
from ..maps.dataset import MAP_VARIABLES, MIRRORED_SIGN
from ..maps.sweep import mirror_breaker, weight_grid
from .panel import value_text
from .queries import MapQuery
from .workers import Busy, WorkerPool, map_chunk_task, run_items

__all__ = ["ABANDON_AFTER_S", "CHUNK_POINTS", "MAP_RETRY_AFTER_S", "MAX_MAP_JOBS",
           "MAX_STORED_MAPS", "MapJob", "MapStore", "map_plan"]

#: Points per task: about 0.2 s of runs, the longest a click waits behind a map.
CHUNK_POINTS = 6
#: Maps computed at once by a server; a request that would start one more is refused.
MAX_MAP_JOBS = 4
#: Maps a server keeps (finished, failed or computing); beyond, the oldest finished go.
MAX_STORED_MAPS = 64
#: ``Retry-After`` of a refused map, s.
MAP_RETRY_AFTER_S = 5
#: Grace of a job whose last waiter disconnected, s (module docstring).
ABANDON_AFTER_S = 3.0
#: Longest the job's thread waits for a chunk before looking at its waiters again, s.
_TICK_S = 0.25
_NAMES = tuple(MAP_VARIABLES)


def map_plan(n: int, mirror: bool = True) -> list[tuple[int, list[int]]]:
    """(row, columns) of an n x n grid to run: one point of each mirror pair
    (``mirror`` False: every point).

    Point (i, j) mirrors (n-1-i, n-1-j); the rows below the middle run in
    full, the middle row (odd n) up to its middle point.
    """
    if not mirror:
        return [(i, list(range(n))) for i in range(n)]
    rows = []
    for i in range(n):
        if i < n - 1 - i:
            rows.append((i, list(range(n))))
        elif i == n - 1 - i:
            rows.append((i, [j for j in range(n) if j <= n - 1 - j]))
    return rows


class MapJob:
    """One mode's map at one grid, computed in a background thread.

    Parameters
    ----------
    pool
        The workers.
    query
        Mode, grid and panel keys.
    abandon_after
        Grace of the job once its last waiter disconnected, s (module docstring).
    """

    def __init__(self, pool: WorkerPool, query: MapQuery,
                 abandon_after: float = ABANDON_AFTER_S) -> None:
        self.pool = pool
        self.query = query
        self.abandon_after = float(abandon_after)
        self.w = weight_grid(query.grid)
        n = query.grid
        #: the configuration of every run: the server's with the query's panel keys
        self.items = run_items(pool.items, query.sets)
        self.cfg = validate(dict(self.items))
        #: why the mirror symmetry is not used (None: it is)
        self.no_mirror = mirror_breaker(self.cfg)
        self._plan = map_plan(n, self.no_mirror is None)
        self._chunks = [(i, cols[k:k + CHUNK_POINTS]) for i, cols in self._plan
                        for k in range(0, len(cols), CHUNK_POINTS)]
        self.total = sum(len(c) for _, c in self._chunks)
        self.done_runs = 0
        #: running, done, failed or cancelled (no one waited for it any more)
        self.state = "running"
        self.error: tuple[str, str] | None = None
        self.result: dict[str, Any] | None = None
        self._values = np.full((n, n, len(_NAMES)), np.nan)
        self._lock = threading.Lock()
        self._waiters = 0
        self._left_at: float | None = None  # monotonic time the last waiter disconnected
        self._finished = threading.Event()
        self._stop = threading.Event()
        self._t0 = time.perf_counter()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name=f"map-{query.mode}-{n}")
        self._thread.start()

    def progress(self) -> dict[str, Any]:
        """``state`` (running, done, failed, cancelled), ``done`` and ``total`` runs,
        elapsed seconds."""
        with self._lock:
            return {"mode": self.query.mode, "grid": self.query.grid, "state": self.state,
                    "done": self.done_runs, "total": self.total,
                    "seconds": round(time.perf_counter() - self._t0, 3)}

    def attach(self) -> bool:
        """Count one more request waiting for the job; False (not counted) when cancelled."""
        with self._lock:
            if self.state == "cancelled":
                return False
            self._waiters += 1
            self._left_at = None
            return True

    def detach(self, gone: bool) -> None:
        """A waiting request leaves: ``gone`` when its client disconnected (module docstring)."""
        with self._lock:
            self._waiters = max(0, self._waiters - 1)
            if self._waiters == 0 and gone and self.state == "running":
                self._left_at = time.monotonic()

    def touch(self) -> None:
        """Someone polled the progress: restart the grace of an abandoned job."""
        with self._lock:
            if self._left_at is not None:
                self._left_at = time.monotonic()

    @property
    def waiters(self) -> int:
        """Requests waiting for the job now."""
        with self._lock:
            return self._waiters

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the job is done, failed or cancelled (or ``timeout`` s passed);
        True when finished."""
        return self._finished.wait(timeout)

    def stop(self) -> None:
        """Stop submitting chunks (the server is shutting down)."""
        self._stop.set()

    def _abandon_if_due(self) -> bool:
        """Cancel the job when its grace is over (module docstring); True once cancelled."""
        with self._lock:
            if self.state == "cancelled":
                return True
            due = (self.state == "running" and self._waiters == 0 and self._left_at is not None
                   and time.monotonic() - self._left_at >= self.abandon_after)
            if due:
                self.state = "cancelled"
                self.error = ("internal", "the map was cancelled: no one waited for it")
        if due:
            self._stop.set()
        return due

    def _run(self) -> None:
        try:
            self._sweep()
        except CancelledError:
            self._fail("internal", "the map was cancelled (the server is stopping)")
        except Exception as exc:  # one line for the client; never a traceback
            text = str(exc).strip().splitlines()
            self._fail("internal", f"{type(exc).__name__}: {text[0] if text else ''}".rstrip())
        finally:
            self._finished.set()

    def _fail(self, kind: str, line: str) -> None:
        with self._lock:
            if self.state == "running":
                self.state, self.error = "failed", (kind, line)
        self._stop.set()

    def _sweep(self) -> None:
        todo = list(reversed(self._chunks))
        running: dict[Future, tuple[int, list[int]]] = {}
        while todo or running:
            if self._abandon_if_due():
                for fut in running:
                    fut.cancel()  # those not yet started; the running ones finish
            if self._stop.is_set() and not running:
                break
            while todo and len(running) < self.pool.workers and not self._stop.is_set():
                i, cols = todo.pop()
                fut = self.pool.submit(map_chunk_task, self.items, self.query.mode,
                                       float(self.w[i]), [float(self.w[j]) for j in cols])
                running[fut] = (i, cols)
            finished, _ = wait(list(running), timeout=_TICK_S, return_when=FIRST_COMPLETED)
            for fut in finished:
                i, cols = running.pop(fut)
                if fut.cancelled():
                    continue
                kind, payload = fut.result()
                if kind != "ok":
                    self._fail(kind, payload)
                    continue
                self._values[i, cols] = np.asarray(payload, dtype=float)
                with self._lock:
                    self.done_runs += len(cols)
        if self.state != "running":  # failed or cancelled
            return
        if self._stop.is_set() and self.done_runs < self.total:
            raise CancelledError
        result = self._assemble()
        with self._lock:
            self.result, self.state = result, "done"

    def netcdf(self) -> bytes:
        """The finished map as a NetCDF file (that of ``hsc-verify map``: one mode,
        :func:`hsc_verify.maps.dataset.build_dataset`), bytes.

        Raises
        ------
        RuntimeError
            The map is not finished.
        """
        import os
        import tempfile

        from ..maps.dataset import build_dataset, write_netcdf

        if self.result is None:
            raise RuntimeError("the map is not finished")
        ds = build_dataset(self.cfg, [self.query.mode], self.w, self.w, self._values[None],
                           {"mirror_symmetry_used": int(self.no_mirror is None), "solver": "exact",
                            "source": "hsc-verify explore"})
        fd, tmp = tempfile.mkstemp(suffix=".nc")
        os.close(fd)
        try:
            write_netcdf(ds, tmp)
            with open(tmp, "rb") as f:
                return f.read()
        finally:
            os.unlink(tmp)

    def _assemble(self) -> dict[str, Any]:
        n, w, v = self.query.grid, self.w, self._values
        sign = np.array([MIRRORED_SIGN[k] for k in _NAMES])
        if self.no_mirror is None:
            for i, cols in self._plan:
                for j in cols:
                    if (n - 1 - i, n - 1 - j) != (i, j):
                        v[n - 1 - i, n - 1 - j] = v[i, j] * sign
        cfg = self.cfg
        th = thresholds(cfg)
        codes = interaction_classes(w, w, **th)
        variables: dict[str, Any] = {}
        for k, name in enumerate(_NAMES):
            grid = v[:, :, k]
            if name == "collision":
                variables[name] = [[bool(x > 0.5) for x in row] for row in grid.tolist()]
            else:
                variables[name] = [[x if math.isfinite(x) else None for x in row]
                                   for row in grid.tolist()]
        return {
            "mode": self.query.mode, "grid": n, "solver": "exact",
            "w_HR": [float(x) for x in w], "w_AR": [float(x) for x in w],
            "layout": "variables[name][i][j] at w_HR[i], w_AR[j]",
            "variables": variables,
            "units": {name: MAP_VARIABLES[name][1] for name in _NAMES},
            "long_names": {name: MAP_VARIABLES[name][2] for name in _NAMES},
            "class": codes.astype(int).tolist(), "classes": list(CLASSES),
            "thresholds": th, "mirror_symmetry_used": self.no_mirror is None,
            "no_mirror": self.no_mirror, "n_runs": self.total,
            "sets": {k: value_text(x) for k, x in self.query.sets},
            "wall_seconds": round(time.perf_counter() - self._t0, 3),
        }


class MapStore:
    """The maps of one server, by (mode, grid).

    Parameters
    ----------
    pool
        The workers.
    max_jobs
        Jobs computing at once (module docstring).
    abandon_after
        Grace of a job whose last waiter disconnected, s.
    """

    def __init__(self, pool: WorkerPool, max_jobs: int = MAX_MAP_JOBS,
                 abandon_after: float = ABANDON_AFTER_S) -> None:
        if max_jobs < 1:
            raise ValueError(f"max_jobs = {max_jobs}: must be >= 1")
        self.pool = pool
        self.max_jobs = int(max_jobs)
        self.abandon_after = float(abandon_after)
        self._jobs: dict[MapQuery, MapJob] = {}  # in the order they were started
        self._lock = threading.Lock()

    def job(self, query: MapQuery, waiting: bool = False) -> MapJob:
        """The job of ``query``, started when new (or cancelled).

        Parameters
        ----------
        query
            Mode and grid.
        waiting
            The caller waits for the job: it is counted as a waiter
            (:meth:`MapJob.attach`) and must :meth:`MapJob.detach` when it leaves.

        Raises
        ------
        Busy
            A new job is needed and ``max_jobs`` are computing.
        """
        key = query
        with self._lock:
            job = self._jobs.get(key)
            if job is not None and (job.attach() if waiting else job.state != "cancelled"):
                return job
            busy = sum(j.state == "running" for j in self._jobs.values())
            if busy >= self.max_jobs:
                raise Busy(f"{busy} maps are being computed, at most {self.max_jobs} at once: "
                           f"try again in {MAP_RETRY_AFTER_S} s", MAP_RETRY_AFTER_S)
            self._jobs.pop(key, None)
            job = self._jobs[key] = MapJob(self.pool, query, self.abandon_after)
            finished = [q for q, j in self._jobs.items() if j.state != "running"]
            for q in finished[:max(0, len(self._jobs) - MAX_STORED_MAPS)]:
                del self._jobs[q]  # the oldest finished maps
            if waiting:
                job.attach()
            return job

    def progress(self, query: MapQuery) -> Mapping[str, Any]:
        """The job's progress (a poll: :meth:`MapJob.touch`), or ``state = "idle"`` when it
        was never asked for."""
        with self._lock:
            job = self._jobs.get(query)
        if job is None:
            cfg = validate(dict(run_items(self.pool.items, query.sets)))
            plan = map_plan(query.grid, mirror_breaker(cfg) is None)
            return {"mode": query.mode, "grid": query.grid, "state": "idle", "done": 0,
                    "total": sum(len(c) for _, c in plan), "seconds": 0.0}
        job.touch()
        return job.progress()

    def forget(self, job: MapJob) -> None:
        """Drop a failed job (asking again retries)."""
        with self._lock:
            if self._jobs.get(job.query) is job:
                del self._jobs[job.query]

    def stop(self) -> None:
        """Stop every running job."""
        with self._lock:
            jobs = list(self._jobs.values())
        for job in jobs:
            job.stop()
