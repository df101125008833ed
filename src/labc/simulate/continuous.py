"""The continuous engine: any :class:`~labc.simulate.loop.ClosedLoop` integrated adaptively.

It drives one of SciPy's ``OdeSolver`` classes (``DOP853`` by default) step by step, as
``solve_ivp`` does, and interpolates the requested output times from each step's dense
output, so its numbers are those of ``solve_ivp`` with the same method and tolerances.
Stepping itself (rather than calling ``solve_ivp``) lets it, after every step:

* check that states and inputs are finite and within the divergence bound;
* stop exactly at a zero of the controller's denominator that the law cannot pass. For
  LABC the zeros of D are known before the run (:meth:`Controller.denominator_trajectory`,
  the shared crossing analysis); each one the run reaches is judged with the run's own
  numerator there (:func:`labc.simulate.record.judge`). A run also notices a zero it is
  approaching: ``abs(xi2_ez)`` passing ``max_xi2_ez`` next to a predicted zero. The same
  threshold tripping far from any zero is a large but finite xi2_ez: the run says so in a
  note and goes on;
* stop where a plant leaves the region where its map to the chained form holds (a
  machine's passive angle at its limit), located on the step's dense output;
* keep everything computed so far when the user presses Ctrl-C (status ``interrupted``)
  or the wall-time limit is reached (status ``failed``).
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from dataclasses import dataclass

from typing import Any

import numpy as np

from labc.outcome import Stop
from labc.simulate.loop import ClosedLoop, LoopStep
from labc.simulate.record import DIVERGENCE_BOUND, RunRecord, region_stop
from labc.simulate.stops import StopRules, interrupted

#: The ``simulation.method`` names (``METHODS``, the SciPy solvers behind them, is built on
#: first use: a compiled run needs none of them, and scipy.integrate is slow to import).
METHOD_NAMES = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")


def solvers() -> dict[str, Any]:
    """The SciPy ``OdeSolver`` class of each method name."""
    from scipy.integrate import BDF, DOP853, LSODA, RK23, RK45, Radau

    return {"RK45": RK45, "RK23": RK23, "DOP853": DOP853, "Radau": Radau, "BDF": BDF, "LSODA": LSODA}


def __getattr__(name: str) -> Any:
    if name == "METHODS":
        return solvers()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
#: Default spacing of the output rows, seconds.
DEFAULT_OUTPUT_STEP = 0.01


@dataclass(frozen=True)
class ContinuousOptions:
    """Settings of the continuous engine.

    Attributes
    ----------
    method : str
        One of :data:`METHOD_NAMES`.
    rtol, atol : float
        Integrator tolerances.
    max_step : float or None
        Largest step, seconds.
    output_step : float or None
        Spacing of the output rows (default 0.01 s).
    max_xi2_ez : float
        Threshold on the controller's ratio (LABC: abs(xi2_ez)) that says a pole is near.
    divergence_bound : float
        States and inputs past this magnitude end the run as ``diverged``.
    wall_time : float or None
        Give up (status ``failed``) after this many seconds of computing.
    """

    method: str = "DOP853"
    rtol: float = 1e-10
    atol: float = 1e-12
    max_step: float | None = None
    output_step: float | None = None
    max_xi2_ez: float = 1e4
    divergence_bound: float = DIVERGENCE_BOUND
    wall_time: float | None = None


def output_grid(t0: float, t1: float, step: float) -> np.ndarray:
    """Evenly spaced output times from ``t0`` to ``t1`` inclusive, about ``step`` apart."""
    n = max(1, int(round((t1 - t0) / step)))
    return np.linspace(t0, t1, n + 1)


class _Evaluations:
    """The loop evaluated at the solver's points, remembered for the step-end checks."""

    def __init__(self, loop: ClosedLoop) -> None:
        self.loop = loop
        self.key: tuple[float, bytes] | None = None
        self.value: LoopStep | None = None

    def at(self, t: float, y: np.ndarray) -> LoopStep:
        key = (float(t), np.asarray(y, dtype=float).tobytes())
        if key != self.key:
            with np.errstate(all="ignore"):
                self.value = self.loop.evaluate(t, y)
            self.key = key
        return self.value  # type: ignore[return-value]


