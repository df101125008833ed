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
* keep everything computed so far when the user presses Ctrl-C (status ``interrupted``)
  or the wall-time limit is reached (status ``failed``).
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy.integrate import BDF, DOP853, LSODA, RK23, RK45, Radau

from labc.analysis.crossings import Zero, approach_window, find_zeros, may_stop_run, stops_run
from labc.outcome import Status, Stop
from labc.simulate.loop import ClosedLoop, LoopStep
from labc.simulate.record import (
    DIVERGENCE_BOUND,
    RunRecord,
    divergence_stop,
    first_bad,
    judge,
    judge_ahead,
    singular_stop,
)

#: The ``simulation.method`` names and the SciPy solvers behind them.
METHODS = {"RK45": RK45, "RK23": RK23, "DOP853": DOP853, "Radau": Radau, "BDF": BDF, "LSODA": LSODA}
#: Explicit methods (their failure advice differs from the implicit ones').
EXPLICIT = ("RK45", "RK23", "DOP853")
#: Default spacing of the output rows, seconds.
DEFAULT_OUTPUT_STEP = 0.01


@dataclass(frozen=True)
class ContinuousOptions:
    """Settings of the continuous engine.

    Attributes
    ----------
    method : str
        A key of :data:`METHODS`.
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
    if options.method not in METHODS:
        raise ValueError(f"method: {options.method!r}; use one of {', '.join(METHODS)}")
    t0, t1 = float(t_span[0]), float(t_span[1])
    y0 = np.array(x0, dtype=float)
    grid = output_grid(t0, t1, options.output_step or DEFAULT_OUTPUT_STEP) if times is None else np.asarray(times)
    info = loop.controller.singularity
    bounded = info is None or info.bounded
    evals = _Evaluations(loop)
    predicted: list[Zero] | None = None
    if info is not None:
        trajectory = loop.controller.denominator_trajectory(loop.references, t0, loop.controller_state(y0), t1)
        predicted = trajectory.zeros() if trajectory is not None else None
    state_names, input_names = loop.plant.state_names, loop.plant.input_names
    bound = options.divergence_bound
    rows_t: list[np.ndarray] = []
    rows_y: list[np.ndarray] = []
    seen: list[Zero] = []
    notes: list[str] = []
    guard = options.max_xi2_ez
    simulator = {"kind": "continuous", "method": options.method, "rtol": options.rtol, "atol": options.atol,
                 "max_step": options.max_step}

    def signal(step: LoopStep, name: str) -> float:
        return float(np.asarray(step.evaluation.signals[name]).reshape(-1)[0])

    def judged(z: Zero, t: float, y: np.ndarray) -> Zero:
        return judge(loop, z, t, y, options.rtol, options.atol)

    def record(status: Status, stopped: Stop | None) -> RunRecord:
        t_all = np.concatenate(rows_t) if rows_t else np.array([t0])
        y_all = np.vstack(rows_y) if rows_y else y0[None, :]
        with np.errstate(all="ignore"):
            signals = loop.signals(t_all, y_all, loop.evaluate(t_all, y_all))
        return RunRecord(signals=signals, status=status, stop=stopped, zeros=seen, notes=notes, simulator=simulator)

    first = evals.at(t0, y0)
    # A zero at the very start (a constant xi1 reference started on: D = 0 from t0).
    if info is not None and not bounded:
        D0, N0 = signal(first, info.denominator), signal(first, info.numerator)
        start = [z for z in (predicted or []) if z.time <= t0 and z.kind != "crossing"]
        if start or D0 == 0.0:
            z = judged(start[0] if start else Zero("tangency", t0, t0), t0, y0)
            if z.verdict == "removable" and not np.all(np.isfinite(first.u)):
                z = replace(z, verdict="undetermined")  # 0/0: the law has no value to start from
            if stops_run(z, bounded) or not np.all(np.isfinite(first.u)):
                rows_t.append(np.array([t0]))
                rows_y.append(y0[None, :])
                seen.append(z)
                return record(Status.SINGULAR, singular_stop(loop, z, t0, y0, D0, N0))
    bad = first_bad(state_names, y0, bound) or first_bad(input_names, first.u, bound)
    if bad is not None:
        rows_t.append(np.array([t0]))
        rows_y.append(y0[None, :])
        return record(Status.DIVERGED, divergence_stop(t0, *bad, bound, y0))

    def fun(t: float, y: np.ndarray) -> np.ndarray:
        return loop.plant.rhs(t, y, evals.at(t, y).u)

    kwargs = {"max_step": options.max_step} if options.max_step else {}
    solver = METHODS[options.method](fun, t0, y0, t1, rtol=options.rtol, atol=options.atol, **kwargs)
    upcoming = list(predicted or [])
    for z in [z for z in upcoming if z.time <= t0]:
        seen.append(judged(z, t0, y0))  # a zero at the start that the law passes (removable, or a bounded law)
        upcoming.remove(z)
    i_out = 0
    started = _time.monotonic()
    y_old, D_old = y0, (signal(first, info.denominator) if info is not None else None)

    def take_outputs(sol, until: float, inclusive: bool = True) -> None:
        nonlocal i_out
        side = "right" if inclusive else "left"
        j = int(np.searchsorted(grid, until, side=side))
        if j > i_out:
            rows_t.append(grid[i_out:j])
            rows_y.append(sol(grid[i_out:j]).T)
            i_out = j

    def stop_row(t: float, y: np.ndarray) -> None:
        if not rows_t or rows_t[-1][-1] < t:
            rows_t.append(np.array([t]))
            rows_y.append(np.asarray(y, dtype=float)[None, :])

    def zero_near(t: float, D: float, slope: float) -> Zero | None:
        window = approach_window(D, slope, 1e-9 * (1.0 + abs(t)))
        for z in upcoming:
            if z.end >= t - window and z.time <= t + window:
                return z
        return None

    try:
        while True:
            solver.step()
            if solver.status == "failed":
                t_f, y_f = float(solver.t), np.array(solver.y)
                stop_row(t_f, y_f)
                if info is not None and not bounded:
                    st = evals.at(t_f, y_f)
                    D, N = signal(st, info.denominator), signal(st, info.numerator)
                    z = zero_near(t_f, D, (D - D_old) / max(t_f - solver.t_old, 1e-300)) if solver.t_old else None
                    if z is not None:
                        z = judge_ahead(loop, z, (float(solver.t_old), y_old), (t_f, y_f), options.rtol, options.atol)
                        seen.append(z)
                        if may_stop_run(z, bounded):
                            return record(Status.SINGULAR, singular_stop(loop, z, t_f, y_f, D, N))
                advice = ("try simulation.method = 'Radau' or 'LSODA' (for stiff closed loops) or looser rtol/atol"
                          if options.method in EXPLICIT else
                          "try looser rtol/atol, a simulation.max_step, or simulation.method = 'DOP853'")
                return record(Status.FAILED, Stop(Status.FAILED, t_f, f"the integrator ({options.method}) failed at "
                                                  f"t = {t_f:.4f} s: {solver.message}; {advice}", detected_at=t_f,
                                                  state=[float(v) for v in y_f]))
            t_old, t_new, y_new = float(solver.t_old), float(solver.t), np.array(solver.y)
            sol = solver.dense_output()
            st = evals.at(t_new, y_new)
            # Zeros of the denominator this step went over.
            if info is not None:
                if predicted is not None:
                    passed = [z for z in upcoming if t_old < z.time <= t_new]
                else:
                    passed = _scan_step(loop, sol, t_old, t_new, info.denominator)
                for z in passed:
                    if z in upcoming:
                        upcoming.remove(z)
                    zj = judged(z, z.time, sol(z.time))
                    seen.append(zj)
                    if stops_run(zj, bounded):
                        take_outputs(sol, z.time, inclusive=False)
                        stop_row(t_old, y_old)
                        D = D_old if D_old is not None else float("nan")
                        return record(Status.SINGULAR, singular_stop(loop, zj, t_old, y_old, D, zj.numerator))
            take_outputs(sol, t_new)
            bad = first_bad(state_names, y_new, bound) or first_bad(input_names, st.u, bound)
            if info is not None and not bounded:
                D, N = signal(st, info.denominator), signal(st, info.numerator)
                if bad is not None or not (abs(N) < guard * abs(D)):
                    # Something ran away, or the ratio passed its threshold: is a zero of D the cause?
                    slope = (D - D_old) / (t_new - t_old) if D_old is not None else 0.0
                    z = zero_near(t_new, D, slope) if predicted is not None else _extrapolated(t_new, D, slope)
                    if z is not None:
                        zj = judge_ahead(loop, z, (t_old, y_old), (t_new, y_new), options.rtol, options.atol)
                        if may_stop_run(zj, bounded):
                            seen.append(zj)
                            stop_row(t_new, y_new)
                            return record(Status.SINGULAR, singular_stop(loop, zj, t_new, y_new, D, N))
                        if bad is None:  # a removable zero: the ratio is large but finite here
                            guard = 10.0 * max(guard, abs(N / D) if D != 0 else guard)
                    elif bad is None:
                        ratio = abs(N / D) if D != 0 else float("inf")
                        notes.append(f"abs({info.ratio}) = {ratio:.3g} passed max_xi2_ez = {guard:.3g} at t = "
                                     f"{t_new:.4f} s with {info.denominator} = {D:.3e} away from zero (no zero of "
                                     f"{info.denominator} near): not a singularity; the run went on")
                        guard = 10.0 * max(guard, ratio)
                D_old = D
            if bad is not None:
                stop_row(t_new, y_new)
                return record(Status.DIVERGED, divergence_stop(t_new, *bad, bound, y_new))
            y_old = y_new
            if progress is not None:
                progress(t_new)
            if solver.status == "finished":
                return record(Status.COMPLETED, None)
            if options.wall_time is not None and _time.monotonic() - started > options.wall_time:
                stop_row(t_new, y_new)
                advice = ("try simulation.method = 'Radau' or 'LSODA' (stiff), looser rtol/atol, or a larger "
                          "simulation.wall_time" if options.method in EXPLICIT else
                          "try looser rtol/atol, smaller gains (a very fast closed loop needs tiny steps with any "
                          "method) or a larger simulation.wall_time")
                return record(Status.FAILED, Stop(
                    Status.FAILED, t_new, f"gave up after {options.wall_time:g} s of computing at t = {t_new:.4f} s "
                    f"({options.method}, rtol {options.rtol:g}, {solver.nfev} evaluations): the closed loop is too "
                    f"stiff or too fast here; {advice}", detected_at=t_new, state=[float(v) for v in y_new]))
    except KeyboardInterrupt:
        t_i = float(rows_t[-1][-1]) if rows_t else t0
        return record(Status.INTERRUPTED, Stop(Status.INTERRUPTED, t_i, f"interrupted by the user at t = {t_i:.4f} s; "
                                                "the rows computed so far are kept", detected_at=t_i))


def _scan_step(loop: ClosedLoop, sol, t_old: float, t_new: float, name: str) -> list[Zero]:
    """Zeros of a signal over one step, found on the step's dense output (controllers without a prediction)."""
    s = np.linspace(t_old, t_new, 5)

    def value(q: float) -> float:
        with np.errstate(all="ignore"):
            step = loop.evaluate(q, sol(q))
        return float(np.asarray(step.evaluation.signals[name]).reshape(-1)[0])

    values = np.array([value(q) for q in s])
    if np.all(np.sign(values) == np.sign(values[0])) and np.all(values != 0):
        return []
    noise = 100 * np.finfo(float).eps * np.abs(values)
    return [z for z in find_zeros(s, values, noise, value) if t_old < z.time <= t_new]


def _extrapolated(t: float, D: float, slope: float) -> Zero | None:
    """A zero of the denominator just ahead, by linear extrapolation (controllers without a prediction)."""
    if slope == 0 or not np.isfinite(slope) or D * slope >= 0:
        return None
    tc = t - D / slope
    return Zero("crossing", tc, tc, slope=slope)
