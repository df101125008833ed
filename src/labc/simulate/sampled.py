"""The sampled (digital) engine: the controller evaluated every T0, its input held in between.

Between samples the plant is advanced by :meth:`Plant.hold_step` (for the chained form the
exact zero-order-hold flow, so the only approximation is the one a real digital controller
makes). The controller's memory is handed back at every sample: a digital LABC controller
keeps its backward differences there, not in this engine.

A sign change of the controller's denominator between two samples is a zero of it,
judged by the shared verdict (:mod:`labc.analysis.crossings`) with the numerator
interpolated there. With ``on_singularity = "stop"`` the run ends at the first zero the
law cannot pass; with ``"continue"`` it runs through (a sampled controller can: it never
evaluates the law at the zero itself) and lists every zero.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from labc.analysis.crossings import Zero, stops_run
from labc.controllers.base import Controller, Evaluation
from labc.errors import ScenarioError
from labc.outcome import Status, Stop
from labc.simulate.loop import ClosedLoop, LoopStep
from labc.simulate.record import (
    DIVERGENCE_BOUND,
    RunRecord,
    border_time,
    divergence_stop,
    first_bad,
    region_stop,
    rounding,
    sample_zeros,
    singular_stop,
)

SINGULARITY_ACTIONS = ("stop", "continue")


@dataclass(frozen=True)
class SampledOptions:
    """Settings of the sampled engine.

    Attributes
    ----------
    sample_time : float
        T0, seconds.
    on_singularity : str
        ``"stop"`` at the first zero of the denominator the law cannot pass, or ``"continue"``.
    output_step : float or None
        Spacing of the output rows: a multiple of ``sample_time`` (default, or anything
        finer than a sample: every sample). The summary is computed on every sample.
    divergence_bound : float
        States and inputs past this magnitude end the run as ``diverged``.
    """

    sample_time: float
    on_singularity: str = "stop"
    output_step: float | None = None
    divergence_bound: float = DIVERGENCE_BOUND


def sample_times(t0: float, t1: float, sample_time: float) -> np.ndarray:
    """Sample instants t0, t0 + T0, ... up to ``t1`` (inclusive when it is a multiple)."""
    n = int(np.floor((t1 - t0) / sample_time + 1e-9))
    return t0 + np.arange(n + 1) * sample_time


def output_stride(sample_time: float, output_step: float | None) -> int:
    """Samples per output row: one per sample when ``output_step`` is at most ``sample_time``, else
    ``output_step`` must be a whole multiple of it."""
    if output_step is None or output_step <= sample_time * (1 + 1e-9):
        return 1
    m = int(round(output_step / sample_time))
    if m < 1 or abs(m * sample_time - output_step) > 1e-9 * output_step:
        raise ScenarioError(f"simulation.output_step: {output_step:g} is not a whole multiple of simulation.sample_time "
                            f"= {sample_time:g}; use a multiple such as {max(m, 1) * sample_time:g}, or leave it out "
                            "(one row per sample)")
    return m


def own_sample_time(controller: Controller) -> float | None:
    """The sample time a digital controller was designed for (NMPC's, a digital LABC's), None for others.

    A run of it without a sample time of its own is sampled at this one
    (:func:`labc.simulate.sampled_at_own_time`, :func:`labc.simulate.batch.run_batch`).
    """
    period = getattr(controller, "sample_time", None)
    return float(period) if controller.discrete and period is not None else None


def check_sample_time(controller: Controller, T0: float) -> None:
    """Refuse (ScenarioError) to sample a controller at another T0 than the one it was designed for."""
    sample_period = getattr(controller, "sample_time", None)
    if sample_period is not None and abs(sample_period - T0) > 1e-12 * T0:
        raise ScenarioError(f"the controller was designed for T0 = {sample_period:g} s but the engine samples "
                            f"every {T0:g} s; use the same sample time")


class SampledRun:
    """One sampled run's samples and its decisions, shared by the python and the compiled engine.

    An engine fills, sample by sample, the state ``X[k]``, the held input ``U[k]`` and the
    controller's signals ``S[name][k]``, and asks :meth:`decide` after each evaluation and
    :meth:`left_region` when a hold leaves the machine's region: every stop, every zero and
    the record come from here, so the engines cannot differ in them.

    Parameters
    ----------
    loop, x0, t_span, options
        As :func:`run_sampled`.

    Raises
    ------
    ScenarioError
        A sample time that is not positive or differs from the controller's own, an unknown
        ``on_singularity``, an ``output_step`` that is not a multiple of the sample time.
    """

    def __init__(self, loop: ClosedLoop, x0: np.ndarray, t_span: tuple[float, float],
                 options: SampledOptions) -> None:
        T0 = float(options.sample_time)
        if not T0 > 0:
            raise ScenarioError(f"simulation.sample_time: {T0!r} must be > 0")
        if options.on_singularity not in SINGULARITY_ACTIONS:
            raise ScenarioError(f"simulation.on_singularity: {options.on_singularity!r}; use 'stop' or 'continue'")
        controller = loop.controller
        check_sample_time(controller, T0)
        self.loop, self.options, self.T0 = loop, options, T0
        self.stride = output_stride(T0, options.output_step)
        self.t0 = float(t_span[0])
        self.t = sample_times(self.t0, float(t_span[1]), T0)
        self.n = len(self.t)
        nx, nu = loop.n_states, loop.plant.n_inputs
        self.X = np.full((self.n, nx), np.nan)
        self.U = np.full((self.n, nu), np.nan)
        self.S = {name: np.full(self.n, np.nan) for name in controller.signal_names}
        self.X[0] = np.asarray(x0, dtype=float)
        self.info = controller.singularity
        self.bounded = self.info is None or self.info.bounded
        self.structural = controller.structurally_removable(loop.references) if self.info is not None else False
        self.num_err = np.full(self.n, np.nan)
        self.stop: Stop | None = None
        self.status = Status.COMPLETED
        self.last = self.n - 1
        #: The last sample whose denominator was definitely non-zero (-1: none yet).
        self.last_definite = -1
        #: Progress is reported after every ``every``-th sample.
        self.every = max(1, self.n // 100)
        if loop.has_region and not float(np.min(loop.region_margin(self.X[0]))) > 0:
            self.n = 0  # the plant starts outside its map's region: no sample is taken
            self.stop, self.status, self.last = region_stop(loop, self.t0, self.X[0]), Status.LEFT_REGION, 0

    def errors_of_numerator(self, a: int, b: int) -> np.ndarray:
        """The numerator's error at samples a..b-1 (exact flow: rounding only), computed once."""
        num_err, t = self.num_err, self.t
        todo = np.flatnonzero(np.isnan(num_err[a:b])) + a
        if len(todo):
            refs = self.loop.reference_derivatives(t[todo])
            num_err[todo] = self.loop.controller.numerator_error(t[todo], self.loop.controller_state(self.X[todo]),
                                                                 refs, 0.0, 0.0)
        return num_err[a:b]

    def decide(self, k: int) -> bool:
        """After the evaluation of sample ``k``: True (and the stop set) when the run ends there.

        A definite sign change of the denominator since the last definite sample is a zero,
        judged; with ``on_singularity = "stop"`` the first one the law cannot pass ends the
        run. A non-finite input at a sample where the denominator is zero is a zero there.
        A state or an input past the divergence bound ends it as ``diverged``.
        """
        loop, t, X, U, info = self.loop, self.t, self.X, self.U, self.info
        if info is not None:
            den, num = self.S[info.denominator], self.S[info.numerator]
            definite = np.isfinite(den[k]) and abs(den[k]) > rounding(den[k])
            last_definite = self.last_definite
            if definite and last_definite >= 0 and np.sign(den[k]) != np.sign(den[last_definite]):
                a = last_definite
                for z in sample_zeros(t[a:k + 1], den[a:k + 1], num[a:k + 1], self.errors_of_numerator(a, k + 1),
                                      rounding(den[a:k + 1]), self.structural):
                    if stops_run(z, self.bounded) and self.options.on_singularity == "stop":
                        stop = singular_stop(loop, z, float(t[k - 1]), X[k - 1], float(den[k - 1]),
                                             float(num[k - 1]))
                        self.stop, self.status, self.last = stop, Status.SINGULAR, k
                        return True
            if definite:
                self.last_definite = k
            if not np.all(np.isfinite(U[k])) and not definite and np.isfinite(den[k]):
                # The law divides by a denominator that is zero at this very sample.
                z = Zero("tangency", float(t[k]), float(t[k]), noise=float(rounding(den[k])))
                z = z.judged(float(num[k]), float(self.errors_of_numerator(k, k + 1)[0]), self.structural)
                if z.verdict == "removable":
                    z = Zero(z.kind, z.time, z.end, noise=z.noise, numerator=z.numerator,
                             numerator_noise=z.numerator_noise, verdict="undetermined")
                self.stop = singular_stop(loop, z, float(t[k]), X[k], float(den[k]), float(num[k]))
                self.status, self.last = Status.SINGULAR, k
                return True
        bound = self.options.divergence_bound
        bad = first_bad(loop.state_names, X[k], bound) or first_bad(loop.plant.input_names, U[k], bound)
        if bad is not None:
            self.stop, self.status, self.last = divergence_stop(float(t[k]), *bad, bound, X[k]), Status.DIVERGED, k
            return True
        return False

    def left_region(self, k: int, step: LoopStep) -> None:
        """The hold from sample ``k`` (input of ``step``) took the machine out of its map's region: the stop."""
        t = self.t
        self.stop = _left_region(self.loop, float(t[k]), self.X[k], step, float(t[k + 1] - t[k]))
        self.status, self.last = Status.LEFT_REGION, k

    def interrupted(self, k: int) -> None:
        """Ctrl-C during sample ``k``: the samples before it are kept."""
        self.last = last = max(k - 1, 0)
        self.status = Status.INTERRUPTED
        self.stop = Stop(Status.INTERRUPTED, float(self.t[last]), f"interrupted by the user at t = "
                         f"{self.t[last]:.4f} s; the samples computed so far are kept", detected_at=float(self.t[last]))

    def simulator(self, engine: str) -> dict[str, Any]:
        """The simulator metadata of the run on ``engine``."""
        loop = self.loop
        return {"kind": "sampled", "engine": engine, "sample_time": self.T0,
                "derivatives": getattr(loop.controller, "derivatives", None),
                "plant_integration": "exact zero-order-hold flow" if loop.plant.is_chained else
                f"{loop.plant.hold_substeps} RK4 sub-steps per sample",
                "output_step": self.options.output_step}

    def record(self, simulator: dict[str, Any]) -> RunRecord:
        """The run's record: its signals (every ``stride``-th sample and the last), zeros and stop."""
        loop, t, last, info = self.loop, self.t, self.last, self.info
        keep = slice(0, last + 1)
        U = self.U[keep]
        rows = LoopStep(u=U, evaluation=Evaluation(u=U, signals={k: v[keep] for k, v in self.S.items()}))
        with np.errstate(all="ignore"):
            every_sample = loop.signals(t[keep], self.X[keep], rows)
        zeros: list[Zero] = []
        if info is not None:
            den, num = self.S[info.denominator][keep], self.S[info.numerator][keep]
            zeros = sample_zeros(t[keep], den, num, self.errors_of_numerator(0, last + 1), rounding(den),
                                 self.structural)
        out_idx = np.arange(0, last + 1, self.stride)
        if out_idx[-1] != last:
            out_idx = np.append(out_idx, last)  # the last sample (and a stop) is always written
        signals = {name: values[out_idx] for name, values in every_sample.items()}
        return RunRecord(signals=signals, status=self.status, stop=self.stop, zeros=zeros, simulator=simulator,
                         summary_signals=every_sample if self.stride > 1 else None)


