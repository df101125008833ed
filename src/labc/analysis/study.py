"""``labc study``: many random initial states, several law variants, one table.

The distribution of initial states is stated in the scenario's ``[study]`` table (uniform
in a box); the same seeded sample is used for every variant, so the variants are compared
on identical states. Each variant is one controller (the LABC law with its sacrificed
variable) run as one batch (:func:`labc.simulate.batch.run_batch`); a member's status and
metrics come from the same code as a single run's (:mod:`labc.outcome`,
:mod:`labc.analysis.metrics`, :mod:`labc.analysis.crossings`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from labc.controllers import LabcController, LawOptions
from labc.errors import ScenarioError
from labc.outcome import Status
from labc.references import References
from labc.plants import ChainedForm
from labc.scenario import Scenario
from labc import limits
from labc.simulate.batch import (DEFAULT_BATCH_STEP, STEP_LADDER, BatchOptions, BatchRecord, choose_step, member_zeros,
                                 run_batch)
from labc.simulate.halving import scaled_tolerance
from labc.simulate.loop import ClosedLoop

VARIANTS = ("paper", "damped", "planned")
#: Completed members of each variant run again with half the step: the accuracy stated in the report.
ACCURACY_MEMBERS = 16
#: Relative accuracy of the final states that ``study.step = "auto"`` (the default) chooses each variant's step
#: for (:func:`labc.simulate.batch.choose_step`).
DEFAULT_ACCURACY = 1e-6



@dataclass(frozen=True)
class StudySettings:
    """The ``[study]`` table: distribution of initial states and the variants to compare."""

    xi_low: tuple[float, float, float]
    xi_high: tuple[float, float, float]
    xi_dot_low: tuple[float, float, float] = (0.0, 0.0, 0.0)
    xi_dot_high: tuple[float, float, float] = (0.0, 0.0, 0.0)
    variants: tuple[str, ...] = VARIANTS
    damped_epsilon: float = 1e-3
    plan_horizon: float | None = None
    step: float | None = None
    tolerance: float = 1e-3
    accuracy: float = DEFAULT_ACCURACY
    halve_steps: bool = True


def study_settings(scenario: Scenario) -> StudySettings:
    """Validate and return the scenario's ``[study]`` table (ScenarioError naming the key)."""
    src = scenario.source
    table = scenario.study
    if table is None:
        raise ScenarioError(f"{src}: study: missing; add a [study] table with xi_low and xi_high "
                            "(see docs/study.md)")

    def triple(key: str, default: Any = None) -> tuple[float, float, float]:
        value = table.get(key, default)
        if value is None:
            raise ScenarioError(f"{src}: study.{key}: missing; add {key} = [a, b, c]")
        if (not isinstance(value, list) or len(value) != 3
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise ScenarioError(f"{src}: study.{key}: expected 3 numbers, got {value!r}; write e.g. [-1.0, 0.0, 1.0]")
        return tuple(float(v) for v in value)  # type: ignore[return-value]

    lo, hi = triple("xi_low"), triple("xi_high")
    dlo, dhi = triple("xi_dot_low", [0.0, 0.0, 0.0]), triple("xi_dot_high", [0.0, 0.0, 0.0])
    for name, a, b in (("xi", lo, hi), ("xi_dot", dlo, dhi)):
        if any(x > y for x, y in zip(a, b)):
            raise ScenarioError(f"{src}: study.{name}_low: above {name}_high; swap the bounds")
    variants = table.get("variants", list(VARIANTS))
    if not isinstance(variants, list) or not variants or any(v not in VARIANTS for v in variants):
        raise ScenarioError(f"{src}: study.variants: {variants!r}; use a list from {list(VARIANTS)}")
    if "planned" in variants and scenario.task != "positioning":
        raise ScenarioError(f"{src}: study.variants: 'planned' needs task = 'positioning'; remove it")
    numbers: dict[str, Any] = {}
    step = table.get("step", "auto")
    if step != "auto":
        if isinstance(step, bool) or not isinstance(step, (int, float)) or not step > 0:
            raise ScenarioError(f"{src}: study.step: {step!r}; write a number > 0 (the RK4 step, s) or \"auto\" "
                                "(chosen per variant, the default)")
        numbers["step"] = float(step)
    for key, default in (("damped_epsilon", 1e-3), ("tolerance", 1e-3), ("accuracy", DEFAULT_ACCURACY)):
        value = table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise ScenarioError(f"{src}: study.{key}: {value!r} must be a number > 0; write e.g. {default}")
        numbers[key] = float(value)
    halve = table.get("halve_steps", True)
    if not isinstance(halve, bool):
        raise ScenarioError(f"{src}: study.halve_steps: {halve!r}; write true (halve RK4 steps where their estimated "
                            "error asks for it, the default) or false (fixed steps)")
    horizon = table.get("plan_horizon")
    if "planned" in variants:
        if isinstance(horizon, bool) or not isinstance(horizon, (int, float)) or not 0 < horizon <= scenario.duration:
            raise ScenarioError(f"{src}: study.plan_horizon: {horizon!r}; the 'planned' variant needs a horizon "
                                f"in (0, duration = {scenario.duration:g}]")
        horizon = float(horizon)
    return StudySettings(xi_low=lo, xi_high=hi, xi_dot_low=dlo, xi_dot_high=dhi, variants=tuple(variants),
                         plan_horizon=horizon, halve_steps=halve, **numbers)


def sample_initial_states(settings: StudySettings, samples: int, seed: int) -> np.ndarray:
    """``samples`` initial states (B, 6), uniform in the study's box, from ``seed``."""
    rng = np.random.default_rng(seed)
    lo = np.array(settings.xi_low + settings.xi_dot_low)
    hi = np.array(settings.xi_high + settings.xi_dot_high)
    return lo + (hi - lo) * rng.random((samples, 6))


def variant_loop(scenario: Scenario, settings: StudySettings, variant: str, states: np.ndarray) -> ClosedLoop:
    """The batched closed loop of one variant (the scenario's plant, its model and force limits; its limits on
    u1, u2 apply to each)."""
    limits = {"u1_max": scenario.law.u1_max, "u2_max": scenario.law.u2_max}
    machine = {"model": scenario.build_model(), "input_limits": scenario.plant_limits}
    plant = scenario.build_plant()
    if variant == "paper":
        return ClosedLoop(plant, LabcController(scenario.gains, LawOptions(**limits)), scenario.references(),
                          scenario.task, **machine)
    if variant == "damped":
        law = LawOptions("damped", settings.damped_epsilon, **limits)
        return ClosedLoop(plant, LabcController(scenario.gains, law), scenario.references(), scenario.task, **machine)
    plan = ChainedForm.plan_rest_to_rest(states[:, :3], states[:, 3:], settings.plan_horizon)
    refs = References(xi1=plan.xi1, xi2=plan.xi2, xi3=plan.xi3, admissible=True, starts_on_state=True)
    return ClosedLoop(plant, LabcController(scenario.gains, LawOptions("planned", plan.epsilon, **limits)), refs,
                      scenario.task, **machine)


@dataclass
class StudyResult:
    """Per-variant outcomes over the same sample of initial states."""

    scenario: Scenario
    settings: StudySettings
    samples: int
    seed: int
    states: np.ndarray
    records: dict[str, BatchRecord]
    stopped_choosing: bool = False

    @property
    def interrupted(self) -> bool:
        """True when Ctrl-C stopped the study (some variants may be missing or partial)."""
        return self.stopped_choosing or any(np.any(r.status == Status.INTERRUPTED.value)
                                            for r in self.records.values())

    def step(self, variant: str) -> float:
        """The RK4 step the variant ran with (the scenario's, or the one chosen for it)."""
        return float(self.records[variant].simulator["step"])

    def table(self) -> list[dict[str, Any]]:
        """One row per variant: fractions of each outcome, percentiles of the metrics over the converged runs."""
        rows = []
        for name, rec in self.records.items():
            def pct(values: np.ndarray, q: float) -> float | None:
                values = np.asarray(values, dtype=float)
                finite = values[np.isfinite(values)]
                return float(np.percentile(finite, q)) if len(finite) else None

            ok = rec.converged
            m = rec.summary
            singular = rec.status == Status.SINGULAR.value
            rows.append({
                "variant": name,
                "converged": float(np.mean(ok)),
                "completed": rec.fraction(Status.COMPLETED),
                "singular": rec.fraction(Status.SINGULAR),
                "diverged": rec.fraction(Status.DIVERGED),
                "failed": rec.fraction(Status.FAILED),
                "left_region": rec.fraction(Status.LEFT_REGION),
                "interrupted": rec.fraction(Status.INTERRUPTED),
                "median_singular_time": pct(rec.stop_time[singular], 50),
                "median_peak_u1": pct(m["peak_abs_u1"][ok], 50), "p95_peak_u1": pct(m["peak_abs_u1"][ok], 95),
                "median_peak_u2": pct(m["peak_abs_u2"][ok], 50), "p95_peak_u2": pct(m["peak_abs_u2"][ok], 95),
                "max_peak_u2": pct(m["peak_abs_u2"][ok], 100),
                "median_settling": pct(m["settling_time"][ok], 50), "p95_settling": pct(m["settling_time"][ok], 95),
            })
        return rows


def batch_options(scenario: Scenario, settings: StudySettings) -> BatchOptions:
    """The batch engine's settings of a study: its step and tolerance, the scenario's verdict tolerances."""
    sim = scenario.simulation
    return BatchOptions(step=settings.step or DEFAULT_BATCH_STEP, tolerance=settings.tolerance,
                        divergence_bound=sim.divergence_bound, rtol=sim.rtol, atol=sim.atol,
                        accuracy_members=ACCURACY_MEMBERS)


def stepped_options(loop: ClosedLoop, x0: np.ndarray, span: tuple[float, float], options: BatchOptions,
                    settings: StudySettings, engine: str = "compiled",
                    predicted: list | None = None) -> tuple[BatchOptions, dict[str, Any] | None]:
    """The batch options of one variant with its RK4 step: the study's, or with ``step = "auto"`` the one
    :func:`labc.simulate.batch.choose_step` chooses for the variant's loop and states (returned too, else None).
    With ``halve_steps``, steps are halved where their error asks for it, at the study's accuracy as the local
    tolerance of a 0.08-s step (:func:`labc.simulate.halving.scaled_tolerance`).
    ``predicted``: the members' zeros of the denominator, when known."""
    local = settings.accuracy if settings.halve_steps else None
    if settings.step is not None:
        return dataclasses.replace(options, step=settings.step,
                                   local_tolerance=scaled_tolerance(local, settings.step)), None
    choice = choose_step(loop, x0, span, options, settings.accuracy, engine=engine, max_steps=limits.MAX_STUDY_STEPS,
                         predicted=predicted, local_tolerance=local)
    return dataclasses.replace(options, step=choice["step"], local_tolerance=choice["local_tolerance"]), choice


def run_study(scenario: Scenario, samples: int = 1000, seed: int = 0,
              progress: Callable[[str, int, int], Callable[[int], None]] | None = None,
              engine: str = "compiled") -> StudyResult:
    """Simulate every variant of the study over the same ``samples`` random initial states.

    Parameters
    ----------
    scenario : Scenario
        Gains, task, horizon and the ``[study]`` table.
    samples : int
        Number of initial states (> 0).
    seed : int
        Seed of the random generator (NumPy ``default_rng``).
    progress : callable, optional
        ``progress(variant, index, total_steps)`` returns a callback taking a step count
        (the CLI passes a progress bar).
    engine : {"compiled", "auto", "python"}
        The batch engine (:func:`labc.simulate.batch.run_batch`): the same steps, rules and
        metrics either way; the compiled one runs the members on every core.

    Returns
    -------
    StudyResult
    """
    if samples < 1:
        raise ScenarioError(f"--samples {samples}: must be at least 1")
    settings = study_settings(scenario)
    states = sample_initial_states(settings, samples, seed)
    records: dict[str, BatchRecord] = {}
    span = (0.0, scenario.duration)
    if settings.step is None:  # "auto": even the coarsest step tried must keep within the run-size limit
        limits.check_run_length(scenario.source, "study.step", scenario.duration, max(STEP_LADDER),
                                limits.MAX_STUDY_STEPS, "MAX_STUDY_STEPS", "RK4 steps")
    stopped_choosing = False
    # The paper and damped laws share their denominator, D = xi1_ref'' + k11 e1' + k10 e1 (the
    # xi1 subsystem does not depend on the sacrificed variable): its zeros are predicted once.
    shared_zeros: list | None = None
    for i, variant in enumerate(settings.variants):
        loop = variant_loop(scenario, settings, variant, states)
        x0 = loop.initial_state(0.0, loop.plant.from_chained(states))
        predicted = None
        if variant != "planned":
            if shared_zeros is None:
                shared_zeros = member_zeros(loop, x0, *span)
            predicted = shared_zeros
        options, choice = stepped_options(loop, x0, span, batch_options(scenario, settings), settings, engine,
                                          predicted)
        if choice is not None and choice["interrupted"]:
            stopped_choosing = True
            break  # Ctrl-C: the variants done so far are kept, the others are not started
        n_steps = int(np.ceil(scenario.duration / options.step - 1e-9))
        callback = progress(variant, i, n_steps) if progress is not None else None
        # The pilot's run at half the accepted step is the accuracy check's: it is not run again.
        halved = choice.pop("halved_run", None) if choice is not None else None
        records[variant] = run_batch(loop, x0, span, options, progress=callback, engine=engine, predicted=predicted,
                                     halved=halved)
        if choice is not None:
            records[variant].simulator["step_choice"] = choice
        if np.any(records[variant].status == Status.INTERRUPTED.value):
            break  # Ctrl-C: the variants done so far are kept, the others are not started
    return StudyResult(scenario=scenario, settings=settings, samples=samples, seed=seed, states=states,
                       records=records, stopped_choosing=stopped_choosing)


def settings_dict(settings: StudySettings) -> dict[str, Any]:
    """The study settings as plain data."""
    return dataclasses.asdict(settings)
