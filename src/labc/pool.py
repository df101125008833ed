"""Local process pools, shared by ``labc sweep``'s local workers and the sampled batch engine.

A pool's processes start from a clean parent (forkserver where there is one, else spawn:
never a fork of a process that may run Numba's threads), ignore Ctrl-C (the parent
handles it and ends them with :func:`terminate`), and are as many as the cores this
process may use by default (:func:`default_workers`). Both run their tasks through
:func:`run_isolating`, where a process that ends abruptly costs only the task it was running.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Callable, Sequence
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


def run_isolating(function: Callable[[Any], Any], tasks: Sequence[Any], workers: int,
                  done: Callable[[Any, Any], None], lost: Callable[[Any, BaseException], None]) -> None:
    """``function(task)`` for every task on a pool of processes, a process that ends abruptly costing only its task.

    ``done(task, result)`` is called as each task returns. A pool process that ends abruptly
    (killed, out of memory, a crash in compiled code) breaks the pool, and with it every task
    not done: those run again, first on one process in their order, where the first task lost
    is the one that ended its process (``lost(task, error)``), then the others on ``workers``
    processes again. A task whose result cannot be had for another reason (an exception in
    the task, a result that does not unpickle) is ``lost`` at once. On Ctrl-C the pool's
    processes are ended and KeyboardInterrupt is raised.

    Parameters
    ----------
    function : callable
        A module-level function (it is pickled by reference).
    tasks : sequence
        Its arguments, one per task.
    workers : int
        Processes of the pool.
    done, lost : callable
        Called in this process, as described.
    """
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    pending, now = list(tasks), max(1, min(int(workers), len(tasks)))
    while pending:
        broken: list[tuple[int, BaseException]] = []
        pool = ProcessPoolExecutor(max_workers=now, mp_context=pool_context(), initializer=init_worker)
        try:
            futures = {pool.submit(function, task): k for k, task in enumerate(pending)}
            for future in as_completed(futures):
                k = futures[future]
                try:
                    result = future.result()
                except BrokenProcessPool as exc:
                    broken.append((k, exc))
                    continue
                except Exception as exc:  # noqa: BLE001 - the task's own error, or a result that fails to unpickle
                    lost(pending[k], exc)
                    continue
                done(pending[k], result)
        except KeyboardInterrupt:
            terminate(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        broken.sort(key=lambda item: item[0])
        if not broken:
            return
        if now == 1:  # one process, in order: the first task lost is the one that ended it
            first, exc = broken[0]
            lost(pending[first], exc)
            pending, now = [pending[k] for k, _ in broken[1:]], max(1, min(int(workers), len(broken) - 1))
        else:
            pending, now = [pending[k] for k, _ in broken], 1
