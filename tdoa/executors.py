"""Where the Monte Carlo and sweep tasks run: serially, in local processes, or on Dask.

One Protocol, :class:`Executor`, with two verbs:

- ``map_unordered(fn, tasks)`` yields ``(index, fn(tasks[index]))`` pairs **as each task
  finishes** (completion order). The sweep runner uses it so that a finished chunk is
  written to disk at once, whatever the others are doing.
- ``map(fn, tasks)`` yields ``fn(task)`` **in task order** (the same contract as
  ``concurrent.futures.Executor.map``), so every executor here can also be passed to
  :func:`tdoa.simulate.run_monte_carlo` as its ``executor``.

``fn`` must be a module-level function and the tasks picklable (they cross a process
boundary, or a network for Dask). Results never depend on the executor: every task
carries its own seed (a child of ``numpy.random.SeedSequence``), never worker state.

Executors are context managers; :meth:`close` releases their workers. When the
consumer stops early (an exception, ``KeyboardInterrupt``, ``generator.close()``),
the pending tasks are cancelled and the running ones abandoned (local worker
processes are terminated), so Ctrl-C returns promptly.

Dask is an optional dependency (``pip install "tdoa[dask]"``), imported only when a
:class:`DaskExecutor` first runs a task.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Protocol, TypeVar, runtime_checkable

from ._validate import as_integer

__all__ = [
    "Executor",
    "SerialExecutor",
    "ProcessExecutor",
    "DaskExecutor",
    "make_executor",
    "require_dask",
    "EXECUTORS",
    "CLUSTER_LOGGERS",
    "quiet_cluster_logs",
]

T = TypeVar("T")
R = TypeVar("R")

#: Names accepted by :func:`make_executor` (and ``tdoa sweep --executor``).
EXECUTORS = ("serial", "processes", "dask")


@runtime_checkable
class Executor(Protocol):
    """Runs ``fn`` over tasks; see the module docstring for the contract."""

    def map_unordered(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[tuple[int, R]]:
        """Yield ``(index, fn(tasks[index]))`` as each task finishes."""
        ...

    def map(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[R]:
        """Yield ``fn(task)`` in task order."""
        ...

    def close(self) -> None:
        """Release the workers (idempotent)."""
        ...


class _Base:
    """``map`` in task order on top of ``map_unordered``, and the context-manager protocol."""

    workers: int = 1

    def map_unordered(self, fn, tasks):  # pragma: no cover - overridden
        raise NotImplementedError

    def map(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[R]:
        """Yield ``fn(task)`` in task order (results that finish early are buffered)."""
        tasks = list(tasks)
        pending: dict[int, R] = {}
        nxt = 0
        gen = self.map_unordered(fn, tasks)
        try:
            for i, result in gen:
                pending[i] = result
                while nxt in pending:
                    yield pending.pop(nxt)
                    nxt += 1
        finally:
            gen.close()

    def close(self) -> None:
        """Nothing to release."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SerialExecutor(_Base):
    """Every task in this process, one after the other (debugging, tests, monkeypatching)."""

    workers = 1

    def map_unordered(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[tuple[int, R]]:
        """Yield ``(i, fn(tasks[i]))`` for i = 0, 1, ... (completion order is task order)."""
        for i, task in enumerate(tasks):
            yield i, fn(task)

    def __repr__(self) -> str:
        return "SerialExecutor()"


def _alive(pid: int) -> bool:
    """Whether process ``pid`` still runs (a zombie, killed but not yet reaped, counts as dead)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except (OSError, IndexError):
        return True


def _worker_init(main_pid: int) -> None:
    """Worker initialiser: Ctrl-C is the main process's to handle (it terminates the workers);
    and a worker exits once the main process has died (e.g. SIGKILL). Without that, a pool's
    workers outlive a killed main for ever: their parent is the forkserver, which itself stays
    up while any worker holds its "alive" pipe. Workers never write files, so nothing is lost."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch() -> None:
        while _alive(main_pid):
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="tdoa-orphan-watch", daemon=True).start()


def _start_method() -> str:
    # forkserver (spawn where it is unavailable): forking a process that already runs
    # threads (a Rerun recording, a BLAS pool, Dask's event loop) can deadlock.
    return "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"


