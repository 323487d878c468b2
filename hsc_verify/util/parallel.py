"""The parallel executor of every sweep (the maps, the studies): joblib calls on loky,
Dask or in sequence, their results yielded as they finish (:func:`execute`)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any

__all__ = ["BACKENDS", "execute", "worker_count"]

BACKENDS = ("loky", "dask", "sequential")


def worker_count(n_jobs: int) -> int:
    """Workers of ``n_jobs``: -1 is every core this process may use (joblib's count)."""
    import joblib

    return joblib.cpu_count() if n_jobs == -1 else max(1, int(n_jobs))


def execute(calls: Iterable[Any], backend: str, n_jobs: int, scheduler: str | None,
            client: Any, n_tasks: int) -> Iterator[Any]:
    """Run joblib calls on the chosen backend, yielding results as they finish.

    The sweep engine shared by the maps and the studies (evaluate,
    estimation, conflicts, friction).

    Parameters
    ----------
    calls
        ``joblib.delayed`` calls (module-level functions, picklable arguments).
    backend
        ``"loky"`` (processes on this machine, one BLAS thread each), ``"dask"``
        (a ``distributed`` cluster) or ``"sequential"``.
    n_jobs
        Workers (-1: all cores); loky uses at most ``n_tasks``.
    scheduler
        Address of a Dask scheduler (``backend="dask"``; without it and without
        ``client`` a ``LocalCluster`` of ``n_jobs`` single-threaded processes).
    client
        An existing ``distributed.Client`` (``backend="dask"``).
    n_tasks
        The number of calls (bounds the loky workers).

    Yields
    ------
    object
        Each call's return value, in completion order.

    Notes
    -----
    Each task run in a worker process (loky, a local Dask cluster) first
    arms :func:`hsc_verify.util.orphans.die_with` on this process, so that
    the workers end with it even when it is SIGKILLed (no clean-up runs
    then), also those that only start their first task after it was killed;
    workers on another machine (a remote scheduler's) are left alone.
    """
    import joblib

    if backend != "sequential":
        calls = _guarded_calls(calls)
    if backend == "sequential":
        yield from joblib.Parallel(n_jobs=1, backend="sequential",
                                   return_as="generator_unordered")(calls)
        return
    if backend == "loky":
        jobs = worker_count(n_jobs)
        jobs = min(jobs, n_tasks)
        if jobs == 1:
            yield from execute(calls, "sequential", 1, None, None, n_tasks)
            return
        with joblib.parallel_config(backend="loky", inner_max_num_threads=1):
            yield from joblib.Parallel(n_jobs=jobs, return_as="generator_unordered",
                                       batch_size=1)(calls)
        return
    # dask: the same joblib calls through joblib's Dask backend
    from distributed import Client, LocalCluster

    own: list[Any] = []
    try:
        if client is None:
            if scheduler:
                client = Client(scheduler, set_as_default=False)
            else:
                workers = worker_count(n_jobs)
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                       processes=True, dashboard_address=None)
                own.append(cluster)
                client = Client(cluster, set_as_default=False)
            own.insert(0, client)
        with joblib.parallel_config(backend="dask", client=client):
            yield from joblib.Parallel(return_as="generator_unordered", batch_size=1)(calls)
    finally:
        for obj in own:
            obj.close()


def _guarded_calls(calls: Iterable[Any]) -> Iterator[Any]:
    import joblib

    from .orphans import ProcessId

    caller = ProcessId.current()
    for func, args, kwargs in calls:
        yield joblib.delayed(_guarded)(caller, func, args, kwargs)


def _guarded(caller: Any, func: Any, args: tuple, kwargs: dict[str, Any]) -> Any:
    """Run one task in a worker that ends when ``caller`` (a
    :class:`~hsc_verify.util.orphans.ProcessId` on this machine) has ended or ends."""
    from .orphans import die_with

    die_with(caller)
    return func(*args, **kwargs)
