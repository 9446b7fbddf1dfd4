"""Where sweep points run: in-process, on a process pool, or on a Dask cluster.

Each executor maps a picklable ``function`` over ``tasks`` and yields
``(index, result)`` pairs as the points finish (not in order), so the caller can
show progress. ``function`` is expected to catch its own errors and return them;
a worker that dies gives ``{"status": "failed", "error": ...}`` for its point.
"""

from __future__ import annotations

import logging
import multiprocessing
import signal
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Callable, Iterator, Sequence

import threadpoolctl

EXECUTORS = ("local", "process", "dask")
_LIMITS = None  # a pool worker's thread limits, kept alive for its lifetime


def choose(executor: str = "local", jobs: int | None = None, scheduler: str | None = None) -> str:
    """The executor to use: Dask if a scheduler is named, a pool if ``jobs`` > 1."""
    if scheduler:
        return "dask"
    if executor == "local" and jobs is not None and jobs > 1:
        return "process"
    return executor


def run(
    function: Callable[[Any], dict],
    tasks: Sequence[Any],
    executor: str = "local",
    jobs: int | None = None,
    scheduler: str | None = None,
) -> Iterator[tuple[int, dict]]:
    """Yield ``(index, function(tasks[index]))`` as points finish on ``executor``."""
    if executor == "local":
        return ((i, function(task)) for i, task in enumerate(tasks))
    if executor == "process":
        return _pool(function, tasks, jobs)
    if executor == "dask":
        return _dask(function, tasks, jobs, scheduler)
    raise ValueError(f"executor {executor!r}: expected one of {', '.join(EXECUTORS)}")


def _failed(exc: BaseException) -> dict:
    return {"status": "failed", "error": f"worker failed: {type(exc).__name__}: {exc}"}


def _init_worker() -> None:
    """Pool worker initializer: one BLAS/OpenMP thread, and Ctrl-C left to the parent.

    The points are small (step responses, short simulations); BLAS threads in every
    worker oversubscribe the cores, and the threading overhead of small matrices
    exceeds their gain (200-point benchmark: 0.83x with them, about 1.4x without).
    A Ctrl-C reaches the whole process group: the parent stops the sweep (keeping
    the finished points), so the workers ignore it instead of printing tracebacks.
    """
    global _LIMITS
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler (which raises)
    _LIMITS = threadpoolctl.threadpool_limits(limits=1)


def _pool(function: Callable[[Any], dict], tasks: Sequence[Any], jobs: int | None) -> Iterator[tuple[int, dict]]:
    # fork keeps kinds registered at run time (notebooks, tests) visible to the workers
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if "fork" in methods else None)
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=_init_worker) as pool:
        futures = {pool.submit(function, task): i for i, task in enumerate(tasks)}
        try:
            for future in as_completed(futures):
                try:
                    yield futures[future], future.result()
                except Exception as exc:  # a worker died: the point failed, the sweep goes on
                    yield futures[future], _failed(exc)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _dask(function: Callable[[Any], dict], tasks: Sequence[Any], jobs: int | None, scheduler: str | None) -> Iterator[tuple[int, dict]]:
    from distributed import Client, LocalCluster
    from distributed import as_completed as dask_completed

    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="10s")
    else:
        cluster = LocalCluster(n_workers=jobs or 2, threads_per_worker=1, dashboard_address=":0",
                               silence_logs=logging.ERROR)
        client = Client(cluster)
    try:
        futures = client.map(function, list(tasks), pure=False)
        index = {future.key: i for i, future in enumerate(futures)}
        for future in dask_completed(futures):
            try:
                yield index[future.key], future.result()
            except Exception as exc:
                yield index[future.key], _failed(exc)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
