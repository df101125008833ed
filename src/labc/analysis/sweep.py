"""``labc sweep``: one scenario over a grid of its numbers, each point a full :func:`labc.simulate` run.

A sweep changes one or more numbers of a scenario (gains, initial values, the horizon,
``[simulation]``, ``[law]``, ``[plan]``, ``[limits]`` and ``[plant]`` numbers) over a
rectangular grid. Every grid point is the scenario with those numbers changed, validated
again by :func:`labc.scenario_from_dict` (so a point is refused exactly as the same file
would be) and run by :func:`labc.simulate`: its status, crossing verdicts and summary are
the ones ``labc run`` reports for that scenario.

The work is split into chunks of consecutive grid points; a chunk is one task of an
executor: :class:`SequentialExecutor` (this process), :class:`LocalExecutor` (a pool of
processes on this machine) or :class:`DaskExecutor` (a Dask distributed cluster). Each point
is computed by the same function from the same plain data whatever the executor and the
chunking, so the results are identical (``tests/test_sweep.py`` compares them).

``docs/sweep.md`` describes the command, the grid syntax, the files and the cluster setup.
"""

from __future__ import annotations

import copy
import math
import os
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from labc import limits
from labc.controllers import GAIN_NAMES
from labc.errors import LabcError, ScenarioError
from labc.outcome import EXIT_CODES, Status
from labc.pool import default_workers, items_per_task
from labc.scenario import Scenario, _did_you_mean, scenario_from_dict

#: Summary quantities stored for every grid point: the keys of the ``summary`` of
#: ``result.json`` (:mod:`labc.analysis.metrics`), with a description and a unit.
SUMMARY_VARIABLES: dict[str, tuple[str, str]] = {
    "final_abs_e1": ("abs(e1) at the last row", ""),
    "final_abs_e2": ("abs(e2) at the last row", ""),
    "final_abs_e3": ("abs(e3) at the last row", ""),
    "settling_time_e1": ("settling time of e1 (2 % of its peak), completed runs", "s"),
    "settling_time_e2": ("settling time of e2 (2 % of its peak), completed runs", "s"),
    "settling_time_e3": ("settling time of e3 (2 % of its peak), completed runs", "s"),
    "settling_time": ("first time after which every target error stays below the tolerance", "s"),
    "converged": ("1: completed with every target error below the tolerance at the end, 0: not", ""),
    "final_target_error": ("largest abs(target error) at the last row", ""),
    "peak_abs_u1": ("largest abs(u1) over the run", ""),
    "peak_abs_u2": ("largest abs(u2) over the run", ""),
    "peak_abs_xi2_ez": ("largest abs(xi2_ez) over the run", ""),
    "min_abs_D": ("smallest abs(D) over the run", ""),
    "d_crossings": ("zeros of D the run met", ""),
    "singular_crossings": ("zeros of D judged singular", ""),
    "removable_crossings": ("zeros of D judged removable", ""),
    "undetermined_crossings": ("zeros of D judged undetermined", ""),
    "t_end": ("time of the last row", "s"),
    "samples": ("rows of the run", ""),
}
#: Besides the summary: when a run that did not complete stopped (NaN for completed runs).
STOP_TIME = ("stop_time", "when a run that did not complete stopped (NaN: completed)", "s")
#: Every numeric variable of a grid point, in the order of ``sweep.nc``.
VARIABLES: tuple[str, ...] = (*SUMMARY_VARIABLES, STOP_TIME[0])
#: Message of the points a sweep did not run.
NOT_RUN = "not run: the sweep was interrupted (Ctrl-C)"
#: Numbers of ``[simulation]`` a grid may change (by their bare name or ``simulation.NAME``).
SIMULATION_NUMBERS = ("sample_time", "output_step", "rtol", "atol", "max_step", "max_xi2_ez", "divergence_bound",
                      "wall_time", "max_rows")
#: Largest ``--workers``.
MAX_WORKERS = 1024
#: Most points in one chunk when the chunk size is chosen automatically.
MAX_AUTO_CHUNK = 8
#: Seconds to wait for a Dask scheduler to answer and for its first worker.
DASK_CONNECT_TIMEOUT = 20.0


# -- the grid ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Parameter:
    """A number of a scenario that a grid can change.

    Attributes
    ----------
    name : str
        Its name in ``--grid`` and in ``sweep.nc`` (the dimension): ``k10``, ``xi1_0``,
        ``sample_time``, ``law.epsilon``.
    key : str
        The scenario key it sets, as error messages name it (``gains.k10``, ``initial.xi[0]``).
    path : tuple
        Where it lives in the scenario's plain data (:meth:`labc.Scenario.to_dict`).
    units : str
        ``"s"`` for times, ``""`` otherwise.
    """

    name: str
    key: str
    path: tuple[Any, ...]
    units: str = ""