def run_continuous(
    loop: ClosedLoop,
    x0: np.ndarray,
    t_span: tuple[float, float],
    options: ContinuousOptions = ContinuousOptions(),
    times: np.ndarray | None = None,
    progress: Callable[[float], None] | None = None,
) -> RunRecord:
    """Integrate a closed loop from ``x0`` over ``t_span``.

    Parameters
    ----------
    loop : ClosedLoop
        Plant, controller (continuous: it must not rely on memory) and references.
    x0 : ndarray, shape (n_states,)
        Initial plant state.
    t_span : tuple of float
        ``(t0, t1)``, seconds.
    options : ContinuousOptions
        Method, tolerances, thresholds.
    times : ndarray, optional
        Output times (ascending, within ``t_span``); default every ``output_step``.
    progress : callable, optional
        Called with the time reached after each step.

    Returns
    -------
    RunRecord
    """
    if loop.controller.discrete:
        from labc.errors import ScenarioError

        raise ScenarioError(f"controller {loop.controller.name!r} is digital (it keeps memory between samples): "
                            "set simulation.sample_time to run it on the sampled engine")
    if options.method not in METHOD_NAMES:
        raise ValueError(f"method: {options.method!r}; use one of {', '.join(METHOD_NAMES)}")
    t0, t1 = float(t_span[0]), float(t_span[1])
    y0 = np.array(x0, dtype=float)
    grid = output_grid(t0, t1, options.output_step or DEFAULT_OUTPUT_STEP) if times is None else np.asarray(times)
    rules = StopRules(loop, t0, y0, t1, options.rtol, options.atol, options.divergence_bound, options.max_xi2_ez)
    evals = _Evaluations(loop)
    rows_t: list[np.ndarray] = []
    rows_y: list[np.ndarray] = []
    simulator = {"kind": "continuous", "engine": "python", "method": options.method, "rtol": options.rtol,
                 "atol": options.atol, "max_step": options.max_step}

    def record(stopped: Stop | None) -> RunRecord:
        t_all = np.concatenate(rows_t) if rows_t else np.array([t0])
        y_all = np.vstack(rows_y) if rows_y else y0[None, :]
        return rules.record(t_all, y_all, stopped, simulator)

    def stop_row(t: float, y: np.ndarray) -> None:
        if not rows_t or rows_t[-1][-1] < t:
            rows_t.append(np.array([t]))
            rows_y.append(np.asarray(y, dtype=float)[None, :])

    stop = rules.at_start(t0, y0, evals.at(t0, y0))
    if stop is not None:
        stop_row(t0, y0)
        return record(stop)

    def fun(t: float, y: np.ndarray) -> np.ndarray:
        return loop.derivative(t, y, evals.at(t, y))

    kwargs = {"max_step": options.max_step} if options.max_step else {}
    solver = solvers()[options.method](fun, t0, y0, t1, rtol=options.rtol, atol=options.atol, **kwargs)
    i_out = 0
    started = _time.monotonic()
    y_old = y0

    def take_outputs(sol, until: float, inclusive: bool = True) -> None:
        nonlocal i_out
        j = int(np.searchsorted(grid, until, side="right" if inclusive else "left"))
        if j > i_out:
            rows_t.append(grid[i_out:j])
            rows_y.append(sol(grid[i_out:j]).T)
            i_out = j

    try:
        while True:
            solver.step()
            if solver.status == "failed":
                t_f, y_f = float(solver.t), np.array(solver.y)
                stop_row(t_f, y_f)
                t_prev = float(solver.t_old) if solver.t_old is not None else None
                return record(rules.failed(t_f, y_f, t_prev, y_old, solver.message, options.method))
            t_old, t_new, y_new = float(solver.t_old), float(solver.t), np.array(solver.y)
            sol = solver.dense_output()
            t_border = rules.border_crossed(t_old, t_new, y_new, sol)  # the plant left its map's region
            for z in rules.passed(t_old, t_new if t_border is None else t_border, sol):  # zeros this step went over
                stop = rules.judge_passed(z, sol, t_old, y_old)
                if stop is not None:
                    take_outputs(sol, z.time, inclusive=False)
                    stop_row(t_old, y_old)
                    return record(stop)
            if t_border is not None:
                take_outputs(sol, t_border)
                y_border = sol(t_border)
                stop_row(t_border, y_border)
                return record(region_stop(loop, t_border, y_border, detected_at=t_new,
                                          zero=rules.zero_ahead(t_border, t1)))
            take_outputs(sol, t_new)
            stop = rules.after_step(t_old, y_old, t_new, y_new, evals.at(t_new, y_new))
            if stop is not None:
                stop_row(t_new, y_new)
                return record(stop)
            y_old = y_new
            if progress is not None:
                progress(t_new)
            if solver.status == "finished":
                return record(None)
            if options.wall_time is not None and _time.monotonic() - started > options.wall_time:
                stop_row(t_new, y_new)
                return record(rules.gave_up(t_new, y_new, options.wall_time, options.method, options.rtol,
                                            solver.nfev))
    except KeyboardInterrupt:
        return record(interrupted(float(rows_t[-1][-1]) if rows_t else t0))
