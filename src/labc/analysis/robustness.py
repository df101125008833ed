"""How a machine's tracking or positioning degrades: ``labc robustness``.

Three families of runs over one nominal machine scenario, each run through
:func:`labc.simulate` exactly as ``labc run`` would make it (its status, summary and notes):

(a) **model error** (``[plant.model_error]``): the controller's model of one physical
    parameter is ``(1 + level)`` times the true one, each parameter alone and all of them
    together, at the same signed levels. The default parameters are those of the part of
    the machine whose motion the chained form describes (:data:`MODEL_PARAMETERS`): for the
    PPR arm the passive link's ``m3``, ``I3`` and ``l`` (they set lam, so a wrong model maps
    the state, the path of P and the chained inputs wrongly); for the hovercraft its ``m``,
    ``J`` and, when it turns with a lateral force (``d > 0``), ``d``. The carriages' masses
    ``m1``, ``m2`` of the arm only scale the forces; pass them in
    :attr:`RobustnessLevels.parameters` to include them.
(b) **measurement noise** (``[noise]``): white Gaussian noise of standard deviation
    ``level`` on each of q = (x, y, theta) (m, m, rad) and q_dot (m/s, m/s, rad/s), the
    same seed at every level (so the levels scale the same draws), read by the controller
    sampled every :data:`~labc.controllers.perturb.NOISE_SAMPLE_TIME` = 0.01 s (or the
    scenario's ``simulation.sample_time``, or a digital law's own sample time). Level 0 is
    the noise-free run of the same sampled controller: the reference of this family, since
    sampling alone changes a run.
(c) **force limits** (``[limits]`` on the machine's inputs): each input saturated at a
    fraction of its own peak abs(F) in the nominal run, each input alone and all together.

The nominal run is the scenario without the keys the families set (its own
``[plant.model_error]``, ``[noise]`` and limits on the machine's inputs are dropped, and a
note says so); it is the reference row. Each row: the status (``left_region`` when the
machine left the region of its chained-form map, ``diverged``, ``singular``, ...), when the
run ended, the final abs(e1), abs(e2), abs(e3), their largest (``final_target_error``) and
``converged`` of the run summary, the IAE of e1..e3
(:func:`labc.analysis.metrics.integral_metrics`, over the simulated part: a run that
stopped early has smaller integrals, its status says so), the peak abs(F) of each input (the
forces the machine received, after any limit) and the peak abs(theta).

The chained form itself has no physical parameters to mismatch and no forces: it is
refused (its noise and input limits are ``[noise] xi`` and ``[limits] u1``, ``u2`` of
``labc run``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labc.errors import ScenarioError

#: The families, in the order they run and are reported.
FAMILIES: tuple[str, ...] = ("model_error", "noise", "force_limit")
#: The family name of the reference row.
NOMINAL = "nominal"
#: The "parameter" of a row that changes every parameter (or input) of its family at once.
ALL = "all"
#: Default model-error parameters per machine kind (``d`` of the hovercraft only when d > 0).
MODEL_PARAMETERS: dict[str, tuple[str, ...]] = {"ppr": ("m3", "I3", "l"), "hovercraft": ("m", "J", "d")}
#: Default relative model errors (signed).
MODEL_ERRORS: tuple[float, ...] = (-0.2, -0.1, -0.05, 0.05, 0.1, 0.2)
#: Default noise standard deviations, m and rad on q, m/s and rad/s on q_dot (level 0 is always run).
NOISE_LEVELS: tuple[float, ...] = (1e-4, 3e-4, 1e-3, 3e-3, 1e-2)
#: Default force limits as fractions of each input's peak abs(F) in the nominal run.
FORCE_FRACTIONS: tuple[float, ...] = (1.0, 0.5, 0.25, 0.1)
#: Seed of the noise when the scenario's own [noise] gives none.
DEFAULT_SEED = 0


@dataclass(frozen=True)
class RobustnessLevels:
    """What :func:`run_robustness` varies.

    Attributes
    ----------
    model_errors : tuple of float
        Relative errors of the controller's model (0.1: the model has 1.1 times the true
        value); each above -1.
    parameters : tuple of str or None
        Parameters the model gets wrong; None: :data:`MODEL_PARAMETERS` of the machine.
    noise : tuple of float
        Noise standard deviations (SI units, on every component of q and q_dot), >= 0.
    force_fractions : tuple of float
        Force limits as fractions of the nominal peaks, > 0.
    seed : int or None
        Seed of the noise; None: the scenario's ``[noise] seed``, else :data:`DEFAULT_SEED`.
    """

    model_errors: tuple[float, ...] = MODEL_ERRORS
    parameters: tuple[str, ...] | None = None
    noise: tuple[float, ...] = NOISE_LEVELS
    force_fractions: tuple[float, ...] = FORCE_FRACTIONS
    seed: int | None = None

    def check(self) -> None:
        """Refuse levels no run can have (one-line :class:`ScenarioError` naming the option)."""
        for option, values, ok, need in (
                ("--model-errors", self.model_errors, lambda v: v > -1.0, "above -100 %"),
                ("--noise", self.noise, lambda v: v >= 0.0, ">= 0"),
                ("--force-fractions", self.force_fractions, lambda v: v > 0.0, "above 0 %")):
            bad = [v for v in values if not (np.isfinite(v) and ok(v))]
            if bad:
                raise ScenarioError(f"{option}: {bad[0]!r} is not allowed; give finite values {need}")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0):
            raise ScenarioError(f"seed: {self.seed!r}; give a non-negative integer")


@dataclass
class RobustnessRun:
    """One run of a family: what was changed, the run and its row of ``robustness.csv``."""

    family: str
    parameter: str
    level: float
    setting: str
    result: Any
    row: dict[str, Any]


@dataclass
class RobustnessResult:
    """What :func:`run_robustness` returns.

    Attributes
    ----------
    scenario : Scenario
        The nominal scenario (the robustness keys of the file dropped).
    levels : RobustnessLevels
        The levels asked for, with the parameters and seed resolved.
    columns : tuple of str
        Columns of ``robustness.csv`` (the peaks are named after the machine's inputs).
    runs : list of RobustnessRun
        The nominal run first, then the families in :data:`FAMILIES` order.
    notes : list of str
        What a reader should know (keys of the file that were dropped).
    sample_time : float
        Sample time of the noise family, seconds.
    elapsed : float
        Wall time of all runs, seconds.
    """

    scenario: Any
    levels: RobustnessLevels
    columns: tuple[str, ...]
    runs: list[RobustnessRun] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    sample_time: float = 0.0
    elapsed: float = 0.0

    def rows(self) -> list[dict[str, Any]]:
        """The rows of ``robustness.csv``, the nominal first."""
        return [r.row for r in self.runs]

    def family(self, name: str) -> list[RobustnessRun]:
        """The runs of one family (or ``"nominal"``), in run order."""
        return [r for r in self.runs if r.family == name]

    @property
    def nominal(self) -> RobustnessRun:
        """The reference run."""
        return self.runs[0]

    @property
    def interrupted(self) -> bool:
        """True when Ctrl-C stopped the runs (those made so far are kept)."""
        return any(r.result.status.value == "interrupted" for r in self.runs)


def columns_for(input_names: Sequence[str]) -> tuple[str, ...]:
    """The columns of ``robustness.csv`` for a machine with inputs ``input_names``."""
    return ("family", "parameter", "level", "setting", "status", "t_end", "converged",
            "final_abs_e1", "final_abs_e2", "final_abs_e3", "final_target_error", "iae_e1", "iae_e2", "iae_e3",
            *[f"peak_abs_{n}" for n in input_names], "peak_abs_theta")


def robustness_row(run: RobustnessRun, columns: Sequence[str]) -> dict[str, Any]:
    """The row of one run: its summary, the IAE of its errors and its peak abs(theta)."""
    from labc.analysis.compare import ended_at
    from labc.analysis.metrics import integral_metrics

    res = run.result
    s = res.summary
    row: dict[str, Any] = {"family": run.family, "parameter": run.parameter, "level": float(run.level),
                           "setting": run.setting, "status": res.status.value, "t_end": ended_at(res),
                           "converged": s.get("converged"), "final_target_error": s.get("final_target_error")}
    row.update({k: v for k, v in integral_metrics(res.signals, ("e1", "e2", "e3"), ()).items()
                if k.startswith("iae_")})
    for name in columns:
        if name.startswith(("final_abs_", "peak_abs_")) and name != "peak_abs_theta":
            row[name] = s.get(name)
    theta = np.abs(np.asarray(res.signals["theta"], dtype=float))
    row["peak_abs_theta"] = float(np.max(theta)) if len(theta) and np.all(np.isfinite(theta)) else None
    return {k: row.get(k) for k in columns}


def nominal_scenario(scenario: Any) -> tuple[Any, list[str]]:
    """The scenario without ``[plant.model_error]``, ``[noise]`` and limits on the machine's inputs.

    Returns the nominal scenario and a note for each key dropped.

    Raises
    ------
    ScenarioError
        The scenario runs the chained form, which has no machine parameters or forces.
    """
    from labc.scenario import scenario_from_dict

    plant = scenario.build_plant()
    if plant.is_chained or not getattr(plant, "parameters", None):
        raise ScenarioError(f"{scenario.source}: plant.kind: robustness needs a machine scenario ([plant] kind = "
                            "'ppr' or 'hovercraft'); the chained form has no physical parameters to mismatch nor "
                            "forces to limit (run its noise and u1/u2 limits with labc run: [noise] xi, [limits])")
    data = scenario.to_dict()
    notes = []
    if data["plant"].pop("model_error", None):
        notes.append("the scenario's [plant.model_error] is dropped: the nominal controller knows the machine")
    if data.pop("noise", None) is not None:
        notes.append("the scenario's [noise] is dropped: the nominal controller reads the exact state")
    limits = data.get("limits", {})
    dropped = [k for k in plant.input_names if k in limits]
    for k in dropped:
        del limits[k]
    if dropped:
        notes.append(f"the scenario's limits on {', '.join(dropped)} are dropped: the force-limit family sets them")
    if not limits:
        data.pop("limits", None)
    if not notes:
        return scenario, notes
    return scenario_from_dict(data, scenario.source), notes


def model_parameters(scenario: Any, parameters: Sequence[str] | None) -> tuple[str, ...]:
    """The parameters of the model-error family, checked against the machine's."""
    plant = scenario.build_plant()
    physical = [p for p in plant.parameters if p != "theta_max"]
    if parameters is None:
        default = MODEL_PARAMETERS.get(plant.kind, tuple(physical))
        # A zero parameter (the hovercraft's d = 0: it turns with a torque) stays zero in any model.
        return tuple(p for p in default if p in physical and getattr(plant, p) != 0.0)
    unknown = [p for p in parameters if p not in physical]
    if unknown or not parameters:
        raise ScenarioError(f"--parameters: {unknown[0] if unknown else 'empty'!r} is not a parameter of the "
                            f"{plant.kind} machine; use some of {', '.join(physical)}")
    zero = [p for p in parameters if getattr(plant, p) == 0.0]
    if zero:
        raise ScenarioError(f"--parameters: plant.{zero[0]} is 0, and a relative error of 0 stays 0; leave it out")
    if len(set(parameters)) != len(parameters):
        raise ScenarioError("--parameters: a parameter is given twice; name each once")
    return tuple(parameters)


def _variant(nominal: Any, change: Callable[[dict[str, Any]], None]) -> Any:
    from labc.scenario import scenario_from_dict

    data = nominal.to_dict()
    change(data)
    return scenario_from_dict(data, nominal.source)


def model_error_variant(nominal: Any, errors: dict[str, float]) -> Any:
    """The nominal scenario with ``[plant.model_error]`` = ``errors``."""
    return _variant(nominal, lambda d: d["plant"].__setitem__("model_error", dict(errors)))


def noise_variant(nominal: Any, std: float, seed: int, sample_time: float) -> Any:
    """The nominal scenario with noise of ``std`` on q and q_dot (none at 0), sampled every ``sample_time``."""

    def change(data: dict[str, Any]) -> None:
        data["simulation"]["sample_time"] = sample_time
        if std > 0:
            data["noise"] = {"q": [std] * 3, "q_dot": [std] * 3, "seed": seed}

    return _variant(nominal, change)


def force_limit_variant(nominal: Any, limits: dict[str, float]) -> Any:
    """The nominal scenario with the machine's inputs limited (newtons, or N m for a torque)."""
    return _variant(nominal, lambda d: d.setdefault("limits", {}).update(limits))


def run_robustness(scenario: Any, levels: RobustnessLevels = RobustnessLevels(),
                   progress: Callable[[int, int, str], None] | None = None, engine: str = "auto") -> RobustnessResult:
    """Run the three families over ``scenario`` (module docstring) and tabulate them.

    Parameters
    ----------
    scenario : Scenario
        A machine scenario (``[plant] kind = "ppr"`` or ``"hovercraft"``).
    levels : RobustnessLevels
        The levels of each family.
    progress : callable, optional
        Called after each run with (runs done, runs in all, what ran: status).
    engine : str
        Passed to :func:`labc.simulate`.

    Returns
    -------
    RobustnessResult
        A Ctrl-C keeps the runs done so far and ends the list.

    Raises
    ------
    ScenarioError
        A chained-form scenario, or levels or parameters no run can have; every variant
        but the force limits (which need the nominal peaks) is checked before any run.
    """
    import labc
    from labc.controllers.perturb import NOISE_SAMPLE_TIME
    from labc.simulate import sampled_at_own_time

    levels.check()
    nominal, notes = nominal_scenario(scenario)
    plant = nominal.build_plant()
    parameters = model_parameters(nominal, levels.parameters)
    seed = levels.seed if levels.seed is not None else int((scenario.noise or {}).get("seed", DEFAULT_SEED))
    # A digital law with a sample time of its own (NMPC) keeps it; the others get the noise's default.
    sample_time = sampled_at_own_time(nominal, nominal.build_controller()).simulation.sample_time or NOISE_SAMPLE_TIME
    resolved = RobustnessLevels(tuple(map(float, levels.model_errors)), parameters, tuple(map(float, levels.noise)),
                                tuple(map(float, levels.force_fractions)), seed)
    out = RobustnessResult(scenario=nominal, levels=resolved, columns=columns_for(plant.input_names), notes=notes,
                           sample_time=sample_time)

    # (family, parameter, level, setting, scenario or a function of the nominal result that makes it)
    plan: list[tuple[str, str, float, str, Any]] = [(NOMINAL, "", 0.0, "the scenario as given", nominal)]
    groups = [*[(p,) for p in parameters], parameters] if len(parameters) > 1 else [(p,) for p in parameters]
    for group in groups:
        for level in resolved.model_errors:
            errors = {p: level for p in group}
            setting = ", ".join(f"{p} = {getattr(plant, p) * (1 + level):.4g} (true {getattr(plant, p):.4g})"
                                for p in group)
            plan.append(("model_error", group[0] if len(group) == 1 else ALL, level, setting,
                         model_error_variant(nominal, errors)))
    for std in (0.0, *[s for s in resolved.noise if s > 0]):
        setting = (f"sampled every {sample_time:g} s, no noise" if std == 0 else
                   f"std {std:g} on x, y (m), theta (rad) and their rates; seed {seed}; sampled every "
                   f"{sample_time:g} s")
        plan.append(("noise", "q, q_dot", std, setting, noise_variant(nominal, std, seed, sample_time)))
    inputs = plant.input_names
    for group in [*[(n,) for n in inputs], tuple(inputs)]:
        for fraction in resolved.force_fractions:  # made once the nominal peaks are known
            plan.append(("force_limit", group[0] if len(group) == 1 else ALL, fraction, "", group))

    started = time.perf_counter()
    peaks: dict[str, float] = {}
    for index, (family, parameter, level, setting, variant) in enumerate(plan):
        if family == "force_limit":
            group = variant
            if not all(peaks.get(n, 0.0) > 0 for n in group):
                # An input the nominal run never used has no peak to take a fraction of.
                out.notes.append(f"no force limit on {', '.join(group)} at {level:.0%}: its peak in the nominal run "
                                 "is zero")
                if progress is not None:
                    progress(index + 1, len(plan), f"{family} {parameter} {level:g}: skipped")
                continue
            limits = {n: level * peaks[n] for n in group}
            variant = force_limit_variant(nominal, limits)
            setting = ", ".join(f"abs({n}) <= {b:.4g}" for n, b in limits.items())
        result = labc.simulate(variant, engine=engine)
        run = RobustnessRun(family, parameter, level, setting, result, {})
        run.row = robustness_row(run, out.columns)
        out.runs.append(run)
        if family == NOMINAL:
            peaks = {n: run.row.get(f"peak_abs_{n}") or 0.0 for n in inputs}
            if result.status.value != "completed":
                out.notes.append(f"the nominal run did not complete ({result.status.value}: {result.message}); "
                                 "the force limits are fractions of the peaks of its simulated part")
        if progress is not None:
            progress(index + 1, len(plan), " ".join(w for w in (family, parameter, f"{level:g}:") if w)
                     + f" {result.status.value}")
        if result.status.value == "interrupted":
            break
    out.elapsed = time.perf_counter() - started
    return out