def _parameters() -> dict[str, Parameter]:
    out: dict[str, Parameter] = {}
    for g in GAIN_NAMES:
        out[g] = Parameter(g, f"gains.{g}", ("gains", g))
    for i in (1, 2, 3):
        out[f"xi{i}_0"] = Parameter(f"xi{i}_0", f"initial.xi[{i - 1}]", ("initial", "xi", i - 1))
    for i in (1, 2, 3):
        out[f"xi{i}_dot_0"] = Parameter(f"xi{i}_dot_0", f"initial.xi_dot[{i - 1}]", ("initial", "xi_dot", i - 1))
    out["duration"] = Parameter("duration", "duration", ("duration",), "s")
    for k in SIMULATION_NUMBERS:
        units = "s" if k in ("sample_time", "output_step", "max_step", "wall_time") else ""
        out[k] = Parameter(k, f"simulation.{k}", ("simulation", k), units)
    for k in ("horizon", "excursion", "epsilon"):
        out[f"plan.{k}"] = Parameter(f"plan.{k}", f"plan.{k}", ("plan", k), "s" if k == "horizon" else "")
    out["law.epsilon"] = Parameter("law.epsilon", "law.epsilon", ("law", "epsilon"))
    for k in ("u1", "u2"):
        out[f"limits.{k}"] = Parameter(f"limits.{k}", f"limits.{k}", ("limits", k))
    return out


PARAMETERS: dict[str, Parameter] = _parameters()
#: Other spellings of the same parameters (the scenario's dotted keys).
ALIASES: dict[str, str] = {
    **{p.key: p.name for p in PARAMETERS.values() if p.key != p.name},
}


def resolve_parameter(name: str, spec: str) -> Parameter:
    """The :class:`Parameter` a ``--grid`` name means (ScenarioError naming the spec otherwise).

    Parameters
    ----------
    name : str
        As written before the ``=``: ``k10``, ``gains.k10``, ``xi1_0``, ``initial.xi[0]``,
        ``sample_time``, ``simulation.rtol``, ``law.epsilon``, ``plan.horizon``, ``plant.NAME``.
    spec : str
        The whole ``--grid`` value, for the message.
    """
    name = name.strip()
    if name in PARAMETERS:
        return PARAMETERS[name]
    if name in ALIASES:
        return PARAMETERS[ALIASES[name]]
    table, _, key = name.partition(".")
    if table == "plant" and key.isidentifier() and key != "kind":
        return Parameter(name, name, ("plant", key))
    if table == "simulation" and key in ("method", "derivatives", "on_singularity"):
        problem = f"simulation.{key} is a word, not a number; a sweep changes numbers only"
        raise ScenarioError(f"--grid {limits.shown(spec)}: {problem}; run one sweep per value of it")
    names = [*PARAMETERS, "plant.NAME"]
    hint = _did_you_mean(name, [*PARAMETERS, *ALIASES])
    raise ScenarioError(f"--grid {limits.shown(spec)}: {limits.shown(name)} is not a number a sweep can change; "
                        f"{hint}use one of {', '.join(names)}")


@dataclass(frozen=True)
class GridAxis:
    """One ``--grid`` parameter: its name, the scenario key it sets and its values.

    Attributes
    ----------
    parameter : Parameter
        What it changes.
    values : tuple of float
        Ascending, distinct.
    spacing : str
        ``"linear"`` (``START:STOP:NUM``), ``"log"`` (``log:START:STOP:NUM``) or ``"list"``.
    spec : str
        The ``--grid`` value as given.
    """

    parameter: Parameter
    values: tuple[float, ...]
    spacing: str
    spec: str

    @property
    def name(self) -> str:
        """The dimension name in ``sweep.nc``."""
        return self.parameter.name


def _number(text: str, spec: str, what: str) -> float:
    try:
        value = float(text.strip())
    except ValueError:
        raise ScenarioError(f"--grid {limits.shown(spec)}: {what} {limits.shown(text.strip())} is not a number; "
                            "write e.g. 0.5 or 1e-3") from None
    if not math.isfinite(value):
        raise ScenarioError(f"--grid {limits.shown(spec)}: {what} {text.strip()} is not finite; write a finite number")
    return value


def _count(text: str, spec: str) -> int:
    text = text.strip()
    if not text.isdigit() or int(text) < 2:
        raise ScenarioError(f"--grid {limits.shown(spec)}: NUM {limits.shown(text)} must be a whole number >= 2; "
                            "write e.g. 5 (one value: NAME=VALUE)")
    n = int(text)
    if n > limits.MAX_SWEEP_POINTS:
        raise ScenarioError(f"--grid {limits.shown(spec)}: NUM {n} is more than the {limits.MAX_SWEEP_POINTS:,} points "
                            "a sweep may have (labc.limits.MAX_SWEEP_POINTS); use fewer values")
    return n


GRID_SYNTAX = "NAME=START:STOP:NUM, NAME=log:START:STOP:NUM or NAME=V1,V2,..."


