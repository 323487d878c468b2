"""The explorer's worker processes: runs and map chunks, with each mode's model cached.

A :class:`WorkerPool` is a :class:`concurrent.futures.ProcessPoolExecutor`
of ``spawn``-ed processes (the HTTP server is threaded, so no ``fork``),
each with one BLAS thread and SIGINT ignored (Ctrl-C stops the server,
which then shuts the pool down; a worker never prints a traceback). Every
task carries the configuration as a hashable tuple of its items; a worker
builds a mode's :class:`~hsc_verify.sim.setup.Setup` and each named policy
once per configuration (``functools.lru_cache``, one cache per process) and
reuses them: a reused ``Setup`` keeps the weighted games (with their
factorisations) of the weight pairs it has seen, and the results are the
same to the last digit as a fresh build's (the tests check this against
``hsc-verify simulate --json``). A run or map that changes panel keys
(:attr:`~hsc_verify.explore.queries.SimulateQuery.sets`) runs with the
configuration :meth:`~hsc_verify.config.Config.with_values` makes of them
(:func:`run_items`), cached under its own items like any other configuration;
with none it is the server's configuration itself.

``jobs=0`` runs the tasks in one thread of the server's own process (for
tests and debugging).

Workers die with the server, even when it is killed with SIGKILL (which runs
no clean-up): each calls :func:`hsc_verify.util.orphans.die_with_parent` in
its initializer, a thread polling :func:`os.getppid` every
:data:`ORPHAN_POLL_S` s. When the pool is built on the main thread (as
``hsc-verify explore`` does) the workers also ask the kernel for SIGKILL when
that thread ends (``PR_SET_PDEATHSIG``, Linux), which is safe only because
every worker is created there: :class:`~concurrent.futures.ProcessPoolExecutor`
(``spawn``) creates a worker on ``submit`` only when none is idle and fewer
than ``max_workers`` exist, :class:`WorkerPool` submits one warm-up task per
worker from its constructor, and the workers wait at a gate (an
:class:`multiprocessing.Event` set once the constructor has submitted them
all) before their first task, so that no worker is idle, and none created
later from a request's thread (whose end would kill it). Multiprocessing's
resource tracker, the other helper process, ends by itself once the server
and the workers are gone (it reads a pipe they hold until EOF).

:meth:`WorkerPool.shutdown` lets the running tasks finish and waits for
them; ``shutdown(wait=False)`` (a second signal to the server) kills the
workers instead.

Runs waiting for a worker are bounded: at most ``max_waiting`` (default
:data:`MAX_WAITING_RUNS`) beyond one per worker; one more is refused with
:class:`Busy` (the server answers HTTP 503 with ``Retry-After``). A run whose
client disconnects (the page aborts a superseded request) is cancelled: one
still queued never starts, one running stops at its next game update. Each
run waiting or running holds one slot of a shared byte array (one slot per
run :attr:`WorkerPool.max_runs` admits, handed to the workers when they are
created); the server sets the slot's byte, and the run's progress callback,
called after every update, raises :class:`RunCancelled` when it reads it set.

Tasks return ``(kind, payload)``: ``("ok", value)``, ``("cancelled", "")``
for a run stopped by its slot, ``("solver", line)``
for a :class:`~hsc_verify.solvers.status.SolverError`, ``("config", line)``
for a :class:`~hsc_verify.config.ConfigError`, ``("internal", line)`` for
anything else; exceptions never cross the process boundary (a
``SolverError`` does not survive pickling), so no traceback reaches a client.
"""

from __future__ import annotations

import functools
import json
import multiprocessing
import os
import queue
import signal
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import (
    BrokenExecutor,
    CancelledError,
    Executor,
    Future,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
)
from typing import Any

import numpy as np

from ..config import Config, ConfigError, validate
from ..params import MODES
from ..sim import series as _series
from ..util.orphans import die_with_parent
from .queries import Sets, SimulateQuery