class ProcessExecutor(_Base):
    """Local worker processes (``concurrent.futures.ProcessPoolExecutor``, forkserver), one per core.

    Parameters
    ----------
    workers : int, optional
        Number of processes (default ``os.cpu_count()``).
    preload : tuple of str
        Modules the forkserver imports once, before it forks the workers (default
        ``("tdoa.simulate",)``: the workers then start without each importing numpy, scipy, cvxpy
        and pandas; docs/performance.md).
        Takes effect only if this process has not started its forkserver yet.

    The pool starts on the first task and is reused until :meth:`close`. Workers ignore
    SIGINT; when the consumer stops early the parent cancels the queue and terminates
    them, and the next call starts a fresh pool.
    """

    def __init__(self, workers: int | None = None, *, preload: tuple[str, ...] = ("tdoa.simulate",)) -> None:
        workers = (os.cpu_count() or 1) if workers is None else workers
        workers = as_integer(workers, "workers", 1)
        self.workers = workers
        self.preload = tuple(preload)
        self._pool: ProcessPoolExecutor | None = None

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            ctx = multiprocessing.get_context(_start_method())
            if self.preload and _start_method() == "forkserver":
                ctx.set_forkserver_preload(list(self.preload))
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=ctx, initializer=_worker_init, initargs=(os.getpid(),)
            )
        return self._pool

    def map_unordered(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[tuple[int, R]]:
        """Yield ``(i, fn(tasks[i]))`` as the worker processes finish them."""
        pool = self._get_pool()
        futures = {pool.submit(fn, task): i for i, task in enumerate(tasks)}
        done_all = False
        try:
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in sorted(done, key=futures.__getitem__):
                    yield futures[fut], fut.result()
            done_all = True
        finally:
            if not done_all:
                self._abort()

    def _abort(self) -> None:
        """Cancel what is queued and terminate the workers (they may be mid-task)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
        if terminate is not None:
            terminate()
            return
        processes = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in processes:
            if proc.is_alive():
                proc.terminate()
        for proc in processes:
            proc.join(timeout=5)
        # The pool's manager thread closes its wake-up pipe as it winds down; CPython 3.11's exit hook for process
        # pools writes to that pipe without the pool's lock, so a close racing it prints an OSError traceback.
        # Joined here, the thread has closed the pipe (the hook then skips it).
        manager = getattr(pool, "_executor_manager_thread", None)
        if manager is not None:
            manager.join(timeout=5)

    def close(self) -> None:
        """Shut the pool down (waits for running tasks)."""
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    def __repr__(self) -> str:
        return f"ProcessExecutor(workers={self.workers})"


DASK_MISSING = 'the Dask executor needs dask.distributed: pip install "tdoa[dask]" (or "dask[distributed]")'


def require_dask():
    """The ``distributed`` module, or an ``ImportError`` saying how to install it."""
    try:
        import distributed
    except ImportError as exc:
        raise ImportError(DASK_MISSING) from exc
    return distributed


def _ignore_sigint_plugin(dist):
    """A worker plugin for the local cluster: Ctrl-C in a terminal reaches its worker processes too
    (same process group), where it would print a traceback each; the client handles it instead."""

    class IgnoreSigint(dist.WorkerPlugin):
        name = "tdoa-ignore-sigint"

        def setup(self, worker) -> None:
            import signal
            import threading

            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, signal.SIG_IGN)

    return IgnoreSigint()


#: The loggers a local cluster's shutdown writes to: distributed's own, and tornado's, whose event loop logs a
#: callback that fails while the cluster stops ("Exception in callback ...", with a traceback).
CLUSTER_LOGGERS = ("distributed", "tornado.application")


def quiet_cluster_logs() -> None:
    """Only CRITICAL records from :data:`CLUSTER_LOGGERS` in this process from now on.

    For a cluster's shutdown, and for a program that stops its cluster and exits (the sweep's command line
    after Ctrl-C): a callback still pending on the event loop must not print a traceback after the
    program's last line, the resume command.
    """
    for name in CLUSTER_LOGGERS:
        logging.getLogger(name).setLevel(logging.CRITICAL)


class DaskExecutor(_Base):
    """Tasks on a Dask cluster: ``distributed.Client(scheduler)``, or a local cluster.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler, e.g. ``"tcp://HOST:8786"``; its workers must have
        ``tdoa`` installed (the same version, for identical results). ``None`` starts a
        ``distributed.LocalCluster`` on loopback (``workers`` processes, one thread each,
        no dashboard) and stops it on :meth:`close`.
    workers : int, optional
        Workers of the local cluster (default ``os.cpu_count()``); ignored with ``scheduler``.

    The client connects on the first task. Results are gathered to this process (the
    workers never write files, so they need no shared file system).
    """

    def __init__(self, scheduler: str | None = None, *, workers: int | None = None) -> None:
        if scheduler is not None and (not isinstance(scheduler, str) or "://" not in scheduler):
            raise ValueError(f"scheduler must be an address like 'tcp://HOST:8786'; got {scheduler!r}")
        workers = (os.cpu_count() or 1) if workers is None else workers
        workers = as_integer(workers, "workers", 1)
        self.scheduler = scheduler
        self.workers = workers
        self._client: Any = None
        self._cluster: Any = None

    @property
    def client(self):
        """The ``distributed.Client`` (created, with its local cluster if any, on first access)."""
        if self._client is None:
            dist = require_dask()
            if self.scheduler is None:
                self._cluster = dist.LocalCluster(
                    n_workers=self.workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                    # the scheduler's HTTP server (health, metrics) runs even without a dashboard and
                    # defaults to port 8787: a random port, so two clusters never collide or warn
                    scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                )
                self._client = dist.Client(self._cluster)
                self._client.register_plugin(_ignore_sigint_plugin(dist))
            else:
                self._client = dist.Client(self.scheduler)
            self.workers = max(1, len(self._client.scheduler_info().get("workers", {})) or self.workers)
        return self._client

    def map_unordered(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[tuple[int, R]]:
        """Yield ``(i, fn(tasks[i]))`` as the Dask workers finish them."""
        dist = require_dask()
        client = self.client
        tasks = list(tasks)
        if not tasks:
            return
        futures = client.map(fn, tasks, pure=False)
        index = {fut.key: i for i, fut in enumerate(futures)}
        done_all = False
        try:
            for fut in dist.as_completed(futures):
                yield index[fut.key], fut.result()
            done_all = True
        finally:
            if not done_all:
                client.cancel(futures)

    def close(self) -> None:
        """Close the client, and the local cluster if this executor started one.

        A local cluster's shutdown is silenced first (its workers and this process log at
        CRITICAL only from then on, :func:`quiet_cluster_logs`; this process's levels are restored
        after it): a worker stopped in the middle of a heartbeat would otherwise log an ERROR with
        a traceback (``Failed to communicate with scheduler during heartbeat``), which after Ctrl-C
        buries the resume command.
        """
        client, cluster = self._client, self._cluster
        self._client = self._cluster = None
        if cluster is not None and client is not None:
            with contextlib.suppress(Exception):  # a broken cluster is closed all the same
                client.run(quiet_cluster_logs, on_error="ignore")
        if client is not None:
            client.close()
        if cluster is not None:
            loggers = [logging.getLogger(name) for name in CLUSTER_LOGGERS]  # the scheduler and nannies run here
            levels = [logger.level for logger in loggers]
            quiet_cluster_logs()
            try:
                cluster.close()
            finally:
                for logger, level in zip(loggers, levels, strict=True):
                    logger.setLevel(level)

    def __repr__(self) -> str:
        where = self.scheduler or f"LocalCluster({self.workers} workers)"
        return f"DaskExecutor({where})"


def make_executor(name: str | Executor | None = None, *, scheduler: str | None = None, workers: int | None = None):
    """An executor from its name: ``"serial"``, ``"processes"`` (the default, ``None``) or ``"dask"``.

    An object that already has ``map_unordered`` is returned unchanged. ``scheduler``
    is only valid with ``"dask"``.
    """
    if name is not None and not isinstance(name, str):
        if not callable(getattr(name, "map_unordered", None)):
            raise ValueError(f"executor must be one of {EXECUTORS} or an Executor; got {name!r}")
        return name
    name = "processes" if name is None else name
    if name not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}; got {name!r}")
    if scheduler is not None and name != "dask":
        raise ValueError(f"scheduler = {scheduler!r} needs executor 'dask'; got executor {name!r}")
    if name == "serial":
        return SerialExecutor()
    if name == "processes":
        return ProcessExecutor(workers)
    return DaskExecutor(scheduler, workers=workers)