def parse_grid(spec: str) -> GridAxis:
    """Parse one ``--grid`` value.

    Parameters
    ----------
    spec : str
        ``NAME=START:STOP:NUM`` (NUM values evenly spaced from START to STOP, both
        included), ``NAME=log:START:STOP:NUM`` (evenly spaced in log10, START and STOP > 0)
        or ``NAME=V1,V2,...`` (the values given; one value is allowed). Values are sorted
        ascending and must be distinct.

    Returns
    -------
    GridAxis

    Raises
    ------
    ScenarioError
        One line naming the spec, what is wrong and the fix.
    """
    if not isinstance(spec, str) or len(spec) > 100_000:
        raise ScenarioError(f"--grid: {limits.shown(spec)} is too long; give at most a few thousand values")
    if "=" not in spec:
        raise ScenarioError(f"--grid {limits.shown(spec)}: expected {GRID_SYNTAX}; write e.g. --grid k10=0.5:2:4")
    name, _, text = spec.partition("=")
    if not name.strip():
        raise ScenarioError(f"--grid {limits.shown(spec)}: the parameter name is missing; write e.g. "
                            "--grid k10=0.5:2:4")
    parameter = resolve_parameter(name, spec)
    text = text.strip()
    if not text:
        raise ScenarioError(f"--grid {limits.shown(spec)}: no values; write {GRID_SYNTAX}")
    if text.lower().startswith("log:"):
        parts = text[4:].split(":")
        if len(parts) != 3:
            raise ScenarioError(f"--grid {limits.shown(spec)}: expected NAME=log:START:STOP:NUM; write e.g. "
                                f"{parameter.name}=log:1e-3:1e-1:5")
        lo, hi = _number(parts[0], spec, "START"), _number(parts[1], spec, "STOP")
        n = _count(parts[2], spec)
        if lo <= 0 or hi <= 0:
            raise ScenarioError(f"--grid {limits.shown(spec)}: log spacing needs START and STOP > 0; use "
                                "START:STOP:NUM for a linear grid")
        values, spacing = np.geomspace(lo, hi, n), "log"
    elif ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise ScenarioError(f"--grid {limits.shown(spec)}: expected NAME=START:STOP:NUM; write e.g. "
                                f"{parameter.name}=0.5:2:4")
        lo, hi = _number(parts[0], spec, "START"), _number(parts[1], spec, "STOP")
        values, spacing = np.linspace(lo, hi, _count(parts[2], spec)), "linear"
    else:
        items = text.split(",")
        if len(items) > limits.MAX_SWEEP_POINTS:
            raise ScenarioError(f"--grid {limits.shown(spec)}: {len(items)} values, more than the "
                                f"{limits.MAX_SWEEP_POINTS:,} points a sweep may have; use fewer values")
        values, spacing = np.array([_number(v, spec, "value") for v in items]), "list"
    values = np.sort(np.asarray(values, dtype=float))
    if len(values) > 1 and np.any(np.diff(values) == 0):
        same = float(values[np.flatnonzero(np.diff(values) == 0)[0]])
        raise ScenarioError(f"--grid {limits.shown(spec)}: the value {same:.12g} appears twice; give distinct values")
    return GridAxis(parameter, tuple(float(v) for v in values), spacing, spec.strip())


def set_number(data: dict[str, Any], parameter: Parameter, value: float) -> None:
    """Set one number in a scenario's plain data (a table missing from it is created)."""
    path = parameter.path
    if path[0] == "duration":
        data["duration"] = value
    elif path[0] == "initial":
        initial = dict(data.get("initial") or {})
        triple = list(initial.get(path[1], [0.0, 0.0, 0.0]))
        triple[path[2]] = value
        initial[path[1]] = triple
        data["initial"] = initial
    else:
        table = data.get(path[0])
        data[path[0]] = {**(table if isinstance(table, dict) else {}), path[1]: value}


def _fmt(value: float) -> str:
    return f"{value:.12g}"


@dataclass
class SweepPlan:
    """A scenario and the grid over which it is run.

    Attributes
    ----------
    scenario : Scenario
        The base scenario.
    axes : tuple of GridAxis
        One per ``--grid``, in the order given: the first varies slowest (C order).
    """

    scenario: Scenario
    axes: tuple[GridAxis, ...]
    base: dict[str, Any] = field(init=False)

    def __post_init__(self) -> None:
        base = self.scenario.to_dict()
        base.pop("study", None)  # a sweep does not use [study]; its checks would judge the changed numbers
        self.base = base

    @property
    def shape(self) -> tuple[int, ...]:
        """Lengths of the axes."""
        return tuple(len(a.values) for a in self.axes)

    @property
    def size(self) -> int:
        """Number of grid points."""
        return int(np.prod(self.shape, dtype=np.int64))

    @property
    def names(self) -> tuple[str, ...]:
        """The dimension names."""
        return tuple(a.name for a in self.axes)

    def values_at(self, flat: int) -> tuple[float, ...]:
        """The parameter values of the grid point with C-order index ``flat``."""
        index = np.unravel_index(flat, self.shape)
        return tuple(a.values[i] for a, i in zip(self.axes, index))

    def point_source(self, values: Sequence[float]) -> str:
        """How messages name a grid point: the base file and the point's values."""
        where = ", ".join(f"{a.name} = {_fmt(v)}" for a, v in zip(self.axes, values))
        return f"{self.scenario.source} at grid point {where}"

    def point_data(self, values: Sequence[float]) -> dict[str, Any]:
        """The plain data of the scenario of a grid point (not validated)."""
        return _point_data(self.base, [a.parameter for a in self.axes], values)

    def point_scenario(self, values: Sequence[float]) -> Scenario:
        """The validated scenario of a grid point (ScenarioError naming the point otherwise)."""
        return scenario_from_dict(self.point_data(values), source=self.point_source(values))

    def describe(self) -> str:
        """``k10 (5) x k11 (4) = 20 points``."""
        axes = " x ".join(f"{a.name} ({len(a.values)})" for a in self.axes)
        return f"{axes} = {self.size:,} point{'s' if self.size != 1 else ''}"


