"""Batches of sampled (digital) runs: each member a sampled run, the members over a pool of processes.

:func:`labc.simulate.batch.run_batch` hands a batch here when ``BatchOptions.sample_time``
is set or the controller is digital (NMPC, a digital LABC law, measurement noise), which
runs at its own sample time as :func:`labc.simulate.sampled_at_own_time` makes a single run do.

Each member is the single sampled run of member i's loop (:meth:`ClosedLoop.member`): the
engine :func:`labc.simulate` would choose for it (the compiled sampled engine where it can
run the loop, else the python one: :func:`labc.simulate.sampled.run_sampled_engine`), and
its record is summarised by the single runs' code
(:func:`labc.simulate.finish.record_summary`). So a member's status, stop, zeros, final
state and metrics are those of the single run, float for float.

The members are split into chunks of consecutive members; a chunk is one task of a
``concurrent.futures.ProcessPoolExecutor`` (the processes of :mod:`labc.pool`, as
``labc sweep`` uses), or with one worker runs in this process (and so does a batch whose
workers are not given and whose members are too quick to pay for starting a pool). Every member is computed by
the same function from the same data whatever the workers and the chunking, so the
results do not depend on them. Ctrl-C keeps the members done so far; the others end as
``interrupted``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from labc.analysis.metrics import RunSummary
from labc.errors import ScenarioError
from labc.outcome import Status
from labc.pool import default_workers, items_per_task
from labc.simulate.batch import BatchOptions, BatchRecord, _subset
from labc.simulate.finish import record_summary
from labc.simulate.loop import ClosedLoop
from labc.simulate.sampled import (
    SINGULARITY_ACTIONS,
    SampledOptions,
    check_sample_time,
    own_sample_time,
    run_sampled_engine,
    sample_times,
)

#: The most members per task of the pool when ``BatchOptions.chunk_size`` is not given.
MAX_CHUNK = 32
#: About what starting a pool of processes costs (imports, the kernels from Numba's cache), seconds of wall
#: time: ``benchmarks/bench_sampled_batch.py`` measured 1.1 s with two workers. With ``workers`` not given, a
#: batch whose members would take less than this here runs here.
POOL_START_SECONDS = 2.0

Consume = Callable[[int, dict[str, Any]], None]


def batch_sample_times(loop: ClosedLoop, options: BatchOptions, members: int) -> np.ndarray | None:
    """Each member's sample time (None: a continuous batch), checked.

    Parameters
    ----------
    loop : ClosedLoop
        The batch's loop.
    options : BatchOptions
        ``sample_time``: one value, one per member, or None (a digital controller's own).
    members : int
        B.

    Returns
    -------
    ndarray of shape (B,) or None

    Raises
    ------
    ScenarioError
        A sample time that is not a finite number > 0, not one per member, or not the one
        the controller was designed for (the single run's message); a digital controller
        without a sample time; an unknown ``on_singularity``; ``workers`` or
        ``chunk_size`` below 1.
    """
    given = options.sample_time
    if given is None:
        given = own_sample_time(loop.controller)
        if given is None:
            if loop.controller.discrete:
                raise ScenarioError(f"BatchOptions.sample_time: controller {loop.controller.name!r} is digital and "
                                    "has no sample time of its own; give one")
            return None
    try:
        T = np.array(given, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"BatchOptions.sample_time: {given!r} is not a number or one number per member") from None
    if T.ndim == 0:
        T = np.full(members, float(T))
    elif T.ndim != 1 or len(T) != members:
        raise ScenarioError(f"BatchOptions.sample_time: {T.size} values for {members} members; give one sample "
                            "time, or one per member")
    bad = np.flatnonzero(~(np.isfinite(T) & (T > 0)))
    if len(bad):
        raise ScenarioError(f"BatchOptions.sample_time: {T[bad[0]]!r} (member {bad[0]}) must be a finite number > 0")
    for T0 in np.unique(T):
        check_sample_time(loop.controller, float(T0))
    if options.on_singularity not in SINGULARITY_ACTIONS:
        raise ScenarioError(f"BatchOptions.on_singularity: {options.on_singularity!r}; use 'stop' or 'continue'")
    for name in ("workers", "chunk_size"):
        value = getattr(options, name)
        if value is not None and not (isinstance(value, (int, np.integer)) and value >= 1):
            raise ScenarioError(f"BatchOptions.{name}: {value!r}; use a whole number >= 1, or None (the default)")
    return T


def member_outcome(loop: ClosedLoop, x0: np.ndarray, t_span: tuple[float, float], options: SampledOptions,
                   engine: str, tolerance: float) -> dict[str, Any]:
    """One member's sampled run, reduced to what a :class:`BatchRecord` keeps (plain data, for the pool).

    Parameters
    ----------
    loop : ClosedLoop
        The member's own (unbatched) loop.
    x0 : ndarray, shape (n_states,)
        Its initial loop state.
    t_span : tuple of float
        ``(t0, t1)``, seconds.
    options : SampledOptions
        Its sample time, ``on_singularity``, divergence bound.
    engine : str
        As :func:`labc.simulate.sampled.run_sampled_engine`.
    tolerance : float
        Of the summary.

    Returns
    -------
    dict
        ``status``, ``stop_time`` (NaN when it completed), ``quantity``, ``summary`` (the
        single run's metrics), ``zeros``, ``final_state`` (the last sample), ``samples``
        (planned), ``engine``, ``plant_integration``, ``fallback``.
    """
    record, fallback = run_sampled_engine(loop, x0, t_span, options, None, engine)
    stop = record.stop
    return {"status": record.status.value, "stop_time": float(stop.time) if stop is not None else np.nan,
            "quantity": stop.quantity if stop is not None else None,
            "summary": record_summary(loop, record, tolerance), "zeros": list(record.zeros),
            "final_state": np.array([record.signals[name][-1] for name in loop.state_names], dtype=float),
            "samples": len(sample_times(float(t_span[0]), float(t_span[1]), options.sample_time)),
            "engine": record.simulator.get("engine"), "plant_integration": record.simulator.get("plant_integration"),
            "derivatives": record.simulator.get("derivatives"), "fallback": fallback}


def run_chunk(task: dict[str, Any], consume: Consume | None = None) -> list[tuple[int, dict[str, Any]]]:
    """The members of one task, one after another (in a process of the pool, or in this one).

    ``task``: ``loop`` (the loop of these members only), ``members`` (their indices in the
    batch), ``x0``, ``sample_time``, ``t_span``, ``engine``, and the options' ``on_singularity``,
    ``divergence_bound`` and ``tolerance``. A member interrupted by Ctrl-C (this process only:
    a pool's processes ignore it) ends the task. ``consume(i, outcome)`` is called after
    each member when given.
    """
    loop, out = task["loop"], []
    for j, i in enumerate(task["members"]):
        options = SampledOptions(float(task["sample_time"][j]), task["on_singularity"], None,
                                 task["divergence_bound"])
        outcome = member_outcome(loop.member(j), task["x0"][j], task["t_span"], options, task["engine"],
                                 task["tolerance"])
        out.append((int(i), outcome))
        if consume is not None:
            consume(int(i), outcome)
        if outcome["status"] == Status.INTERRUPTED.value:
            break
    return out


def run_sampled_batch(loop: ClosedLoop, x0: np.ndarray, t_span: tuple[float, float], options: BatchOptions,
                      sample_time: np.ndarray, progress: Callable[[int], None] | None = None,
                      engine: str = "auto") -> BatchRecord:
    """Run every member of a batch as a sampled run and gather their outcomes (:func:`run_batch` calls it).

    Parameters
    ----------
    loop : ClosedLoop
        Shared, or batched with one row of parameters and references per member.
    x0 : ndarray, shape (B, n_states)
        Initial loop states.
    t_span : tuple of float
        ``(t0, t1)``, seconds.
    options : BatchOptions
        Tolerance, divergence bound, ``on_singularity``, ``workers``, ``chunk_size``, ``accuracy_members``.
    sample_time : ndarray, shape (B,)
        Each member's T0 (:func:`batch_sample_times`).
    progress : callable, optional
        Called with the samples of the members done since the previous call (all of a
        member's samples once it is done, even when it stopped early).
    engine : {"auto", "compiled", "python"}
        Each member's engine, as :func:`labc.simulate` chooses it.

    Returns
    -------
    BatchRecord
        ``simulator["plant_integration"]`` says how the members' plant was advanced between
        samples (the chained form's exact flow: no integration error).
    """
    x0 = np.asarray(x0, dtype=float)
    B = len(x0)
    workers = min(options.workers or default_workers(), max(B, 1))
    size = options.chunk_size or items_per_task(B, workers, MAX_CHUNK)
    t0 = float(t_span[0])
    status = np.full(B, Status.INTERRUPTED.value, dtype=object)  # members never run: interrupted
    stop_time = np.full(B, t0)
    quantity = np.full(B, None, dtype=object)
    zeros: list[list[Any]] = [[] for _ in range(B)]
    final = np.array(x0, dtype=float, copy=True)
    # The batch's summary keys and types (those of a continuous batch), NaN until a member fills its row.
    summary = RunSummary.for_loop(loop, (B,), options.tolerance).result(np.zeros(B, dtype=bool))
    for key, values in summary.items():
        summary[key] = np.zeros(B, dtype=values.dtype) if values.dtype.kind in "biu" else np.full(B, np.nan)
    seen: dict[str, set] = {"engine": set(), "plant_integration": set(), "derivatives": set(), "fallback": set()}

    def consume(i: int, outcome: dict[str, Any]) -> None:
        status[i], stop_time[i], quantity[i] = outcome["status"], outcome["stop_time"], outcome["quantity"]
        zeros[i], final[i] = outcome["zeros"], outcome["final_state"]
        for key in summary:
            value = outcome["summary"][key]
            summary[key][i] = np.nan if value is None else value
        for key in seen:
            if outcome[key] is not None:
                seen[key].add(outcome[key])

    def report(outcomes: list[tuple[int, dict[str, Any]]]) -> None:
        done = [o["samples"] for _, o in outcomes if o["status"] != Status.INTERRUPTED.value]
        if progress is not None and done:
            progress(int(sum(done)))

    tasks = [{"loop": _subset(loop, idx), "members": idx, "x0": x0[idx], "sample_time": sample_time[idx],
              "t_span": (t0, float(t_span[1])), "engine": engine, "on_singularity": options.on_singularity,
              "divergence_bound": options.divergence_bound, "tolerance": options.tolerance}
             for idx in np.array_split(np.arange(B), math.ceil(B / size)) if len(idx)] if B else []
    def consume_all(outcomes: list[tuple[int, dict[str, Any]]]) -> None:
        for i, outcome in outcomes:
            consume(i, outcome)
        report(outcomes)

    notes = []
    lost = np.zeros(0, dtype=int)
    if workers == 1 or len(tasks) <= 1:
        workers = 1
        _run_here(tasks, consume_all)
    elif options.workers is None:
        # Workers not asked for: the first task runs here, and the pool starts only when the others would take
        # longer here than the pool takes to start (quick members, such as compiled LABC runs, stay here).
        started = time.perf_counter()
        go_on = _run_here(tasks[:1], consume_all)
        left = (time.perf_counter() - started) * (len(tasks) - 1)
        if go_on and left < POOL_START_SECONDS:
            workers = 1
            notes.append(f"the members ran in this process: they took less time than a pool of processes takes to "
                         f"start (about {POOL_START_SECONDS:g} s)")
            _run_here(tasks[1:], consume_all)
        elif go_on:
            lost = _run_pool(tasks[1:], workers, consume_all)
    else:
        lost = _run_pool(tasks, workers, consume_all)
    if len(lost):
        status[lost] = Status.FAILED.value
        notes.append(f"a pool process ended abruptly (killed, out of memory, or a crash in compiled code): the "
                     f"{len(lost)} member(s) of the task(s) it was running (the first: {int(lost[0])}) are marked "
                     "failed; the other members ran again where the pool broke, and their results are kept")
    simulator = _simulator(seen, engine, sample_time, B, workers, size, options)
    simulator["notes"] += notes
    if options.accuracy_members > 0:
        simulator["accuracy"] = _accuracy(simulator["plant_integration"])
    return BatchRecord(status=status.astype(str), stop_time=stop_time, quantity=quantity, summary=summary,
                       zeros=zeros, final_state=final, simulator=simulator)


def _run_here(tasks: list[dict[str, Any]], consume: Callable[[list[tuple[int, dict[str, Any]]]], None]) -> bool:
    """The tasks in this process, each member's outcome consumed as it ends; False when Ctrl-C stopped them."""
    try:
        for task in tasks:
            outcomes = run_chunk(task, lambda i, outcome: consume([(i, outcome)]))
            if outcomes and outcomes[-1][1]["status"] == Status.INTERRUPTED.value:
                return False
    except KeyboardInterrupt:
        return False  # between two members: those done are kept, the others stay interrupted
    return True


def _run_pool(tasks: list[dict[str, Any]], workers: int,
              consume: Callable[[list[tuple[int, dict[str, Any]]]], None]) -> np.ndarray:
    """The tasks on a pool of ``workers`` processes, each task's outcomes consumed as it ends; Ctrl-C ends the
    pool (the members of tasks not done stay interrupted).

    A pool process that ends abruptly costs only the task it was running
    (:func:`labc.pool.run_isolating`). Returns the members of the tasks lost; every other
    member's outcome is consumed.
    """
    from concurrent.futures.process import BrokenProcessPool

    from labc.pool import run_isolating

    failed: list[np.ndarray] = []

    def lost(task: dict[str, Any], exc: BaseException) -> None:
        if not isinstance(exc, BrokenProcessPool):
            raise exc  # an error of the members' own (bad input, a bug): as when they run in this process
        failed.append(np.asarray(task["members"], dtype=int))

    try:
        run_isolating(run_chunk, tasks, workers, lambda task, outcomes: consume(outcomes), lost)
    except KeyboardInterrupt:
        pass  # the members of the tasks not done stay interrupted
    return np.sort(np.concatenate(failed)) if failed else np.zeros(0, dtype=int)


def _simulator(seen: dict[str, set], engine: str, sample_time: np.ndarray, B: int, workers: int, size: int,
               options: BatchOptions) -> dict[str, Any]:
    """The sampled batch's simulator metadata, from what its members' records say."""
    def joined(key: str) -> str | None:
        return ", ".join(sorted(seen[key])) if seen[key] else None

    unique = np.unique(sample_time)
    notes = [f"{why}: those members ran on the python engine" for why in sorted(seen["fallback"])]
    return {"kind": "sampled batch", "engine": joined("engine"), "engine_requested": engine,
            "sample_time": float(unique[0]) if len(unique) == 1 else sample_time.tolist(),
            "plant_integration": joined("plant_integration"), "derivatives": joined("derivatives"),
            "on_singularity": options.on_singularity, "members": B, "workers": workers, "chunk_size": size,
            "notes": notes}


def _accuracy(integration: str | None) -> dict[str, Any]:
    """``simulator["accuracy"]`` of a sampled batch: how the plant was advanced, in place of a step-halving estimate."""
    exact = integration == "exact zero-order-hold flow"
    return {"method": "none needed: the exact zero-order-hold flow of the chained form (no integration error)"
            if exact else f"not estimated: {integration}", "members": 0, "step": None, "check_step": None,
            "final_state_error": None, "relative": None}
