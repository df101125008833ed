"""Simulation: the closed loop, three engines that take dynamics, and :func:`simulate`, the one
front end that reads a :class:`~labc.scenario.Scenario`.

Engines (each takes a :class:`ClosedLoop`, an initial state and a time span):

* :func:`run_continuous`: adaptive integration (SciPy's ``OdeSolver`` classes);
* :func:`labc.compiled.engine.run_compiled`: the same continuous loop in Numba kernels (the
  LABC, cascade, sigma and flatness laws on the chained form and the planar machines, DOP853),
  the default of :func:`simulate` where it applies;
* :func:`run_sampled`: a digital controller, input held between samples;
* :func:`labc.compiled.sampled.run_compiled_sampled`: the same sample loop in a Numba kernel
  (the LABC law on the chained form and the planar machines), the default where it applies;
* :func:`run_batch`: many initial states at once, fixed-step RK4, summaries only.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from labc.controllers.base import Controller
from labc.errors import LabcTypeError, ScenarioError
from labc.outcome import EXIT_CODES, Status, Stop
from labc.plants.base import Plant
from labc.references import References
from labc.scenario import Scenario
from labc.simulate.batch import BatchOptions, BatchRecord, run_batch
from labc.simulate.continuous import ContinuousOptions, run_continuous
from labc.simulate.finish import finish_result
from labc.simulate.loop import ClosedLoop
from labc.simulate.record import RunRecord
from labc.simulate.result import COLUMNS, Result
from labc.simulate.sampled import SampledOptions, own_sample_time, run_sampled, run_sampled_engine

#: Kept for code written against the first interface: the stop of a singular run.
Singularity = Stop


def closed_loop(scenario: Scenario, controller: Controller | None = None, plant: Plant | None = None) -> ClosedLoop:
    """The closed loop of a scenario, with its own or the given controller and plant.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    controller : Controller, optional
        Used instead of the one the scenario names (its ``[limits]`` are applied to it).
    plant : Plant, optional
        Used instead of ``[plant]`` (and then ``[plant.model_error]`` is not applied).

    Notes
    -----
    ``[plant.model_error]`` gives the controller a model of other parameters than the
    simulated machine's; ``[limits]`` on the plant's own inputs (a machine's forces) saturate
    them after the map; ``[noise]`` wraps the controller in
    :class:`~labc.controllers.perturb.MeasurementNoise`, with the noise added in the plant's
    coordinates.
    """
    if controller is None:
        controller = scenario.build_controller()
    elif not isinstance(controller, Controller):
        raise LabcTypeError(f"controller: expected a labc.controllers.Controller instance, got "
                            f"{type(controller).__name__}")
    limits = {k: v for k, v in (("u1", scenario.law.u1_max), ("u2", scenario.law.u2_max)) if v is not None}
    if limits:  # [limits] apply to any controller (LABC already has them inside its law: this is a no-op)
        controller = controller.with_input_limits(limits)
    model = None
    if plant is None:
        plant, model = scenario.build_plant(), scenario.build_model()  # [plant.model_error]: the controller's model
    elif not isinstance(plant, Plant):
        raise LabcTypeError(f"plant: expected a labc.plants.Plant instance, got {type(plant).__name__}")
    std = scenario.noise_std()
    if std is not None:
        from labc.controllers.perturb import MeasurementNoise

        controller = MeasurementNoise(controller, std, seed=scenario.noise["seed"], plant=model or plant)
    true_refs = scenario.references()
    refs = true_refs
    if model is not None and "p_x" in scenario.reference:  # the controller maps the path of P with its own lam
        xi1, xi3 = model.chained_outputs(*plant.point_of_chained(true_refs.xi1, true_refs.xi3))
        refs = References(xi1=xi1, xi2=None, xi3=xi3)
    return ClosedLoop(plant, controller, refs, scenario.task, model=model, input_limits=scenario.plant_limits,
                      true_references=true_refs)


#: Engines of :func:`simulate`: ``"auto"`` (the compiled engine where it can run the loop, else
#: the python engine), ``"python"`` (SciPy's solvers and the python sample loop, any plant and
#: controller) and ``"compiled"`` (Numba kernels; continuous: the LABC, cascade, sigma and flatness
#: laws on the chained form and the planar machines, DOP853; sampled: the LABC law).
ENGINES = ("auto", "python", "compiled")

def simulate(scenario: Scenario, times: Any = None, progress: Any = None, *, controller: Controller | None = None,
             plant: Plant | None = None, engine: str = "auto", **options: Any) -> Result:
    """Simulate a scenario's closed loop.

    Parameters
    ----------
    scenario : Scenario
        From :func:`labc.load_scenario` or :func:`labc.scenario_from_dict`.
    times : array_like, optional
        Output times of the continuous engine (ascending, within [0, duration]);
        default: every ``simulation.output_step``. The sampled engine outputs every sample
        (or every ``output_step``, a multiple of the sample time).
    progress : callable, optional
        Called with the simulated time reached, now and then.
    controller : Controller, optional
        A controller to use instead of the scenario's (a user's own class, for instance).
    plant : Plant, optional
        A plant to use instead of the scenario's ``[plant]``; the scenario's initial state
        is in chained coordinates and is mapped with ``plant.from_chained``.
    engine : str
        ``"auto"`` (default): the compiled engine (Numba kernels: the same loop, statuses and
        zeros, the arithmetic compiled) wherever it can run the loop, the python engine
        otherwise (a plant or controller without a kernel, a method other than DOP853, a
        sampled run of another law than LABC or with noise on a machine). ``"python"``:
        SciPy's solvers and the python sample loop, to check a run against. ``"compiled"``: as
        ``"auto"``, with a note also when a sampled run falls back. The
        simulator metadata says which engine ran (``engine``), which was asked for
        (``engine_requested``) and why the python engine ran instead (``engine_fallback``);
        a continuous loop that could not be compiled also gets a note.
    **options
        Overrides of the scenario's ``[simulation]`` keys, validated the same way:
        ``method``, ``rtol``, ``atol``, ``max_step``, ``output_step``, ``sample_time``,
        ``derivatives``, ``on_singularity``, ``max_xi2_ez``, ``divergence_bound``, ``wall_time``,
        ``max_rows``.

    Returns
    -------
    Result
        ``status`` says how the run ended (:class:`labc.outcome.Status`); a run that did not
        complete has ``stop`` set and keeps its partial data. Nothing is raised for a
        singular, diverged, failed or interrupted run.

    Raises
    ------
    ScenarioError
        An option is wrong, or the run would hold more rows than ``simulation.max_rows``
        (:meth:`Scenario.check_run_size`).

    Examples
    --------
    >>> import labc
    >>> sc = labc.load_scenario("paper-tracking")
    >>> res = labc.simulate(sc, rtol=1e-8, atol=1e-10)
    >>> res.status
    <Status.COMPLETED: 'completed'>
    """
    if engine not in ENGINES:
        raise ScenarioError(f"engine: {engine!r}; use 'auto', 'python' or 'compiled'")
    notes: list[str] = []
    if not isinstance(scenario, Scenario):
        raise ScenarioError(f"scenario: expected a labc.Scenario (from labc.load_scenario), got "
                            f"{type(scenario).__name__}; load it with labc.load_scenario(path)")
    if options:
        scenario = scenario.with_simulation(**options)
    loop = closed_loop(scenario, controller, plant)
    own = sampled_at_own_time(scenario, loop.controller)
    if own is not scenario:
        scenario, loop = own, closed_loop(own, controller, plant)
    if times is None:
        scenario.check_run_size()  # before anything is allocated (labc.limits)
    sim = scenario.simulation
    x0 = loop.initial_state(0.0, loop.plant.from_chained(np.array(scenario.initial_state, dtype=float)))
    span = (0.0, scenario.duration)
    fallback = None  # why the python engine ran although another one could have been used
    if sim.sampled:
        if times is not None:
            raise ScenarioError("times: the sampled simulator outputs one row per sample; leave times out "
                                "or drop simulation.sample_time")
        sampled_options = SampledOptions(sim.sample_time, sim.on_singularity, sim.output_step, sim.divergence_bound)
        record, fallback = run_sampled_engine(loop, x0, span, sampled_options, progress, engine)
        if fallback is not None and engine == "compiled":  # asked for explicitly: say so among the notes too
            notes.append(f"{fallback}: it ran on the python engine")
    else:
        if times is not None:
            times = np.asarray(times, dtype=float).ravel()
            if (len(times) == 0 or not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0)
                    or times[0] < 0 or times[-1] > scenario.duration):
                raise ScenarioError(f"times: need ascending finite values within [0, duration = "
                                    f"{scenario.duration:g}]; fix the array")
        record = None
        if engine != "python":
            from labc.compiled.programs import NotCompilable

            try:
                from labc.compiled.engine import run_compiled

                record = run_compiled(loop, x0, span, continuous_options(scenario), times, progress)
            except NotCompilable as exc:
                fallback = f"the compiled engine cannot run this loop ({exc})"
                notes.append(f"{fallback}: it ran on the python engine")
        if record is None:
            record = run_continuous(loop, x0, span, continuous_options(scenario), times, progress)
    record.simulator = {**record.simulator, "engine_requested": engine, "engine_fallback": fallback}
    return finish_result(loop, record, scenario.to_dict(), notes=[*reference_notes(scenario), *notes])


def sampled_at_own_time(scenario: Scenario, controller: Controller) -> Scenario:
    """The scenario a digital controller with a sample time of its own (NMPC) runs: sampled at that time.

    Unchanged when the scenario sets ``simulation.sample_time`` itself (a controller whose
    own sample time differs refuses it when built) or the controller is not digital.
    """
    period = own_sample_time(controller)
    if period is not None and scenario.simulation.sample_time is None:
        return scenario.with_simulation(sample_time=period)
    return scenario


def continuous_options(scenario: Scenario) -> ContinuousOptions:
    """The continuous engine's settings from a scenario's ``[simulation]``."""
    sim = scenario.simulation
    return ContinuousOptions(method=sim.method, rtol=sim.rtol, atol=sim.atol, max_step=sim.max_step,
                             output_step=sim.output_step, max_xi2_ez=sim.max_xi2_ez,
                             divergence_bound=sim.divergence_bound, wall_time=sim.wall_time)


def reference_notes(scenario: Scenario) -> list[str]:
    """Warnings about the references: not admissible as given, or an xi1_ref'' that leaves xi2 free."""
    ref = scenario.reference
    if scenario.task != "tracking":
        return []
    notes = []
    x1, x2, x3 = scenario.references()
    t = np.linspace(0.0, scenario.duration, 2001)
    d1 = x1.derivatives(t, 2)[2]
    if x2 is not None and np.any(d1 == 0.0):
        first = float(t[np.flatnonzero(d1 == 0.0)[0]])
        where = "on the whole horizon" if np.all(d1 == 0.0) else f"from t = {first:.4g} s on part of the horizon"
        notes.append(f"xi1_ref'' = 0 {where}: there xi3'' = xi2 xi1'' does not depend on xi2, so the references "
                     "do not determine xi2 and the law does not steer xi2 to xi2_ref (e2 need not converge)")
    if all(k in ref for k in ("xi1", "xi2", "xi3")):
        lhs, rhs = x3.derivatives(t, 2)[2], x2(t) * d1
        residual = float(np.max(np.abs(lhs - rhs)))
        scale = max(float(np.max(np.abs(lhs))), float(np.max(np.abs(rhs))), 1e-300)
        if residual > 1e-9 * scale:
            notes.append(f"the references are not admissible: max |xi3_ref'' - xi2_ref xi1_ref''| = {residual:.3g} "
                         "on the horizon, so the errors cannot all vanish; give only one of xi2, xi3")
    return notes


__all__ = [
    "COLUMNS",
    "EXIT_CODES",
    "BatchOptions",
    "BatchRecord",
    "ClosedLoop",
    "ContinuousOptions",
    "ENGINES",
    "Result",
    "RunRecord",
    "SampledOptions",
    "Singularity",
    "Status",
    "Stop",
    "closed_loop",
    "continuous_options",
    "finish_result",
    "run_batch",
    "run_continuous",
    "run_sampled",
    "simulate",
]