__all__ = [
    "MAX_SERIES_POINTS",
    "MAX_WAITING_RUNS",
    "ORPHAN_POLL_S",
    "RUN_RETRY_AFTER_S",
    "Busy",
    "ConfigItems",
    "RunCancelled",
    "WorkerPool",
    "belief_series",
    "config_items",
    "driver_label",
    "map_chunk_task",
    "run_items",
    "simulate_object",
    "simulate_task",
    "warm_task",
]

#: A configuration as a hashable, picklable tuple of its (key, value) items.
ConfigItems = tuple[tuple[str, Any], ...]
#: At most about this many samples of each time history go to the page.
MAX_SERIES_POINTS = 1500
#: Runs that may wait for a worker (beyond one running per worker); one more is refused.
MAX_WAITING_RUNS = 32
#: ``Retry-After`` of a refused run, s.
RUN_RETRY_AFTER_S = 2
#: Poll period of a worker's watch on the server's process, s.
ORPHAN_POLL_S = 0.5
#: Longest a new worker waits at the gate for its siblings to be created, s.
_GATE_S = 60.0
#: Poll period of a waiting run's check on its client, s.
_CLIENT_POLL_S = 0.25


class Busy(RuntimeError):
    """A limit of the server is reached; the message is one line.

    Parameters
    ----------
    line
        The reason, one line.
    retry_after
        Seconds after which asking again may succeed (HTTP ``Retry-After``).
    """

    def __init__(self, line: str, retry_after: int) -> None:
        super().__init__(line)
        self.retry_after = int(retry_after)


class RunCancelled(Exception):
    """A run stopped at a game update because its client went away (module docstring)."""


class _CancelFlags:
    """The cancel slots of a worker process (module docstring), set once by
    :func:`_init_worker`; the thread of ``jobs=0`` is handed its pool's with each task."""

    flags: Any = None

    @classmethod
    def check(cls, slot: int | None, flags: Any = None) -> Callable[[int, int], None] | None:
        """The progress callback of a run holding ``slot`` of ``flags`` (default: this
        process's); None without a slot."""
        flags = cls.flags if flags is None else flags
        if slot is None or flags is None:
            return None

        def progress(done: int, total: int) -> None:
            if flags[slot]:
                raise RunCancelled(f"cancelled after update {done} of {total}")

        return progress


def config_items(cfg: Config) -> ConfigItems:
    """``cfg`` as a hashable tuple of its items (sorted by key)."""
    return tuple(sorted(cfg.values.items()))


@functools.lru_cache(maxsize=8)
def _config(items: ConfigItems) -> Config:
    return validate(dict(items))


@functools.lru_cache(maxsize=16)
def _with(items: ConfigItems, overrides: ConfigItems) -> ConfigItems:
    return config_items(_config(items).with_values(dict(overrides)))


def run_items(items: ConfigItems, sets: Sets) -> ConfigItems:
    """The configuration ``items`` with the panel keys ``sets`` changed (a query's
    :attr:`~hsc_verify.explore.queries.SimulateQuery.sets`).

    Raises
    ------
    ConfigError
        The configuration refuses a value (e.g. a delay that is no whole
        number of its ``mpc.dt``).
    """
    return items if not sets else _with(items, tuple(sorted(sets)))


def driver_label(cfg: Config) -> str:
    """Which driver a run simulates, e.g. ``two-point driver, lag 0.1 s, delay 0.04 s``."""
    from ..sim.families import DriverFamily

    family = cfg["driver.model"]
    parts = [f"{family.replace('_', '-')} driver"]
    if family == DriverFamily.TWO_POINT:
        parts.append(f"lag {cfg['driver.lag']:g} s")
    if cfg["perception.human.delay"]:
        parts.append(f"delay {cfg['perception.human.delay']:g} s")
    if cfg["driver.k"] is not None:
        parts.append(f"k {cfg['driver.k']:g} N m/rad")
    return ", ".join(parts)


@functools.lru_cache(maxsize=16)
def _setup(items: ConfigItems, mode: str) -> Any:
    from ..sim import Setup

    return Setup.build(_config(items), mode)


