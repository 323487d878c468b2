"""Convention maps for the explorer, computed on the worker pool with progress.

A :class:`MapJob` sweeps one mode's grid as :func:`hsc_verify.maps.sweep.compute_map`
does — the exact solver, :func:`~hsc_verify.maps.sweep.weight_grid`, and the
mirror symmetry of conventions.md (only one point of each mirror pair runs;
the other is filled in with :data:`~hsc_verify.maps.dataset.MIRRORED_SIGN`)
— but in chunks of a few points of one w_HR row, with at most one chunk per
worker in flight, so that a click's run waits for one chunk at most and the
page can show how many runs are done. The values are those of
``compute_map`` (the tests compare them).

A :class:`MapStore` keeps the jobs of one server by (mode, grid): a map is
computed once and served from memory afterwards; a failed job is forgotten
once its error was reported, so that asking again retries.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping
from concurrent.futures import FIRST_COMPLETED, CancelledError, Future, wait
from typing import Any

import numpy as np

from ..maps.conventions import CLASSES, interaction_classes, thresholds
from ..maps.dataset import MAP_VARIABLES, MIRRORED_SIGN
from ..maps.sweep import weight_grid
from .queries import MapQuery
from .workers import WorkerPool, map_chunk_task

__all__ = ["CHUNK_POINTS", "MapJob", "MapStore", "map_plan"]

#: Points per task: about 0.2 s of runs, the longest a click waits behind a map.
CHUNK_POINTS = 6
_NAMES = tuple(MAP_VARIABLES)


def map_plan(n: int) -> list[tuple[int, list[int]]]:
    """(row, columns) of an n x n grid to run: one point of each mirror pair.

    Point (i, j) mirrors (n-1-i, n-1-j); the rows below the middle run in
    full, the middle row (odd n) up to its middle point.
    """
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
        Mode and grid.
    """

    def __init__(self, pool: WorkerPool, query: MapQuery) -> None:
        self.pool = pool
        self.query = query
        self.w = weight_grid(query.grid)
        n = query.grid
        self._chunks = [(i, cols[k:k + CHUNK_POINTS]) for i, cols in map_plan(n)
                        for k in range(0, len(cols), CHUNK_POINTS)]
        self.total = sum(len(c) for _, c in self._chunks)
        self.done_runs = 0
        self.state = "running"
        self.error: tuple[str, str] | None = None
        self.result: dict[str, Any] | None = None
        self._values = np.full((n, n, len(_NAMES)), np.nan)
        self._lock = threading.Lock()
        self._finished = threading.Event()
        self._stop = threading.Event()
        self._t0 = time.perf_counter()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name=f"map-{query.mode}-{n}")
        self._thread.start()

    def progress(self) -> dict[str, Any]:
        """``state`` (running, done, failed), ``done`` and ``total`` runs, elapsed seconds."""
        with self._lock:
            return {"mode": self.query.mode, "grid": self.query.grid, "state": self.state,
                    "done": self.done_runs, "total": self.total,
                    "seconds": round(time.perf_counter() - self._t0, 3)}

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the job is done or failed (or ``timeout`` s passed); True when finished."""
        return self._finished.wait(timeout)

    def stop(self) -> None:
        """Stop submitting chunks (the server is shutting down)."""
        self._stop.set()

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
            self.state, self.error = "failed", (kind, line)
        self._stop.set()

    def _sweep(self) -> None:
        todo = list(reversed(self._chunks))
        running: dict[Future, tuple[int, list[int]]] = {}
        while (todo or running) and not (self._stop.is_set() and not running):
            while todo and len(running) < self.pool.workers and not self._stop.is_set():
                i, cols = todo.pop()
                fut = self.pool.submit(map_chunk_task, self.pool.items, self.query.mode,
                                       float(self.w[i]), [float(self.w[j]) for j in cols])
                running[fut] = (i, cols)
            finished, _ = wait(list(running), timeout=0.5, return_when=FIRST_COMPLETED)
            for fut in finished:
                i, cols = running.pop(fut)
                kind, payload = fut.result()
                if kind != "ok":
                    self._fail(kind, payload)
                    continue
                self._values[i, cols] = np.asarray(payload, dtype=float)
                with self._lock:
                    self.done_runs += len(cols)
        if self.state == "failed":
            return
        if self._stop.is_set() and self.done_runs < self.total:
            raise CancelledError
        result = self._assemble()
        with self._lock:
            self.result, self.state = result, "done"

    def _assemble(self) -> dict[str, Any]:
        n, w, v = self.query.grid, self.w, self._values
        sign = np.array([MIRRORED_SIGN[k] for k in _NAMES])
        for i, cols in map_plan(n):
            for j in cols:
                if (n - 1 - i, n - 1 - j) != (i, j):
                    v[n - 1 - i, n - 1 - j] = v[i, j] * sign
        cfg = self.pool.cfg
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
            "thresholds": th, "mirror_symmetry_used": True, "n_runs": self.total,
            "wall_seconds": round(time.perf_counter() - self._t0, 3),
        }


class MapStore:
    """The maps of one server, by (mode, grid)."""

    def __init__(self, pool: WorkerPool) -> None:
        self.pool = pool
        self._jobs: dict[tuple[str, int], MapJob] = {}
        self._lock = threading.Lock()

    def job(self, query: MapQuery) -> MapJob:
        """The job of ``query``, started when new."""
        key = (query.mode, query.grid)
        with self._lock:
            job = self._jobs.get(key)
            if job is None:
                job = self._jobs[key] = MapJob(self.pool, query)
            return job

    def progress(self, query: MapQuery) -> Mapping[str, Any]:
        """The job's progress, or ``state = "idle"`` when it was never asked for."""
        with self._lock:
            job = self._jobs.get((query.mode, query.grid))
        if job is None:
            return {"mode": query.mode, "grid": query.grid, "state": "idle", "done": 0,
                    "total": sum(len(c) for _, c in map_plan(query.grid)), "seconds": 0.0}
        return job.progress()

    def forget(self, job: MapJob) -> None:
        """Drop a failed job (asking again retries)."""
        with self._lock:
            if self._jobs.get((job.query.mode, job.query.grid)) is job:
                del self._jobs[(job.query.mode, job.query.grid)]

    def stop(self) -> None:
        """Stop every running job."""
        with self._lock:
            jobs = list(self._jobs.values())
        for job in jobs:
            job.stop()
