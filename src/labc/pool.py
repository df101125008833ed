"""Local process pools, shared by ``labc sweep``'s local workers and the sampled batch engine.

A pool's processes start from a clean parent (forkserver where there is one, else spawn:
never a fork of a process that may run Numba's threads), ignore Ctrl-C (the parent
handles it and ends them with :func:`terminate`), and are as many as the cores this
process may use by default (:func:`default_workers`).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from typing import Any


def init_worker() -> None:
    """In a pool process: Ctrl-C is the parent's to handle (it ends the pool)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def pool_context() -> Any:
    """forkserver where there is one (a clean single-threaded parent, labc imported once), else spawn."""
    methods = multiprocessing.get_all_start_methods()
    if "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["labc.analysis.sweep", "labc.simulate"])
        return ctx
    return multiprocessing.get_context("spawn")


def terminate(pool: Any) -> None:
    """End a process pool now: kill what runs, cancel what waits."""
    end = getattr(pool, "terminate_workers", None)  # Python 3.14
    if end is not None:
        end()
        return
    processes = list((getattr(pool, "_processes", None) or {}).values())  # shutdown() forgets them: read first
    for process in processes:
        try:
            process.terminate()
        except (OSError, AttributeError):
            pass
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        try:
            process.join(5)
        except (OSError, AttributeError, AssertionError):
            pass


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def items_per_task(items: int, workers: int, largest: int) -> int:
    """Items per task: about four tasks per worker, at most ``largest`` (Ctrl-C and progress act per task)."""
    return max(1, min(largest, items // (4 * max(1, workers))))