def run_sampled(
    loop: ClosedLoop,
    x0: np.ndarray,
    t_span: tuple[float, float],
    options: SampledOptions,
    progress: Callable[[float], None] | None = None,
) -> RunRecord:
    """Simulate a digital controller on a plant from ``x0`` over ``t_span``.

    Parameters
    ----------
    loop : ClosedLoop
        Plant, controller and references.
    x0 : ndarray, shape (n_states,)
        Initial plant state.
    t_span : tuple of float
        ``(t0, t1)``, seconds.
    options : SampledOptions
        Sample time, what to do at a singularity, output spacing.
    progress : callable, optional
        Called with the time reached, about a hundred times per run.

    Returns
    -------
    RunRecord
        One row per sample (or per ``output_step``): u is the input held from that instant.
    """
    run = SampledRun(loop, x0, t_span, options)
    t, X, U, S = run.t, run.X, run.U, run.S
    memory = loop.controller.initial_memory(run.t0, loop.controller_state(X[0]))
    k = 0
    try:
        for k in range(run.n):
            with np.errstate(all="ignore"):
                step = loop.evaluate(t[k], X[k], memory)
            memory = step.evaluation.memory
            U[k] = step.u
            for name in S:
                S[name][k] = float(np.asarray(step.evaluation.signals[name]).reshape(-1)[0])
            if run.decide(k):
                break
            if k + 1 < run.n:
                X[k + 1] = loop.hold_step(float(t[k]), X[k], step, float(t[k + 1] - t[k]))
                if loop.has_region and not float(np.min(loop.region_margin(X[k + 1]))) > 0:
                    run.left_region(k, step)
                    break
            if progress is not None and k % run.every == 0:
                progress(float(t[k]))
    except KeyboardInterrupt:
        run.interrupted(k)
    return run.record(run.simulator("python"))