def _point_data(base: dict[str, Any], parameters: Sequence[Parameter], values: Sequence[float]) -> dict[str, Any]:
    data = copy.deepcopy(base)
    for p, v in zip(parameters, values):
        set_number(data, p, float(v))
    return data


def plan_sweep(scenario: Scenario, specs: Sequence[str]) -> SweepPlan:
    """Parse the ``--grid`` values of a sweep of ``scenario`` (the points are checked by :func:`check_sweep`).

    Raises
    ------
    ScenarioError
        A spec is wrong, a parameter is given twice, or the grid has more than
        :data:`labc.limits.MAX_SWEEP_POINTS` points.
    """
    if not specs:
        raise ScenarioError(f"--grid: missing; give at least one, e.g. --grid k10=0.5:2:4 ({GRID_SYNTAX})")
    axes = [parse_grid(s) for s in specs]
    seen: dict[str, str] = {}
    for a in axes:
        if a.name in seen:
            raise ScenarioError(f"--grid {limits.shown(a.spec)}: {a.name} is already swept by --grid "
                                f"{limits.shown(seen[a.name])}; give each parameter once")
        seen[a.name] = a.spec
    size = math.prod(len(a.values) for a in axes)
    if size > limits.MAX_SWEEP_POINTS:
        shape = " x ".join(str(len(a.values)) for a in axes)
        raise ScenarioError(f"--grid: {shape} = {size:,} points, more than the limit of {limits.MAX_SWEEP_POINTS:,} "
                            "(labc.limits.MAX_SWEEP_POINTS, docs/limits.md); use fewer values")
    return SweepPlan(scenario, tuple(axes))


@dataclass(frozen=True)
class SweepCheck:
    """What checking every grid point found (:func:`check_sweep`).

    Attributes
    ----------
    max_rows : int
        The most rows (samples when sampled) a point's run holds.
    columns : tuple of str
        The columns of the runs' time series.
    sweep_bytes : int
        Estimated size of ``sweep.nc``.
    timeseries_bytes : int
        Estimated size of ``timeseries.nc`` before compression (0 without time series).
    """

    max_rows: int
    columns: tuple[str, ...]
    sweep_bytes: int
    timeseries_bytes: int


def kept_rows(rows: int, every: int) -> int:
    """Rows a time series of ``rows`` keeps with ``--save-timeseries every``: 0, every, 2 every, ... and the last."""
    return (rows - 1) // every + 1 + (1 if (rows - 1) % every else 0)


def check_sweep(plan: SweepPlan, timeseries_every: int | None = None,
                progress: Callable[[int], None] | None = None) -> SweepCheck:
    """Validate every grid point before anything runs, and estimate the output size.

    Each point is built with :func:`labc.scenario_from_dict` (the checks of a scenario
    file) and its run size checked (:meth:`labc.Scenario.check_run_size`), in one SymPy
    worker session (``docs/limits.md``): about 0.1 ms a point for a positioning scenario,
    30 ms for a tracking scenario whose xi3 reference is built from xi2.

    Raises
    ------
    ScenarioError
        At the first grid point (in C order) that is not a valid scenario: the message
        names the point's grid values, the key and the fix.
    """
    from labc.simulate import closed_loop

    max_rows = 1
    with limits.worker_session():
        for flat in range(plan.size):
            values = plan.values_at(flat)
            sc = plan.point_scenario(values)
            sc.check_run_size()
            sim = sc.simulation
            max_rows = max(max_rows, limits.estimated_rows(sc.duration, sim.sample_time, sim.output_step)[0])
            if progress is not None:
                progress(1)
    columns = tuple(closed_loop(plan.scenario).columns)
    per_point = len(VARIABLES) * 8 + 2 + 16 + 250  # numbers, status code, status, message (measured)
    sweep_bytes = plan.size * per_point + 4_000 * (len(VARIABLES) + 3) + 20_000  # HDF5 headers per variable
    ts_bytes = 0
    if timeseries_every is not None:
        kept = kept_rows(max_rows, timeseries_every)
        ts_bytes = plan.size * kept * len(columns) * 8
        if ts_bytes > limits.MAX_SWEEP_TIMESERIES_BYTES:
            raise ScenarioError(
                f"--save-timeseries {timeseries_every}: timeseries.nc would hold about {limits._bytes(ts_bytes)} "
                f"({plan.size:,} points x {kept:,} rows x {len(columns)} columns of 8 bytes), more than "
                f"labc.limits.MAX_SWEEP_TIMESERIES_BYTES = {limits._bytes(limits.MAX_SWEEP_TIMESERIES_BYTES)}; "
                "keep fewer rows (a larger K), or sweep fewer points")
    return SweepCheck(max_rows=max_rows, columns=columns, sweep_bytes=sweep_bytes, timeseries_bytes=ts_bytes)


