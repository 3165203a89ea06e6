"""Where tasks run: in this process, in local worker processes, or on a dask cluster.

fast-simplification is not thread-safe, so parallel work always runs in *processes*
(one thread each): ``concurrent.futures.ProcessPoolExecutor`` with the ``spawn`` start
method, or dask ``distributed`` workers.  A dask cluster started here has one thread
per worker; an external cluster (``address``) must be started with ``--nthreads 1`` for the
same reason, and with the same package versions as the client: both are checked before any
task is sent (:func:`check_cluster`).  Mesh files go to dask workers by content, a failed dask
task is retried once, and the dashboard's address is printed.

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


def _local(function: Callable, tasks: Sequence[Any], workers: int,
           pool: ProcessPoolExecutor | None = None) -> Iterator[tuple[Any, Any]]:
    if pool is not None:
        yield from _local_pool(function, tasks, workers, pool)
        return
    with local_pool(min(workers, max(1, len(tasks)))) as started:
        yield from _local_pool(function, tasks, workers, started)


@contextlib.contextmanager
def local_pool(workers: int, warm_up: Callable[[], None] | None = None) -> Iterator[ProcessPoolExecutor]:
    """Start ``workers`` spawned worker processes now, ahead of their tasks.

    A run starts its pool before it checks its config and meshes, so that the workers' start
    (a new interpreter each, and ``warm_up``, which imports the task code's modules) overlaps
    the parent's checks instead of following them.  The pool is shut down when the block ends.

    Parameters
    ----------
    workers : int
        Number of worker processes.
    warm_up : callable, optional
        A module-level function each worker calls as it starts (its errors are left to the
        first task, which meets them again).
    """
    context = multiprocessing.get_context("spawn")
    # The one-thread environment is kept for the pool's whole life (measured: OpenBLAS threads
    # of two workers competing for two cores made every decimation and detection about 2x slower).
    with _single_threaded_children():
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_start_worker,
                                   initargs=(os.getpid(), warm_up))
        finished = False
        try:
            with _children_ignore_ctrl_c():
                for _ in range(workers):  # the executor spawns one process per submit while none is idle
                    pool.submit(os.getpid)
            yield pool
            finished = True
        finally:
            if not finished:
                stop_workers(pool)
            # idle workers exit on their own while the caller goes on (the interpreter joins them
            # at exit); a run's report need not wait for them
            pool.shutdown(wait=False, cancel_futures=True)


@contextlib.contextmanager
def _children_ignore_ctrl_c() -> Iterator[None]:
    """Processes started inside this block ignore SIGINT from their first instruction (an ignored
    signal stays ignored across exec): a Ctrl-C while a worker is still starting would otherwise
    print its interpreter's traceback; the run that started the workers stops them."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _start_worker(parent: int, warm_up: Callable[[], None] | None) -> None:
    """Worker initializer: :func:`_exit_with_parent`, then ``warm_up()``."""
    _exit_with_parent(parent)
    if warm_up is not None:
        with contextlib.suppress(Exception):
            warm_up()


def _exit_with_parent(parent: int, interval: float = 1.0) -> None:
    """Worker initializer: exit as soon as the process that started the pool is gone, and leave
    Ctrl-C to it.

    A killed run (SIGTERM, SIGKILL, a closed terminal) would otherwise leave its workers
    computing their tasks for minutes, competing with whatever runs next.  Ctrl-C reaches every
    process of the terminal's group: the workers ignore it, and the run that started them stops
    them (:func:`stop_workers`), so that no half-done task is reported as failed.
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


def stop_workers(pool: ProcessPoolExecutor, grace: float = 0.5) -> None:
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


def _local_pool(function: Callable, tasks: Sequence[Any], workers: int,
                pool: ProcessPoolExecutor) -> Iterator[tuple[Any, Any]]:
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
            stop_workers(pool)  # the pool's owner (local_pool) shuts it down


#: packages whose versions must match between the client and every dask worker (the rows depend
#: on them); python, dask and distributed are compared too
CHECKED_PACKAGES = ("meshmark", "numpy", "scipy", "fast_simplification", "pymeshlab", "numba", "cloudpickle")
_LOCAL_COPIES: dict[str, str] = {}  # on a worker: sha256 of a shipped file -> its local copy


def _client_versions(client) -> dict[str, dict[str, str | None]]:
    """The versions dask reports, client and workers alike (a separate function: tests replace it)."""
    return client.get_versions(packages=list(CHECKED_PACKAGES))


def check_cluster(client, log: Callable[[str], None] | None = print) -> int:
    """Refuse a dask cluster meshmark cannot trust; return its number of workers.

    Every worker must run one thread (fast-simplification is not thread-safe) and the same
    versions of python, dask, distributed and :data:`CHECKED_PACKAGES` as this client.

    Raises
    ------
    ConfigError
        One line naming the first worker at fault and what to do.
    """
    workers = client.scheduler_info(n_workers=-1).get("workers", {})
    if not workers:
        client.wait_for_workers(1, timeout=60)
        workers = client.scheduler_info(n_workers=-1).get("workers", {})
    for address, worker in sorted(workers.items()):
        threads = int(worker.get("nthreads", 1))
        if threads != 1:
            raise ConfigError(
                f"dask worker {address} runs {threads} threads; meshmark needs one thread per worker "
                "(fast-simplification is not thread-safe): start the workers with --nthreads 1"
            )
    versions = _client_versions(client)
    mine = {**versions["client"]["packages"]}
    for address, info in sorted(versions["workers"].items()):
        theirs = info.get("packages", {}) if isinstance(info, dict) else {}
        for package, version in mine.items():
            if package in theirs and theirs[package] != version:
                raise ConfigError(
                    f"dask worker {address} has {package} {theirs[package] or 'not installed'}, this "
                    f"client {version or 'not installed'}; "
                    "install the same versions on every worker (the rows depend on them)"
                )
    if log is not None:
        log(f"dask: {len(workers)} workers, one thread each; dashboard: {client.dashboard_link or 'none'}")
    return len(workers)


def _run_shipping_files(function: Callable, task: Any, files: dict[str, bytes]) -> Any:
    """On a worker: replace every top-level value of ``task`` that names a shipped file by a local
    copy of its content (written once per worker process), then run ``function``."""
    import hashlib
    import tempfile
    from pathlib import Path

    local: dict[str, str] = {}
    for path, content in files.items():
        digest = hashlib.sha256(content).hexdigest()
        copy = _LOCAL_COPIES.get(digest)
        if copy is None or not os.path.isfile(copy):
            folder = Path(tempfile.gettempdir()) / f"meshmark-dask-{os.getpid()}"
            folder.mkdir(parents=True, exist_ok=True)
            target = folder / (digest[:16] + "".join(Path(path).suffixes[-2:]))  # .ply, or .ply.gz
            partial = target.with_name(f".{target.name}.tmp")
            partial.write_bytes(content)
            os.replace(partial, target)
            copy = _LOCAL_COPIES[digest] = str(target)
        local[path] = copy
    if isinstance(task, dict):
        task = {k: local.get(v, v) if isinstance(v, str) else v for k, v in task.items()}
    return function(task)


def _dask(
    function: Callable, tasks: Sequence[Any], workers: int, address: str | None,
    files: dict[str, bytes] | None = None, log: Callable[[str], None] | None = print,
) -> Iterator[tuple[Any, Any]]:
    try:
        import distributed
    except ImportError:
        raise ConfigError("executor dask needs dask.distributed: pip install 'meshmark[dask]'") from None
    import importlib.util

    cluster = None
    if address:
        try:
            client = distributed.Client(address)
        except OSError as exc:  # refused, timed out, unknown host
            raise ConfigError(f"cannot reach the dask scheduler at {address} ({exc}); check the address, or "
                              "start one: dask scheduler, then dask worker ADDRESS --nthreads 1") from None
    else:
        # the dashboard needs bokeh; without it, none rather than a warning from every run
        dashboard = "127.0.0.1:0" if importlib.util.find_spec("bokeh") is not None else None
        with _single_threaded_children():
            cluster = distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=dashboard
            )
        client = distributed.Client(cluster)
    try:
        check_cluster(client, log)
        # by content: a worker need not see the client's files at the same path, or at all
        shipped = {path: client.scatter(content, broadcast=False) for path, content in (files or {}).items()}
        futures = [client.submit(_run_shipping_files, function, task, shipped, pure=False, retries=1)
                   for task in tasks]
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
    files: dict[str, bytes] | None = None,
    log: Callable[[str], None] | None = print,
    pool: ProcessPoolExecutor | None = None,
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
    files : dict, optional
        ``dask`` only: file path -> content.  Each content is sent to the workers once, and a
        task value equal to one of these paths reaches ``function`` as the path of a local copy
        on the worker, so workers need no shared disk.
    log : callable, optional
        ``dask`` only: receives the line naming the cluster and its dashboard (default print).
    pool : ProcessPoolExecutor, optional
        ``local`` only: workers already started by :func:`local_pool` (the caller shuts them down).

    Raises
    ------
    ConfigError
        Unknown kind; for ``dask``, a worker with more than one thread or other package versions
        (:func:`check_cluster`).  A dask task that fails is retried once before its error is raised.
    """
    if kind not in EXECUTOR_KINDS:
        raise ConfigError(f"unknown executor {kind!r}; choose one of {', '.join(EXECUTOR_KINDS)}")
    if not tasks:
        return iter(())
    if kind == "serial":
        return _serial(function, tasks)
    if kind == "local":
        return _local(function, tasks, workers, pool)
    return _dask(function, tasks, workers, address, files, log)