def run_sampled_engine(
    loop: ClosedLoop,
    x0: np.ndarray,
    t_span: tuple[float, float],
    options: SampledOptions,
    progress: Callable[[float], None] | None = None,
    engine: str = "auto",
) -> tuple[RunRecord, str | None]:
    """One sampled run on ``engine``: the compiled sampled engine where it can run the loop, else this one.

    Parameters
    ----------
    loop, x0, t_span, options, progress
        As :func:`run_sampled`.
    engine : {"auto", "compiled", "python"}
        ``"python"``: :func:`run_sampled`; otherwise
        :func:`labc.compiled.sampled.run_compiled_sampled`, falling back to :func:`run_sampled`
        for a loop it has no kernel for.

    Returns
    -------
    record : RunRecord
        The run.
    fallback : str or None
        Why the python engine ran although another was asked for (None: it was not).
    """
    if engine != "python":
        from labc.compiled.programs import NotCompilable

        try:
            from labc.compiled.sampled import run_compiled_sampled

            return run_compiled_sampled(loop, x0, t_span, options, progress), None
        except NotCompilable as exc:
            fallback = f"the compiled sampled engine cannot run this loop ({exc})"
            return run_sampled(loop, x0, t_span, options, progress), fallback
    return run_sampled(loop, x0, t_span, options, progress), None


def _left_region(loop: ClosedLoop, t: float, x: np.ndarray, step: LoopStep, h: float) -> Stop:
    """The stop of a run whose plant left its map's region during the hold from ``t``: located within it."""
    def margin(s: float) -> float:
        return float(np.min(loop.region_margin(loop.hold_step(t, x, step, s - t))))

    tb = border_time(margin, t, t + h)
    return region_stop(loop, tb, loop.hold_step(t, x, step, tb - t), detected_at=t + h)