# -- one point, one chunk -----------------------------------------------------------------


def _limit_values() -> dict[str, Any]:
    """The limits in force here (``labc.limits`` constants), sent with every chunk."""
    out = {}
    for name in limits.__all__:
        value = getattr(limits, name, None)
        if name.isupper() and isinstance(value, (bool, int, float, tuple)):
            out[name] = value
    return out


def _not_run(message: str, status: str = Status.INTERRUPTED.value) -> dict[str, Any]:
    return {"values": dict.fromkeys(VARIABLES, math.nan), "status": status, "message": message}


def point_outcome(result: Any, every: int | None = None) -> dict[str, Any]:
    """A run's entry in a sweep: its summary numbers, status, message, stop time and kept rows.

    Parameters
    ----------
    result : Result
        What :func:`labc.simulate` returned.
    every : int, optional
        Keep rows 0, every, 2 every, ... and the last one of the time series.

    Returns
    -------
    dict
        ``values`` (name -> float, NaN where the summary has no value), ``status``,
        ``message``, and with ``every`` ``columns`` and ``rows`` (an array, rows x columns).
    """
    s = result.summary
    values = {}
    for key in SUMMARY_VARIABLES:
        v = s.get(key)
        values[key] = math.nan if v is None else float(v)
    values[STOP_TIME[0]] = float(result.stop.time) if result.stop is not None else math.nan
    out: dict[str, Any] = {"values": values, "status": result.status.value, "message": result.message}
    if every is not None:
        n = len(result.t)
        idx = np.arange(0, n, every)
        if idx[-1] != n - 1:
            idx = np.append(idx, n - 1)
        columns = tuple(result.columns)
        out["columns"] = columns
        out["rows"] = np.column_stack([np.asarray(result.signals[c], dtype=float)[idx] for c in columns])
    return out


def run_point(task: dict[str, Any], values: Sequence[float]) -> dict[str, Any]:
    """Build, validate and simulate the scenario of one grid point (see :func:`point_outcome`)."""
    from labc.simulate import simulate

    parameters = task["parameters"]
    where = ", ".join(f"{p.name} = {_fmt(v)}" for p, v in zip(parameters, values))
    try:
        sc = scenario_from_dict(_point_data(task["base"], parameters, values),
                                source=f"{task['source']} at grid point {where}")
        result = simulate(sc)
    except LabcError as exc:  # checked before the sweep: only a different labc or limits get here
        return _not_run(f"not run: {exc}", Status.FAILED.value)
    except Exception as exc:  # noqa: BLE001 - a bug must not end a long sweep; the point says what happened
        text = " ".join(str(exc).split())[:200]
        return _not_run(f"not run: internal error {type(exc).__name__}: {text} (a bug in labc; please report it)",
                        Status.FAILED.value)
    return point_outcome(result, task.get("every"))


def run_chunk(task: dict[str, Any],
              sink: Callable[[int, dict[str, Any]], None] | None = None) -> list[tuple[int, dict[str, Any]]]:
    """Run the grid points of one chunk: the task an executor runs (in any process).

    Parameters
    ----------
    task : dict
        ``base`` (the scenario's plain data), ``source``, ``parameters`` (the grid's
        :class:`Parameter` objects), ``points`` (``(flat index, values)`` pairs), ``every``
        (time-series decimation or None) and ``limits`` (the ``labc.limits`` constants of
        the process that planned the sweep, applied here while the chunk runs).
    sink : callable, optional
        Called with ``(flat index, outcome)`` after each point instead of collecting them.

    Returns
    -------
    list of (int, dict)
        ``(flat index, outcome)`` per point (empty with a ``sink``).
    """
    saved = {name: getattr(limits, name) for name in task.get("limits", {})}
    out: list[tuple[int, dict[str, Any]]] = []
    try:
        for name, value in task.get("limits", {}).items():
            setattr(limits, name, value)
        with warnings.catch_warnings(), limits.worker_session():
            warnings.simplefilter("ignore", RuntimeWarning)  # overflow of a blowing-up loop is a status
            for flat, values in task["points"]:
                outcome = run_point(task, values)
                if sink is not None:
                    sink(flat, outcome)
                else:
                    out.append((flat, outcome))
    finally:
        for name, value in saved.items():
            setattr(limits, name, value)
    return out