@functools.lru_cache(maxsize=16)
def _policy(items: ConfigItems, name: str) -> Any:
    from ..adapt.policies import make_policy

    return None if name == "fixed" else make_policy(name, _config(items))


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def _guarded(fn: Callable[..., Any], *args: Any) -> tuple[str, Any]:
    """``fn(*args)`` as ``(kind, payload)`` (module docstring)."""
    from ..solvers.status import SolverError

    try:
        return "ok", fn(*args)
    except RunCancelled:
        return "cancelled", ""
    except SolverError as exc:
        return "solver", str(exc).splitlines()[0]
    except ConfigError as exc:
        return "config", str(exc).splitlines()[0]
    except Exception as exc:  # reported as one line; the server logs it
        return "internal", _one_line(exc)


def _scene(setup: Any, out: dict[str, Any]) -> dict[str, Any]:
    """What the page draws around a run: the obstacle, the collision zone (m), and the
    interaction class of (w_HR, the initial w_AR) under the configuration's thresholds,
    the policy's label and the driver's (:func:`driver_label`)."""
    from ..adapt.policies import POLICY_LABELS
    from ..maps.conventions import interaction_class, thresholds

    sc = setup.scenario
    half_w = 0.5 * (sc.obstacle_width + sc.ego_width)
    half_l = 0.5 * (sc.obstacle_length + sc.ego_length)
    return {
        "obstacle": {"x0": sc.obstacle_x - sc.obstacle_length / 2,
                     "x1": sc.obstacle_x + sc.obstacle_length / 2,
                     "y0": -sc.obstacle_width / 2, "y1": sc.obstacle_width / 2},
        "collision_zone": {"x0": sc.obstacle_x - half_l, "x1": sc.obstacle_x + half_l,
                           "y0": -half_w, "y1": half_w},
        "interaction_class": interaction_class(out["w_hr"], out["w_ar"],
                                               **thresholds(setup.cfg)),
        "policy_label": POLICY_LABELS.get(out["policy"], out["policy"]),
        "driver_label": driver_label(setup.cfg),
    }


