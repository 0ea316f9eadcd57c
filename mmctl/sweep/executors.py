"""Where chunks run: ``local`` (processes on this machine) or ``dask`` (a dask.distributed cluster).

Both take the same :class:`~mmctl.sweep.evaluate.ChunkJob` objects and return the same
rows: the members and their order are fixed by the spec before any executor is involved,
and a member's evaluation is deterministic, so the results do not depend on the executor
or the number of workers.

``local``
    ``workers = 1`` evaluates the chunks in this process, one after the other;
    ``workers >= 2`` uses a :class:`concurrent.futures.ProcessPoolExecutor` (``fork`` on
    Linux: the workers start with mmctl already imported).  Each worker dies with its
    parent: ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` through ctypes on Linux, elsewhere a
    thread that polls the parent's pid once a second.  So ``kill -9`` of the sweep leaves
    no orphan computing.
``dask``
    A :class:`dask.distributed.Client` on the scheduler address given, or on a
    ``LocalCluster(n_workers=workers, threads_per_worker=1)`` when none is; the workers
    must be able to import the same mmctl.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator

from mmctl.errors import MmctlInputError

__all__ = ["EXECUTORS", "make_executor", "LocalExecutor", "DaskExecutor"]

EXECUTORS = ("local", "dask")
_PR_SET_PDEATHSIG = 1


def _die_with_parent(parent_pid: int) -> None:
    """Worker initializer: end this process when ``parent_pid`` ends."""
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)
    if not armed:
        def watch():
            while True:
                time.sleep(1.0)
                if os.getppid() != parent_pid:
                    os._exit(1)

        threading.Thread(target=watch, daemon=True, name="mmctl-parent-watch").start()


class LocalExecutor:
    """Chunks on this machine: in this process (``workers = 1``) or a pool of processes."""

    name = "local"

    def __init__(self, workers: int = 1):
        self.workers = int(workers)
        self._pool = None

    def map_unordered(self, fn: Callable, jobs: Iterable) -> Iterator:
        """``fn(job)`` for every job, yielded as they finish."""
        jobs = list(jobs)
        if self.workers == 1 or len(jobs) <= 1:
            for job in jobs:
                yield fn(job)
            return
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        method = "fork" if sys.platform.startswith("linux") else "spawn"
        self._pool = ProcessPoolExecutor(max_workers=min(self.workers, len(jobs)), mp_context=multiprocessing.get_context(method),
                                         initializer=_die_with_parent, initargs=(os.getpid(),))
        futures = [self._pool.submit(fn, job) for job in jobs]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            self.close()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor:
    """Chunks on a dask.distributed cluster (the scheduler at ``scheduler``, or a LocalCluster)."""

    name = "dask"

    def __init__(self, workers: int = 2, scheduler: str | None = None):
        import logging

        try:
            from dask.distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - dask[distributed] is a dependency
            raise MmctlInputError("--executor", f"dask executor needs dask[distributed]: {exc}") from None
        self.cluster = None
        if scheduler:
            try:
                self.client = Client(scheduler, timeout=30)
            except (OSError, TimeoutError, ValueError) as exc:
                raise MmctlInputError("--scheduler", f"cannot connect to the Dask scheduler {scheduler!r}: {exc}") from None
        else:
            self.cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                                        dashboard_address=None, silence_logs=logging.ERROR)
            self.client = Client(self.cluster)

    def map_unordered(self, fn: Callable, jobs: Iterable) -> Iterator:
        from dask.distributed import as_completed

        futures = self.client.map(fn, list(jobs), pure=False)
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            self.client.cancel(futures)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def make_executor(executor: str = "local", *, workers: int | None = None, scheduler: str | None = None):
    """An executor by name (``"local"`` or ``"dask"``); ``workers`` defaults to the machine's CPUs (local)
    or 2 (dask LocalCluster)."""
    if executor not in EXECUTORS:
        raise MmctlInputError("--executor", f"unknown executor {executor!r}; expected one of {', '.join(EXECUTORS)}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise MmctlInputError("--workers", f"must be a positive integer, got {workers!r}")
    if scheduler and executor != "dask":
        raise MmctlInputError("--scheduler", "a scheduler address is for --executor dask")
    if executor == "local":
        return LocalExecutor(workers or (os.cpu_count() or 1))
    return DaskExecutor(workers or 2, scheduler)
