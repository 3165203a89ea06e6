"""Where tasks run: in this process, in local worker processes, or on a dask cluster.

fast-simplification is not thread-safe, so parallel work always runs in *processes*
(one thread each): ``concurrent.futures.ProcessPoolExecutor`` with the ``spawn`` start
method, or dask ``distributed`` workers.  A dask cluster started here has one thread
per worker; an external cluster (``address``) should be started with
``--nthreads 1`` for the same reason.

Every executor yields ``(task, result)`` pairs as tasks finish, so the runner can
write each shard as soon as it is done.

Example
-------
>>> results = list(run_tasks(abs, [-1, -2], kind="serial"))
>>> sorted(r for _, r in results)
[1, 2]
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from meshmark.errors import ConfigError

EXECUTOR_KINDS = ("serial", "local", "dask")
_ONE_THREAD = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def _single_threaded_children() -> Iterator[None]:
    """Children spawned inside this block start with one BLAS/OpenMP thread each."""
    saved = {name: os.environ.get(name) for name in _ONE_THREAD}
    for name in _ONE_THREAD:
        os.environ.setdefault(name, "1")
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _serial(function: Callable, tasks: Sequence[Any]) -> Iterator[tuple[Any, Any]]:
    for task in tasks:
        yield task, function(task)


def _local(function: Callable, tasks: Sequence[Any], workers: int) -> Iterator[tuple[Any, Any]]:
    context = multiprocessing.get_context("spawn")
    # The pool spawns its workers lazily, on submit: keep the one-thread environment for
    # the pool's whole life (measured: OpenBLAS threads of two workers competing for two
    # cores made every decimation and detection about 2x slower).
    with _single_threaded_children():
        yield from _local_pool(function, tasks, workers, context)


def _exit_with_parent(parent: int, interval: float = 1.0) -> None:
    """Worker initializer: exit as soon as the process that started the pool is gone, and leave
    Ctrl-C to it.

    A killed run (SIGTERM, SIGKILL, a closed terminal) would otherwise leave its workers
    computing their tasks for minutes, competing with whatever runs next.  Ctrl-C reaches every
    process of the terminal's group: the workers ignore it, and the run that started them stops
    them (:func:`_stop_workers`), so that no half-done task is reported as failed.
    """
    import signal
    import threading
    import time

    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(interval)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _stop_workers(pool: ProcessPoolExecutor, grace: float = 0.5) -> None:
    """Terminate a pool's worker processes now (their running tasks are lost), killing any that
    has not exited after ``grace`` seconds."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for process in processes:
        with contextlib.suppress(Exception):
            process.terminate()
    for process in processes:
        with contextlib.suppress(Exception):
            process.join(grace)
            if process.is_alive():
                process.kill()
                process.join(grace)


def _local_pool(function: Callable, tasks: Sequence[Any], workers: int, context) -> Iterator[tuple[Any, Any]]:
    pool = ProcessPoolExecutor(max_workers=min(workers, max(1, len(tasks))), mp_context=context,
                               initializer=_exit_with_parent, initargs=(os.getpid(),))
    finished = False
    try:
        # keep at most 2 tasks per worker in flight so an interruption loses little work
        pending = {}
        queue = list(tasks)
        queue.reverse()
        while queue or pending:
            while queue and len(pending) < 2 * workers:
                task = queue.pop()
                pending[pool.submit(function, task)] = task
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                task = pending.pop(future)
                yield task, future.result()
        finished = True
    finally:
        if not finished:  # interrupted (Ctrl-C), a task failed, or the caller stopped reading: stop now
            _stop_workers(pool)
        pool.shutdown(wait=finished, cancel_futures=True)


def _dask(
    function: Callable, tasks: Sequence[Any], workers: int, address: str | None
) -> Iterator[tuple[Any, Any]]:
    try:
        import distributed
    except ImportError:
        raise ConfigError("executor dask needs dask.distributed: pip install 'meshmark[dask]'") from None
    cluster = None
    if address:
        client = distributed.Client(address)
    else:
        with _single_threaded_children():
            cluster = distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
            )
        client = distributed.Client(cluster)
    try:
        futures = client.map(function, list(tasks), pure=False)
        by_key = {future.key: task for future, task in zip(futures, tasks, strict=True)}
        for future in distributed.as_completed(futures):
            yield by_key[future.key], future.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_tasks(
    function: Callable,
    tasks: Sequence[Any],
    *,
    kind: str = "serial",
    workers: int = 1,
    address: str | None = None,
) -> Iterator[tuple[Any, Any]]:
    """Run ``function(task)`` for every task; yield ``(task, result)`` as each finishes.

    Parameters
    ----------
    function : callable
        A module-level function (it is pickled by reference for worker processes).
    tasks : sequence
        Picklable task descriptions.
    kind : {"serial", "local", "dask"}
    workers : int
        Worker processes (``local``, and a dask cluster started here).
    address : str, optional
        Scheduler address of an existing dask cluster (``tcp://host:8786``).
    """
    if kind not in EXECUTOR_KINDS:
        raise ConfigError(f"unknown executor {kind!r}; choose one of {', '.join(EXECUTOR_KINDS)}")
    if not tasks:
        return iter(())
    if kind == "serial":
        return _serial(function, tasks)
    if kind == "local":
        return _local(function, tasks, workers)
    return _dask(function, tasks, workers, address)
