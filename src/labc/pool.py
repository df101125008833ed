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


#: Tasks a pool hands to its processes ahead of time, besides one per process (CPython's
#: ``EXTRA_QUEUED_CALLS`` is 1; one more for safety): a task that ended its process is among
#: the first ``workers + SUSPECTS_EXTRA`` of those not done when the pool broke.
SUSPECTS_EXTRA = 2


def run_isolating(function: Callable[[Any], Any], tasks: Sequence[Any], workers: int,
                  done: Callable[[Any, Any], None], lost: Callable[[Any, BaseException], None]) -> None:
    """``function(task)`` for every task on a pool of processes, a process that ends abruptly costing only its task.

    ``done(task, result)`` is called as each task returns. A pool process that ends abruptly
    (killed, out of memory, a crash in compiled code) breaks the pool, and with it every task
    not done. The pool hands tasks out in their order, so the one that ended its process is
    among the first few not done: those few run again one at a time on one process, where the
    first task lost is the culprit (``lost(task, error)``, error a ``BrokenProcessPool``), and
    the others go on with ``workers`` processes. A task that raises is ``lost`` at once with
    its exception (``lost`` may raise it again to end the run). On Ctrl-C the pool's processes
    are ended and KeyboardInterrupt is raised.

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
    pending = list(tasks)
    workers = max(1, int(workers))
    while pending:
        broken = [task for task, _ in _pool_round(function, pending, workers, done, lost)]
        suspects, pending = broken[:workers + SUSPECTS_EXTRA], broken[workers + SUSPECTS_EXTRA:]
        while suspects:  # one process, in order: the first task lost is the one that ended it
            again = _pool_round(function, suspects, 1, done, lost)
            if not again:
                break
            lost(*again[0])
            suspects = [task for task, _ in again[1:]]  # after the culprit: not run yet


def _pool_round(function: Callable[[Any], Any], tasks: list[Any], workers: int, done: Callable[[Any, Any], None],
                lost: Callable[[Any, BaseException], None]) -> list[tuple[Any, BaseException]]:
    """One pool over ``tasks``: the tasks a broken pool lost, in their order, with the pool's error."""
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    broken: dict[int, BaseException] = {}
    pool = ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=pool_context(),
                               initializer=init_worker)
    try:
        futures = {}
        for k, task in enumerate(tasks):
            try:
                futures[pool.submit(function, task)] = k
            except BrokenProcessPool as exc:  # a process died while the tasks were being handed in
                broken.update({j: exc for j in range(k, len(tasks))})
                break
        for future in as_completed(futures):
            k = futures[future]
            try:
                result = future.result()
            except BrokenProcessPool as exc:  # also a result that could not be unpickled: the pool breaks
                broken[k] = exc
                continue
            except Exception as exc:  # noqa: BLE001 - the task's own error
                lost(tasks[k], exc)
                continue
            done(tasks[k], result)
    except KeyboardInterrupt:
        terminate(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return [(tasks[k], broken[k]) for k in sorted(broken)]