def simulate_object(items: ConfigItems, q: SimulateQuery, full: bool = False,
                    progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """The answer of ``/api/simulate`` for ``q`` (see :func:`simulate_task`), in this process.

    ``full``: the series at every plant step (the downloads), not decimated for the plots.
    ``progress``: called after every game update (it may raise :class:`RunCancelled`).

    Raises
    ------
    ConfigError, SolverError
        As :func:`hsc_verify.api.simulate_json`.
    """
    from ..api import simulate_json

    items = run_items(items, q.sets)
    cfg = _config(items)
    setup = _setup(items, q.mode)
    name = q.policy or cfg["adapt.policy"]
    policy = _policy(items, name)
    out, r = simulate_json(cfg, q.mode, q.w_hr, q.w_ar, q.solver, q.plant, name, None, q.seed,
                           setup=setup, policy_object=policy, progress=progress)
    series = _series.run_series(setup, r, None if full else MAX_SERIES_POINTS)
    series["belief"] = belief_series(policy, setup)
    return {**out, "series": series, "scene": _scene(setup, out)}


def belief_series(policy: Any, setup: Any) -> dict[str, Any] | None:
    """The belief over w_HR of a policy with an intent filter after each decision, or None.

    ``t`` (s, the end of each decision's window), the posterior ``mean``, the 95 %
    credible interval ``lo``..``hi`` and (robust) the model confidence
    ``confidence`` (None for a filter without it).
    """
    belief = getattr(policy, "belief", None)
    ests = getattr(belief, "estimates", None)
    if not ests:
        return None
    dt = setup.mpc.sim_dt * setup.cfg["adapt.hold_steps"]
    return {"t": [round((j + 1) * dt, 12) for j in range(len(ests))],
            "mean": _series.json_floats(np.array([e.mean for e in ests])),
            "lo": _series.json_floats(np.array([e.interval[0] for e in ests])),
            "hi": _series.json_floats(np.array([e.interval[1] for e in ests])),
            "confidence": [None if e.confidence is None else float(e.confidence)
                           for e in ests]}


def _simulate(items: ConfigItems, q: SimulateQuery, full: bool, slot: int | None,
              flags: Any) -> str:
    return json.dumps(simulate_object(items, q, full, _CancelFlags.check(slot, flags)),
                      allow_nan=False)


def simulate_task(items: ConfigItems, q: SimulateQuery, full: bool = False,
                  slot: int | None = None, flags: Any = None) -> tuple[str, Any]:
    """One run: the object of ``simulate --json`` plus ``series`` and ``scene``.

    Parameters
    ----------
    items
        The configuration (:func:`config_items`).
    q
        The run.
    full
        The series at every plant step (not decimated).
    slot
        The run's cancel slot (module docstring); None: it cannot be cancelled
        once started.
    flags
        The slots (None: the worker process's; given only in-process, ``jobs=0``).

    Returns
    -------
    tuple
        ``(kind, payload)`` (module docstring); ``"ok"`` carries the JSON text
        (encoded here, in parallel across the workers, not in the server) of
        the object of :func:`hsc_verify.api.simulate_json` with two more keys:
        ``series`` (:func:`hsc_verify.sim.series.run_series`, with the belief of
        :func:`belief_series`) and ``scene`` (obstacle and collision
        zone rectangles in m, the interaction class, the policy's and the driver's labels).
    """
    return _guarded(_simulate, items, q, full, slot, flags)


def _map_chunk(items: ConfigItems, mode: str, w_hr: float, w_ars: Sequence[float]
               ) -> list[list[float]]:
    from ..maps.sweep import run_row

    # this worker's model of the mode (kept, as for the runs): a warm one saves the
    # discretisations and weighted games every row would otherwise build again
    values, _ = run_row(dict(items), mode, w_hr, list(w_ars), "exact",
                        setup=_setup(items, mode))
    return values.tolist()


def map_chunk_task(items: ConfigItems, mode: str, w_hr: float, w_ars: Sequence[float]
                   ) -> tuple[str, Any]:
    """Points of one map row: :func:`hsc_verify.maps.sweep.run_row` with the exact solver.

    Returns ``(kind, payload)``; ``"ok"`` carries the (len(w_ars), variable)
    values in the order of :data:`hsc_verify.maps.dataset.MAP_VARIABLES`
    (NaN for a missing value).
    """
    return _guarded(_map_chunk, items, mode, float(w_hr), [float(w) for w in w_ars])


def _warm(items: ConfigItems, modes: Sequence[str]) -> int:
    for mode in modes:
        _setup(items, mode)
    return os.getpid()


def warm_task(items: ConfigItems, modes: Sequence[str] = MODES) -> tuple[str, Any]:
    """Import everything and build every mode's model (a new worker's first task)."""
    return _guarded(_warm, items, tuple(modes))


def _init_worker(server: int, pdeathsig: bool, gate: Any, flags: Any) -> None:
    """A worker process: SIGINT ignored (the server stops the pool), dying with the server
    (``server``: its process id; module docstring), one BLAS thread, reading the cancel
    slots ``flags``; then wait at ``gate``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _CancelFlags.flags = flags
    die_with_parent(server, interval=ORPHAN_POLL_S, pdeathsig=pdeathsig)
    from .. import api  # noqa: F401  (import the models' code once, before the first task)
    from ..util.blas import set_blas_threads

    set_blas_threads(1)
    gate.wait(_GATE_S)


class WorkerPool:
    """Worker processes for the explorer's runs and map chunks.

    Parameters
    ----------
    cfg
        The configuration every task runs with.
    jobs
        Worker processes (>= 1), or 0 for one thread in this process.
    max_waiting
        Runs (:meth:`simulate`) that may wait for a worker beyond one per worker.
    """

    def __init__(self, cfg: Config, jobs: int, max_waiting: int = MAX_WAITING_RUNS) -> None:
        if jobs < 0:
            raise ConfigError("--jobs", jobs, "must be >= 0 (0: in-process)")
        if max_waiting < 0:
            raise ValueError(f"max_waiting = {max_waiting}: must be >= 0")
        self.cfg = cfg
        self.items = config_items(cfg)
        self.jobs = jobs
        self.max_runs = self.workers + max_waiting
        self._runs = threading.BoundedSemaphore(self.max_runs)
        # the cancel slots (module docstring): a free one for each admitted run
        self._free = queue.SimpleQueue()
        for slot in range(self.max_runs):
            self._free.put(slot)
        self._processes: tuple[Any, ...] = ()
        self._executor: Executor
        if jobs == 0:
            self._flags: Any = bytearray(self.max_runs)
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="explore")
            self.submit(warm_task, self.items)
            return
        ctx = multiprocessing.get_context("spawn")
        main = threading.current_thread() is threading.main_thread()
        gate = ctx.Event()
        self._flags = ctx.RawArray("b", self.max_runs)
        self._executor = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx,
                                             initializer=_init_worker,
                                             initargs=(os.getpid(), main, gate, self._flags))
        # workers are spawned on submit (module docstring): start them all now, here, with
        # SIGINT ignored from the first instruction on (the disposition is inherited), then
        # restore it and open the gate
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            for _ in range(jobs):
                self.submit(warm_task, self.items)
        finally:
            if main:
                signal.signal(signal.SIGINT, previous)
            gate.set()
        # the workers, all created by now (module docstring), for shutdown(wait=False);
        # ProcessPoolExecutor has no public list of them before Python 3.14
        self._processes = tuple((getattr(self._executor, "_processes", None) or {}).values())

    @property
    def workers(self) -> int:
        """Tasks that can run at once."""
        return max(1, self.jobs)

    def submit(self, fn: Callable[..., tuple[str, Any]], *args: Any) -> Future:
        """Submit a task (a module-level function of this module)."""
        return self._executor.submit(fn, *args)

    def simulate(self, q: SimulateQuery, client_gone: Callable[[], bool] | None = None,
                 full: bool = False) -> tuple[str, Any]:
        """Run ``q`` on a worker and wait for it (see :func:`simulate_task`).

        Parameters
        ----------
        q
            The run.
        client_gone
            Asked every 0.25 s while the run waits or runs: True cancels it (a
            queued run never starts, a running one stops at its next update)
            and gives ``("gone", "")``.

        Returns
        -------
        tuple
            ``(kind, payload)``; a pool that cannot run tasks (a worker died,
            the server is stopping) gives ``("internal", line)``.

        Raises
        ------
        Busy
            :attr:`max_runs` runs are already running or waiting.
        """
        if not self._runs.acquire(blocking=False):
            raise Busy(f"{self.max_runs} runs are already running or waiting for the "
                       f"{self.workers} worker{'s' if self.workers != 1 else ''}: try again in "
                       f"{RUN_RETRY_AFTER_S} s", RUN_RETRY_AFTER_S)
        slot = self._free.get_nowait()  # one per admitted run: never empty here
        self._flags[slot] = 0
        try:
            fut = self.submit(simulate_task, self.items, q, full, slot,
                              self._flags if self.jobs == 0 else None)
            while True:
                try:
                    kind, payload = fut.result(
                        timeout=None if client_gone is None else _CLIENT_POLL_S)
                    return ("gone", "") if kind == "cancelled" else (kind, payload)
                except TimeoutError:
                    if client_gone is not None and client_gone():
                        if fut.cancel():
                            return "gone", ""
                        self._flags[slot] = 1  # running: it stops at its next update
        except (BrokenExecutor, CancelledError, RuntimeError) as exc:
            return "internal", f"the workers cannot run it ({_one_line(exc)})"
        finally:
            self._free.put(slot)
            self._runs.release()

    def shutdown(self, wait: bool = True) -> None:
        """Cancel the queued tasks and stop the workers.

        Parameters
        ----------
        wait
            True: let the running tasks finish, and wait for them and the
            workers. False: do not wait; the worker processes are killed
            (their running tasks end as failed), so that nothing of the pool
            outlives the caller for long (the in-process thread of ``jobs=0``
            finishes its task).
        """
        if not wait:
            for proc in self._processes:
                try:
                    proc.kill()
                except (OSError, ValueError):  # already gone, or closed
                    pass
        self._executor.shutdown(wait=wait, cancel_futures=True)
