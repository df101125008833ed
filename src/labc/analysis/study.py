"""``labc study``: many random initial states, several law variants, one table.

The distribution of initial states is stated in the scenario's ``[study]`` table (uniform
in a box); the same seeded sample is used for every variant, so the variants are compared
on identical states. Each variant runs as one batch (:func:`labc.simulate.batch.simulate_batch`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from labc.controllers import LawOptions
from labc.errors import ScenarioError
from labc.references.planner import plan_rest_to_rest
from labc.scenario import Scenario
from labc.simulate.batch import BatchMetrics, simulate_batch
from labc.simulate.common import ClosedLoop

VARIANTS = ("paper", "damped", "planned")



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
    step: float = 0.01
    tolerance: float = 1e-3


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
    if "planned" in variants and scenario.controller != "positioning":
        raise ScenarioError(f"{src}: study.variants: 'planned' needs controller = 'positioning'; remove it")
    numbers = {}
    for key, default in (("damped_epsilon", 1e-3), ("step", 0.01), ("tolerance", 1e-3)):
        value = table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise ScenarioError(f"{src}: study.{key}: {value!r} must be a number > 0; write e.g. {default}")
        numbers[key] = float(value)
    horizon = table.get("plan_horizon")
    if "planned" in variants:
        if isinstance(horizon, bool) or not isinstance(horizon, (int, float)) or not 0 < horizon <= scenario.duration:
            raise ScenarioError(f"{src}: study.plan_horizon: {horizon!r}; the 'planned' variant needs a horizon "
                                f"in (0, duration = {scenario.duration:g}]")
        horizon = float(horizon)
    return StudySettings(xi_low=lo, xi_high=hi, xi_dot_low=dlo, xi_dot_high=dhi, variants=tuple(variants),
                         plan_horizon=horizon, **numbers)


def sample_initial_states(settings: StudySettings, samples: int, seed: int) -> np.ndarray:
    """``samples`` initial states (B, 6), uniform in the study's box, from ``seed``."""
    rng = np.random.default_rng(seed)
    lo = np.array(settings.xi_low + settings.xi_dot_low)
    hi = np.array(settings.xi_high + settings.xi_dot_high)
    return lo + (hi - lo) * rng.random((samples, 6))


def variant_loop(scenario: Scenario, settings: StudySettings, variant: str, states: np.ndarray) -> ClosedLoop:
    """The batched closed loop of one variant (limits of the scenario apply to each)."""
    limits = {"u1_max": scenario.law.u1_max, "u2_max": scenario.law.u2_max}
    refs = scenario.references()
    if variant == "paper":
        return ClosedLoop(refs, scenario.gains, LawOptions(**limits))
    if variant == "damped":
        return ClosedLoop(refs, scenario.gains, LawOptions("damped", settings.damped_epsilon, **limits))
    plan = plan_rest_to_rest(states[:, :3], states[:, 3:], settings.plan_horizon)
    return ClosedLoop((plan.xi1, plan.xi2, plan.xi3), scenario.gains,
                      LawOptions("planned", plan.epsilon, **limits))


@dataclass
class StudyResult:
    """Per-variant metrics over the same sample of initial states."""

    scenario: Scenario
    settings: StudySettings
    samples: int
    seed: int
    states: np.ndarray
    metrics: dict[str, BatchMetrics]

    def table(self) -> list[dict[str, Any]]:
        """One row per variant: fractions and percentiles of the metrics."""
        rows = []
        for name, m in self.metrics.items():
            def pct(values: np.ndarray, q: float) -> float | None:
                finite = values[np.isfinite(values)]
                return float(np.percentile(finite, q)) if len(finite) else None

            ok = m.converged
            rows.append({
                "variant": name,
                "converged": float(np.mean(ok)),
                "singular": float(np.mean(np.isfinite(m.singular_at))),
                "median_singular_time": pct(m.singular_at, 50),
                "median_peak_u1": pct(m.peak_u1[ok], 50), "p95_peak_u1": pct(m.peak_u1[ok], 95),
                "median_peak_u2": pct(m.peak_u2[ok], 50), "p95_peak_u2": pct(m.peak_u2[ok], 95),
                "max_peak_u2": pct(m.peak_u2[ok], 100),
                "median_settling": pct(m.settling_time, 50), "p95_settling": pct(m.settling_time, 95),
            })
        return rows


def run_study(scenario: Scenario, samples: int = 1000, seed: int = 0,
              progress: Callable[[str, int, int], Callable[[int], None]] | None = None) -> StudyResult:
    """Simulate every variant of the study over the same ``samples`` random initial states.

    Parameters
    ----------
    scenario : Scenario
        Gains, controller, horizon and the ``[study]`` table.
    samples : int
        Number of initial states (> 0).
    seed : int
        Seed of the random generator (NumPy ``default_rng``).
    progress : callable, optional
        ``progress(variant, index, total_steps)`` returns a callback taking a step count
        (the CLI passes a progress bar).

    Returns
    -------
    StudyResult
    """
    if samples < 1:
        raise ScenarioError(f"--samples {samples}: must be at least 1")
    settings = study_settings(scenario)
    states = sample_initial_states(settings, samples, seed)
    metrics: dict[str, BatchMetrics] = {}
    n_steps = int(np.ceil(scenario.duration / settings.step - 1e-9))
    for i, variant in enumerate(settings.variants):
        loop = variant_loop(scenario, settings, variant, states)
        callback = progress(variant, i, n_steps) if progress is not None else None
        metrics[variant] = simulate_batch(loop, states, scenario.duration, step=settings.step,
                                          max_xi2_ez=scenario.simulation.max_xi2_ez,
                                          tolerance=settings.tolerance,
                                          against_origin=scenario.controller == "positioning", progress=callback)
    return StudyResult(scenario=scenario, settings=settings, samples=samples, seed=seed, states=states,
                       metrics=metrics)


def settings_dict(settings: StudySettings) -> dict[str, Any]:
    """The study settings as plain data."""
    return dataclasses.asdict(settings)