def environment() -> dict[str, Any]:
    """labc, NumPy and SciPy versions and the git revision of this process (compared with a cluster's workers)."""
    import scipy

    from labc.simulate.metadata import git_revision, package_version

    return {"labc": package_version(), "git_revision": git_revision(), "numpy": np.__version__,
            "scipy": scipy.__version__}


# -- executors ----------------------------------------------------------------------------

Consume = Callable[[int, dict[str, Any]], None]


class Executor(Protocol):
    """Runs chunks: ``map(tasks, consume)`` calls ``consume(flat, outcome)`` for every point."""

    workers: int
    notes: list[str]

    def describe(self) -> dict[str, Any]: ...

    def map(self, tasks: list[dict[str, Any]], consume: Consume) -> int: ...

    def close(self) -> None: ...


class SequentialExecutor:
    """Every point in this process, one after another (``--workers 1``)."""

    workers = 1

    def __init__(self) -> None:
        self.notes: list[str] = []

    def describe(self) -> dict[str, Any]:
        """Plain data for the metadata."""
        return {"kind": "sequential", "workers": 1}

    def map(self, tasks: list[dict[str, Any]], consume: Consume) -> int:
        """Run the tasks; Ctrl-C (KeyboardInterrupt) stops at the point it interrupts, which is not kept.

        Returns
        -------
        int
            Points lost to a dead worker: always 0 here.
        """
        def sink(flat: int, outcome: dict[str, Any]) -> None:
            if outcome["status"] == Status.INTERRUPTED.value:  # the engine caught the Ctrl-C: stop here
                raise KeyboardInterrupt
            consume(flat, outcome)

        for task in tasks:
            run_chunk(task, sink)
        return 0

    def close(self) -> None:
        """Nothing to release."""


def _lost(exc: BaseException) -> str:
    text = " ".join(str(exc).split())[:160]
    if type(exc).__name__ in ("BrokenProcessPool", "KilledWorker"):
        return f"not run: the process running it died ({type(exc).__name__}: {text}); run the sweep again"
    return f"not run: its task failed ({type(exc).__name__}: {text})"


class LocalExecutor:
    """A pool of processes on this machine (``concurrent.futures.ProcessPoolExecutor``).

    Parameters
    ----------
    workers : int
        Processes (the machine's cores by default).
    """

    def __init__(self, workers: int | None = None) -> None:
        self.workers = int(workers) if workers is not None else default_workers()
        self.notes: list[str] = []

    def describe(self) -> dict[str, Any]:
        """Plain data for the metadata."""
        return {"kind": "local", "workers": self.workers}

    def map(self, tasks: list[dict[str, Any]], consume: Consume) -> int:
        """Run the tasks on the pool; on Ctrl-C the pool's processes are ended and KeyboardInterrupt raised.

        Returns
        -------
        int
            Points not run because their process died (their outcome says so).
        """
        from labc.pool import run_isolating

        lost = 0

        def done(task: dict[str, Any], outcomes: list) -> None:
            for flat, outcome in outcomes:
                consume(flat, outcome)

        def failed(task: dict[str, Any], exc: BaseException) -> None:
            nonlocal lost
            lost += len(task["points"])
            done(task, [(flat, _not_run(_lost(exc), Status.FAILED.value)) for flat, _ in task["points"]])

        run_isolating(run_chunk, tasks, self.workers, done, failed)  # Ctrl-C: KeyboardInterrupt, pool ended
        return lost

    def close(self) -> None:
        """Nothing to release (the pool lives as long as one :meth:`map`)."""


