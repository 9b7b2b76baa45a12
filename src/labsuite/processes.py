"""Worker processes that die with their parent.

A ``concurrent.futures.ProcessPoolExecutor`` whose parent is killed (``kill -9``, the OOM killer, a
closed terminal) leaves its workers blocked on the call queue forever. :func:`process_pool` gives every
worker :func:`die_with_parent` as initializer:

* on Linux, ``prctl(PR_SET_PDEATHSIG, SIGKILL)``: the kernel kills the worker when the thread that
  created it ends (pools are created by the main thread of the labsuite process);
* everywhere, a watchdog thread that ends the worker within :data:`WATCHDOG_PERIOD_S` once the pool's
  process is gone or the worker was re-parented, the fallback where prctl is missing.

Imports the standard library only.
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time
from typing import Any

__all__ = ["process_pool", "die_with_parent", "WATCHDOG_PERIOD_S"]

#: Period of the parent-pid watchdog of a worker, in s.
WATCHDOG_PERIOD_S = 0.5

_PR_SET_PDEATHSIG = 1


def _set_pdeathsig() -> bool:
    """Ask the Linux kernel to SIGKILL this process when its parent dies (True when it accepted)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _watch_parent(parent_pid: int, ppid: int, period_s: float) -> None:
    while True:
        if os.getppid() != ppid or not _alive(parent_pid):
            os._exit(1)  # the parent died: nobody will read this worker's results
        time.sleep(period_s)


def die_with_parent(parent_pid: int, period_s: float = WATCHDOG_PERIOD_S) -> None:
    """Initializer of a worker process: end this process when ``parent_pid`` dies.

    Parameters
    ----------
    parent_pid : int
        Pid of the process that created the pool (``os.getpid()`` there).
    period_s : float
        Watchdog period in s.
    """
    _set_pdeathsig()
    ppid = os.getppid()  # the pool's process (fork, spawn) or the forkserver
    if ppid == 1 or not _alive(parent_pid):  # the parent died before prctl took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid, ppid, period_s), name="labsuite-parent-watchdog",
                     daemon=True).start()


def process_pool(max_workers: int, *, mp_context: Any = None) -> cf.ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` whose workers die with this process (see the module docstring).

    Parameters
    ----------
    max_workers : int
        Number of worker processes.
    mp_context : multiprocessing context, optional
        Start method (default: the platform's).

    Returns
    -------
    concurrent.futures.ProcessPoolExecutor
    """
    return cf.ProcessPoolExecutor(max_workers=max_workers, mp_context=mp_context, initializer=die_with_parent,
                                  initargs=(os.getpid(),))
