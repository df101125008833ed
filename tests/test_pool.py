"""labc.pool.run_isolating: a pool process that ends abruptly costs only its own task."""

from __future__ import annotations

import os

import pytest

from labc.pool import run_isolating

ENDS_ITS_PROCESS, RAISES = 3, 5


def _square(k: int) -> int:
    """k squared; task ENDS_ITS_PROCESS ends its process as a kill would, task RAISES raises."""
    if k == ENDS_ITS_PROCESS:
        os._exit(7)
    if k == RAISES:
        raise ValueError("task 5 fails on its own")
    return k * k


@pytest.mark.parametrize("workers", [1, 2])
def test_every_other_task_returns_once_and_only_the_culprits_are_lost(workers):
    done, lost = {}, {}

    def on_done(task, result):
        assert task not in done  # each task's result arrives once, even when its pool broke
        done[task] = result

    run_isolating(_square, list(range(9)), workers, on_done, lambda task, exc: lost.update({task: exc}))
    assert done == {k: k * k for k in range(9) if k not in (ENDS_ITS_PROCESS, RAISES)}
    assert sorted(lost) == [ENDS_ITS_PROCESS, RAISES]
    assert type(lost[ENDS_ITS_PROCESS]).__name__ == "BrokenProcessPool"
    assert isinstance(lost[RAISES], ValueError)


def test_no_tasks_no_pool():
    run_isolating(_square, [], 2, lambda *a: pytest.fail("no task"), lambda *a: pytest.fail("no task"))


def test_a_process_that_dies_among_many_tasks_costs_only_its_task():
    """Many quick tasks: the pool may break while they are still being handed in; every other task returns once."""
    done, lost = {}, {}
    tasks = list(range(10, 3010)) + [ENDS_ITS_PROCESS]

    def on_done(task, result):
        assert task not in done
        done[task] = result

    run_isolating(_square, [ENDS_ITS_PROCESS] + tasks[:-1], 2, on_done, lambda task, exc: lost.update({task: exc}))
    assert sorted(lost) == [ENDS_ITS_PROCESS] and len(done) == 3000
    assert all(done[k] == k * k for k in done)