class DaskExecutor:
    """A Dask distributed cluster: one task per chunk (``dask.distributed.Client(address)``).

    Parameters
    ----------
    address : str
        The scheduler's address (``tcp://host:8786``), or a ``dask.distributed.Client``
        already connected (tests and programs that start their own cluster).
    timeout : float
        Seconds to wait for the scheduler and for its first worker.

    Raises
    ------
    ScenarioError
        Dask is not installed, the scheduler cannot be reached, the cluster has no workers,
        or a worker cannot import labc or runs another version of it.
    """

    def __init__(self, address: Any, timeout: float = DASK_CONNECT_TIMEOUT) -> None:
        try:
            from dask.distributed import Client
        except ImportError:
            raise ScenarioError("--scheduler: needs Dask distributed, which is not installed; "
                                "pip install 'labc[dask]'") from None
        self.notes: list[str] = []
        self._own = not isinstance(address, Client)
        self.address = str(address) if self._own else str(address.scheduler.address)
        shown = limits.shown(self.address)
        if self._own:
            try:
                self.client = Client(self.address, timeout=timeout, set_as_default=False)
            except Exception as exc:  # noqa: BLE001 - OSError, TimeoutError, ValueError for a bad address, ...
                text = " ".join(str(exc).split())[:160] or type(exc).__name__
                raise ScenarioError(f"--scheduler {shown}: cannot connect to a Dask scheduler there ({text}); give "
                                    "its address, e.g. tcp://host:8786, and check that it runs") from None
        else:
            self.client = address
        try:
            self._check_workers(timeout, shown)
        except BaseException:
            self.close()
            raise

    def _check_workers(self, timeout: float, shown: str) -> None:
        try:
            self.client.wait_for_workers(1, timeout=timeout)
        except Exception:  # noqa: BLE001 - TimeoutError
            raise ScenarioError(f"--scheduler {shown}: the cluster has no workers after {timeout:g} s; start them "
                                f"with 'dask worker {self.address}' (labc installed on each)") from None
        try:
            found = self.client.run(environment)
        except Exception as exc:  # noqa: BLE001 - labc missing on a worker: the function cannot be unpickled
            text = " ".join(str(exc).split())[:160]
            raise ScenarioError(f"--scheduler {shown}: the workers cannot run labc ({type(exc).__name__}: {text}); "
                                "install the same labc on every worker") from None
        here = environment()
        for worker, env in sorted(found.items()):
            if env.get("labc") != here["labc"]:
                raise ScenarioError(f"--scheduler {shown}: worker {worker} runs labc {env.get('labc')}, this is labc "
                                    f"{here['labc']}; install the same version on every worker")
        for key in ("git_revision", "numpy", "scipy"):
            other = sorted({str(env.get(key)) for env in found.values()} - {str(here[key])})
            if other and (key != "git_revision" or here[key] is not None):
                self.notes.append(f"the workers run {key} {', '.join(other)}, this process {here[key]}: the results "
                                  "may differ from a local sweep in the last digits")
        self.workers = max(1, sum(self.client.nthreads().values()))

    def describe(self) -> dict[str, Any]:
        """Plain data for the metadata."""
        return {"kind": "dask", "scheduler": self.address, "workers": self.workers}

    def map(self, tasks: list[dict[str, Any]], consume: Consume) -> int:
        """Run the tasks on the cluster; on Ctrl-C they are cancelled and KeyboardInterrupt raised.

        Returns
        -------
        int
            Points of tasks the cluster could not run (a worker died; their outcome says so).
        """
        from dask.distributed import as_completed

        lost = 0
        futures = self.client.map(run_chunk, tasks, pure=False, key=[f"labc-sweep-{os.getpid()}-{time.time_ns()}-{i}"
                                                                     for i in range(len(tasks))])
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for future in as_completed(futures, loop=self.client.loop):
                try:
                    outcomes = future.result()
                except Exception as exc:  # noqa: BLE001 - KilledWorker and the like
                    task = tasks[index[future.key]]
                    lost += len(task["points"])
                    outcomes = [(flat, _not_run(_lost(exc), Status.FAILED.value)) for flat, _ in task["points"]]
                for flat, outcome in outcomes:
                    consume(flat, outcome)
        except KeyboardInterrupt:
            self.client.cancel(futures)
            raise
        return lost

    def close(self) -> None:
        """Disconnect (a client passed in is left open)."""
        if self._own and getattr(self, "client", None) is not None:
            try:
                self.client.close()
            except Exception:  # noqa: BLE001 - closing a dead connection
                pass


# -- the sweep ----------------------------------------------------------------------------


def default_chunk_size(points: int, workers: int) -> int:
    """Points per task: about four tasks per worker, at most :data:`MAX_AUTO_CHUNK` points (Ctrl-C and the
    progress bar act per chunk)."""
    return items_per_task(points, workers, MAX_AUTO_CHUNK)


@dataclass
class SweepResult:
    """The outcome of every grid point.

    Attributes
    ----------
    plan : SweepPlan
        Scenario and grid.
    values : dict of str to ndarray
        Each of :data:`VARIABLES`, shaped like the grid; NaN where the point's summary has no
        value (a settling time of a run that did not complete) or the point was not run.
    status : ndarray of str
        Each point's status (``completed``, ``singular``, ... ; ``interrupted`` when not run).
    message : ndarray of str
        Each point's one-line message (:attr:`labc.Result.message`).
    executor : dict
        How the points were run (kind, workers, scheduler).
    chunk_size : int
        Points per task.
    interrupted : bool
        Ctrl-C stopped the sweep.
    lost : int
        Points not run because their process died (status ``failed``).
    elapsed : float
        Seconds.
    timeseries_every : int or None
        Decimation of the kept time series.
    timeseries_columns : tuple of str
        Their columns.
    timeseries : list of ndarray or None
        Per point (flat C order) the kept rows (rows x columns), None when not run.
    notes : list of str
        What a reader should know (a cluster with other versions).
    """

    plan: SweepPlan
    values: dict[str, np.ndarray]
    status: np.ndarray
    message: np.ndarray
    executor: dict[str, Any]
    chunk_size: int
    interrupted: bool = False
    lost: int = 0
    elapsed: float = 0.0
    timeseries_every: int | None = None
    timeseries_columns: tuple[str, ...] = ()
    timeseries: list[np.ndarray | None] | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def status_code(self) -> np.ndarray:
        """The status of each point as its exit code (:data:`labc.EXIT_CODES`)."""
        codes = {s.value: c for s, c in EXIT_CODES.items()}
        return np.vectorize(codes.__getitem__, otypes=[np.int16])(self.status)

    @property
    def run_points(self) -> int:
        """Points that ran (all but the interrupted and lost ones)."""
        return int(np.sum(self.status != Status.INTERRUPTED.value)) - self.lost

    def counts(self) -> dict[str, int]:
        """Points per status, in the order of :class:`labc.Status`."""
        return {s.value: int(np.sum(self.status == s.value)) for s in Status if np.any(self.status == s.value)}

    def point(self, flat: int) -> dict[str, Any]:
        """One point as plain data: its grid values, numbers, status and message."""
        index = np.unravel_index(flat, self.plan.shape)
        return {**dict(zip(self.plan.names, self.plan.values_at(flat))),
                **{k: float(v[index]) for k, v in self.values.items()},
                "status": str(self.status[index]), "message": str(self.message[index])}


