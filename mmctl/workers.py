"""Process pools whose workers die with their parent (``reproduce``, sweeps).

:func:`worker_pool` is a :class:`concurrent.futures.ProcessPoolExecutor` whose workers

* ask the kernel to kill them when the parent dies (Linux ``prctl(PR_SET_PDEATHSIG,
  SIGKILL)`` through ``ctypes``), so a ``kill -9`` of the parent leaves no orphan writing
  files;
* run a watchdog thread that exits the worker when the parent process is gone (the
  portable fallback: checked every :data:`WATCHDOG_PERIOD` seconds);
* ignore SIGINT: a Ctrl-C reaches the whole process group, and the parent decides (it
  terminates the workers and finishes its manifest as ``interrupted``).

Leaving the ``with`` block on an exception (an interrupt included) terminates the
workers at once instead of waiting for their tasks.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager

__all__ = ["worker_pool", "die_with_parent", "WATCHDOG_PERIOD"]

#: Seconds between two checks of the worker's watchdog that the parent still lives.
WATCHDOG_PERIOD = 0.5
_PR_SET_PDEATHSIG = 1


def _parent_alive(parent_pid: int) -> bool:
    if os.getppid() != parent_pid:
        return False
    try:
        os.kill(parent_pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def die_with_parent(parent_pid: int) -> None:
    """Worker initializer: die when process ``parent_pid`` dies; ignore SIGINT (the parent handles it)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the watchdog alone
        pass
    if not _parent_alive(parent_pid):  # the parent died before prctl took effect
        os._exit(1)

    def watchdog():
        while True:
            time.sleep(WATCHDOG_PERIOD)
            if not _parent_alive(parent_pid):
                os._exit(1)

    threading.Thread(target=watchdog, name="mmctl-parent-watchdog", daemon=True).start()


@contextmanager
def worker_pool(max_workers: int):
    """A process pool whose workers die with this process; terminated at once on an exception.

    Parameters
    ----------
    max_workers : int
        Number of worker processes (>= 1).
    """
    pool = ProcessPoolExecutor(max_workers=max_workers, initializer=die_with_parent, initargs=(os.getpid(),))
    try:
        yield pool
    except BaseException:
        processes = list(getattr(pool, "_processes", {}).values())
        for p in processes:
            try:
                p.terminate()
            except (OSError, AttributeError):
                pass
        pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            try:
                p.join(timeout=5)
            except (OSError, AssertionError, AttributeError):
                pass
        raise
    else:
        pool.shutdown(wait=True)