def make_tasks(plan: SweepPlan, chunk_size: int, timeseries_every: int | None = None) -> list[dict[str, Any]]:
    """The chunks of a sweep: consecutive grid points (C order), ``chunk_size`` each."""
    parameters = [a.parameter for a in plan.axes]
    lims = _limit_values()
    tasks = []
    for start in range(0, plan.size, chunk_size):
        points = [(flat, plan.values_at(flat)) for flat in range(start, min(start + chunk_size, plan.size))]
        tasks.append({"base": plan.base, "source": plan.scenario.source, "parameters": parameters,
                      "points": points, "every": timeseries_every, "limits": lims})
    return tasks


def run_sweep(plan: SweepPlan, executor: Executor | None = None, *, chunk_size: int | None = None,
              timeseries_every: int | None = None, progress: Callable[[int], None] | None = None) -> SweepResult:
    """Run every grid point of a sweep.

    Parameters
    ----------
    plan : SweepPlan
        From :func:`plan_sweep` (check it first with :func:`check_sweep`: a point that is not
        a valid scenario ends as ``failed`` here, with the reason as its message).
    executor : Executor, optional
        :class:`SequentialExecutor` (the default), :class:`LocalExecutor` or
        :class:`DaskExecutor`.
    chunk_size : int, optional
        Points per task (default :func:`default_chunk_size`).
    timeseries_every : int, optional
        Keep every k-th row of each run's time series (and its last row).
    progress : callable, optional
        Called with the number of points just finished.

    Returns
    -------
    SweepResult
        Ctrl-C does not raise: the points run so far are kept, the others are NaN with
        status ``interrupted`` and :attr:`SweepResult.interrupted` is set.
    """
    executor = executor if executor is not None else SequentialExecutor()
    chunk = int(chunk_size) if chunk_size is not None else default_chunk_size(plan.size, executor.workers)
    if chunk < 1:
        raise ScenarioError(f"--chunk-size {chunk}: must be at least 1")
    tasks = make_tasks(plan, chunk, timeseries_every)
    n = plan.size
    values = {k: np.full(n, math.nan) for k in VARIABLES}
    status = np.full(n, Status.INTERRUPTED.value, dtype=object)
    message = np.full(n, NOT_RUN, dtype=object)
    done = np.zeros(n, dtype=bool)
    rows: list[np.ndarray | None] | None = [None] * n if timeseries_every is not None else None
    columns: list[tuple[str, ...]] = []

    def consume(flat: int, outcome: dict[str, Any]) -> None:
        for k, v in outcome["values"].items():
            values[k][flat] = v
        status[flat], message[flat] = outcome["status"], outcome["message"]
        if rows is not None and "rows" in outcome:
            rows[flat] = outcome["rows"]
            if not columns:
                columns.append(tuple(outcome["columns"]))
        done[flat] = True
        if progress is not None:
            progress(1)

    start = time.monotonic()
    interrupted, lost = False, 0
    try:
        lost = executor.map(tasks, consume)
    except KeyboardInterrupt:
        interrupted = True
    elapsed = time.monotonic() - start
    missing = ~done  # not run (Ctrl-C); also a point whose outcome was being stored when Ctrl-C came
    for k in VARIABLES:
        values[k][missing] = math.nan
    status[missing], message[missing] = Status.INTERRUPTED.value, NOT_RUN
    if rows is not None:
        for flat in np.flatnonzero(missing):
            rows[flat] = None
    shape = plan.shape
    return SweepResult(plan=plan, values={k: v.reshape(shape) for k, v in values.items()},
                       status=status.reshape(shape), message=message.reshape(shape), executor=executor.describe(),
                       chunk_size=chunk, interrupted=interrupted or bool(missing.any()), lost=lost, elapsed=elapsed,
                       timeseries_every=timeseries_every, timeseries_columns=columns[0] if columns else (),
                       timeseries=rows, notes=list(executor.notes))

