"""Scenario files: TOML in, a validated, typed :class:`Scenario` out.

Every key is documented in ``docs/scenario-format.md``. Unknown keys, wrong types and
out-of-range values raise :class:`~labc.errors.ScenarioError` with a one-line message that
names the file, the key and the fix. Expressions are parsed by the whitelist parser of
:mod:`labc.references.expression`, never evaluated as Python.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from labc import limits
from labc.controllers import CONTROLLER_OPTIONS, CONTROLLERS, GAIN_NAMES, PAPER_LAW, SACRIFICED_RULES, Controller, Gains, LawOptions
from labc.errors import ScenarioError
from labc.plants import PLANTS, ChainedForm, PlanarMachine, Plant
from labc.references import ExpressionError, References, to_reference
from labc.references.planner import RestToRestPlan
from labc.shipped import shipped_scenarios
from labc.outcome import DIVERGENCE_BOUND

#: Tasks a scenario can give.
TASKS = ("tracking", "positioning")
#: Values of ``controller`` kept from the first file format: the task, with the LABC controller.
LEGACY_CONTROLLERS = ("tracking", "positioning")
METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
DERIVATIVE_MODES = ("exact", "backward")
SINGULARITY_ACTIONS = ("stop", "continue")

TOP_KEYS = (
    "name", "description", "task", "controller", "plant", "duration", "initial", "gains", "reference", "plan", "law",
    "limits", "simulation", "study", "controllers", "noise",
)  # fmt: skip
#: Default bound on the computing time of one continuous run, seconds (``simulation.wall_time``).
DEFAULT_WALL_TIME = 900.0
#: Points of the check of the references on the horizon (finite, xi2_ref defined).
REFERENCE_CHECK_POINTS = 20001
PLAN_KEYS = ("horizon", "excursion", "epsilon")
LAW_KEYS = ("sacrificed", "epsilon")
LIMIT_KEYS = ("u1", "u2")
STUDY_KEYS = ("xi_low", "xi_high", "xi_dot_low", "xi_dot_high", "variants", "damped_epsilon", "plan_horizon",
              "step", "tolerance", "accuracy", "halve_steps")
INITIAL_KEYS = ("xi", "xi_dot", "q", "q_dot")
#: ``[noise]``: standard deviations of the measurement noise (machine: q, q_dot; chained form: xi, xi_dot), seed.
NOISE_KEYS = ("q", "q_dot", "xi", "xi_dot", "seed")
REFERENCE_KEYS = ("xi1", "xi2", "xi3", "xi3_initial", "p_x", "p_y")
#: Reference keys of a machine's point P (``PlanarMachine.point_outputs``): xi1 = p_x - lam, xi3 = p_y.
POINT_KEYS = ("p_x", "p_y")
SIMULATION_KEYS = (
    "method",
    "rtol",
    "atol",
    "max_step",
    "output_step",
    "sample_time",
    "derivatives",
    "on_singularity",
    "max_xi2_ez",
    "divergence_bound",
    "wall_time",
    "max_rows",
)


@dataclass(frozen=True)
class SimulationSettings:
    """How to simulate: integrator, tolerances, output grid, digital controller, singularity.

    Attributes
    ----------
    method : str
        ``scipy.integrate.solve_ivp`` method for the continuous simulator.
    rtol, atol : float
        Integrator tolerances.
    max_step : float or None
        Largest integrator step, seconds (None: unlimited).
    output_step : float or None
        Spacing of the output grid, seconds (None: 0.01 s continuous, one row per sample
        when sampled).
    sample_time : float or None
        None: the continuous controller. A number T0 > 0: the sampled (digital)
        controller, controls computed every T0 and held.
    derivatives : str
        ``"exact"`` or ``"backward"`` (differences of past xi2_ez samples; sampled only).
    on_singularity : str
        ``"stop"`` (default) or ``"continue"`` (sampled only: run through D crossings).
    max_xi2_ez : float
        ``|xi2_ez| = |N/D|`` past this tells the continuous simulator that a pole is near;
        next to a zero of D the run stops there as singular, elsewhere it goes on (noted).
    divergence_bound : float
        States and inputs past this magnitude end a run as ``diverged``.
    wall_time : float or None
        The continuous simulator gives up (status ``failed``) after this many seconds of
        computing (default :data:`DEFAULT_WALL_TIME`, 900 s).
    max_rows : int or None
        Most rows (continuous) or samples (sampled) a run may hold; None:
        :data:`labc.limits.DEFAULT_MAX_ROWS`. Checked by :meth:`Scenario.check_run_size`.
    """

    method: str = "DOP853"
    rtol: float = 1e-10
    atol: float = 1e-12
    max_step: float | None = None
    output_step: float | None = None
    sample_time: float | None = None
    derivatives: str = "exact"
    on_singularity: str = "stop"
    max_xi2_ez: float = 1e4
    divergence_bound: float = DIVERGENCE_BOUND
    wall_time: float | None = None
    max_rows: int | None = None

    @property
    def sampled(self) -> bool:
        """True when the digital (sample-and-hold) controller is simulated."""
        return self.sample_time is not None


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: task, plant, controller, initial state, gains, references, settings.

    Build one with :func:`load_scenario` (from TOML) or :func:`scenario_from_dict`.
    Reference entries are kept as given (expression strings or numbers); the
    :meth:`references` method turns them into :class:`~labc.references.Reference` objects.
    """

    name: str
    task: str
    duration: float
    xi0: tuple[float, float, float]
    xi_dot0: tuple[float, float, float]
    gains: Gains | None
    reference: dict[str, Any] = field(default_factory=dict)
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    description: str = ""
    source: str = "<dict>"
    plan: dict[str, float] | None = None
    law: LawOptions = PAPER_LAW
    law_given: dict[str, Any] = field(default_factory=dict)
    study: dict[str, Any] | None = None
    controller: str = "labc"
    plant: dict[str, Any] = field(default_factory=lambda: {"kind": "chained"})
    controllers: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: The initial state as written in the plant's own coordinates (``[initial] q``, ``q_dot``), if it was.
    initial_physical: dict[str, list[float]] | None = None
    #: Actuator limits in the plant's units (``[limits] F1 = 20.0``), applied after the map to the plant's inputs.
    plant_limits: dict[str, float] = field(default_factory=dict)
    #: ``[noise]``: the standard deviations as written and the seed (None: exact measurements).
    noise: dict[str, Any] | None = None

    def controller_options(self, name: str) -> dict[str, Any]:
        """The ``[controllers.NAME]`` table as written (empty when absent); the controller's factory validates it."""
        return dict(self.controllers.get(name, {}))

    @property
    def initial_state(self) -> tuple[float, ...]:
        """The chained state at t = 0: (xi1, xi2, xi3, xi1', xi2', xi3')."""
        return (*self.xi0, *self.xi_dot0)

    def references(self) -> References:
        """The references of the task (:class:`~labc.references.References`).

        Positioning: all three are zero, or with a ``[plan]``, the planned rest-to-rest
        references. Tracking with ``xi1`` and ``xi2`` given: ``xi3_ref`` is the admissible
        reference (xi3_ref'' = xi2_ref xi1_ref''). Tracking with ``xi1`` and ``xi3``:
        ``xi2`` is None and xi2_ref = xi3_ref'' / xi1_ref'' is derived for display and e2.
        Built once per scenario (parsing and symbolic differentiation are not repeated);
        ``xi1, xi2, xi3 = scenario.references()`` unpacks them.
        """
        return self._references

    @functools.cached_property
    def _references(self) -> References:
        return _build_references(self)

    def build_plant(self) -> Plant:
        """The plant of ``[plant]`` (default: the chained form)."""
        params = {k: v for k, v in self.plant.items() if k not in ("kind", "model_error")}
        return PLANTS[self.plant.get("kind", "chained")](**params)

    def build_model(self) -> Plant | None:
        """The machine the controller believes in: ``[plant]`` with ``[plant.model_error]`` applied (None: exact).

        A model error of 0.1 on ``m3`` is a controller whose model has 1.1 times the true m3.
        """
        errors = self.plant.get("model_error")
        if not errors:
            return None
        params = {k: v for k, v in self.plant.items() if k not in ("kind", "model_error")}
        true = self.build_plant()
        for name, fraction in errors.items():
            params[name] = getattr(true, name) * (1.0 + fraction)
        return PLANTS[self.plant["kind"]](**params)

    def noise_std(self) -> tuple[float, ...] | None:
        """The ``[noise]`` standard deviations on the plant's six states, in their order (None: no noise)."""
        if self.noise is None:
            return None
        keys = ("xi", "xi_dot") if "xi" in self.noise or "xi_dot" in self.noise else ("q", "q_dot")
        return tuple(float(v) for k in keys for v in self.noise.get(k, [0.0, 0.0, 0.0]))

    def build_controller(self) -> Controller:
        """The controller named by ``controller``, built from this scenario's tables (with ``[limits]``)."""
        return CONTROLLERS[self.controller](self)

    def with_simulation(self, **changes: Any) -> "Scenario":
        """Return a copy with some simulation settings changed (validated).

        Only ``[simulation]`` is validated again: the rest of the scenario is unchanged and
        keeps its parsed references and plan (parsing and differentiating them again cost
        more than a compiled run). The references are checked again only when the
        divergence bound, the one setting their check reads, changed.
        """
        table = {**dataclasses.asdict(self.simulation), **changes}
        table = {k: v for k, v in table.items() if v is not None}
        # Errors in the changed keys come from the caller (a command-line option), not the file.
        source = f"{self.source} (an option overrides [simulation])"
        simulation = _validate_simulation(source, table)
        _check_run_length(source, self.duration, simulation, self.study)
        changed = dataclasses.replace(self, simulation=simulation, source=source)
        for cached in ("_references", "_plan"):  # functools.cached_property keeps them in __dict__
            if cached in self.__dict__:
                changed.__dict__[cached] = self.__dict__[cached]
        changed.references()
        if simulation.divergence_bound != self.simulation.divergence_bound:
            check_references(changed)
        return changed

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario as plain data (every default filled in)."""
        # None means "not set"; TOML has no null, so unset keys are left out.
        sim = {k: v for k, v in dataclasses.asdict(self.simulation).items() if v is not None}
        data: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "task": self.task,
            "controller": self.controller,
            "plant": {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.plant.items()},
            "duration": self.duration,
            "initial": (dict(self.initial_physical) if self.initial_physical is not None else
                        {"xi": list(self.xi0), "xi_dot": list(self.xi_dot0)}),
            "simulation": sim,
        }
        if self.gains is not None:
            data["gains"] = self.gains.as_dict()
        if self.task == "tracking":
            data["reference"] = dict(self.reference)
        if self.plan is not None:
            data["plan"] = dict(self.plan)
        if self.law_given:
            data["law"] = dict(self.law_given)
        input_limits = {k: v for k, v in (("u1", self.law.u1_max), ("u2", self.law.u2_max)) if v is not None}
        input_limits.update(self.plant_limits)
        if input_limits:
            data["limits"] = input_limits
        if self.noise is not None:
            data["noise"] = {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in self.noise.items()}
        if self.study is not None:
            data["study"] = dict(self.study)
        if self.controllers:
            data["controllers"] = {k: dict(v) for k, v in self.controllers.items()}
        return data

    def check_run_size(self) -> None:
        """Refuse, before anything is allocated, a run that would hold more rows than ``simulation.max_rows``.

        Rows are duration / output_step for the continuous engine, duration / sample_time
        samples for the sampled one (see ``docs/limits.md``).

        Raises
        ------
        ScenarioError
            Naming the key, the number of rows, the memory they would take and how to
            raise ``simulation.max_rows``.
        """
        sim = self.simulation
        limits.check_rows(self.source, self.duration, sim.sample_time, sim.output_step, sim.max_rows)

    def rest_to_rest_plan(self) -> RestToRestPlan | None:
        """The planned references of a ``[plan]`` positioning scenario (None otherwise)."""
        return self._plan

    @functools.cached_property
    def _plan(self) -> RestToRestPlan | None:
        if self.plan is None:
            return None
        # The references are those of the chained outputs: the chained form's flatness maps plan them.
        return ChainedForm.plan_rest_to_rest(self.xi0, self.xi_dot0, self.plan["horizon"], self.plan.get("excursion"))


def _fail(source: str, key: str, problem: str, fix: str) -> ScenarioError:
    return ScenarioError(f"{source}: {key}: {problem}; {fix}")


def _number(source: str, key: str, value: Any, *, positive: bool = False, ranged: bool = True) -> float:
    """A finite number within the documented range of its key (:func:`labc.limits.check_number`)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(source, key, f"expected a number, got {type(value).__name__} {limits.shown(value)}",
                    "write a number such as 1.0")
    try:
        value = float(value)
    except OverflowError:  # an integer of hundreds of digits
        raise _fail(source, key, f"the integer {limits.shown(value)} is too large for a float",
                    "write a number such as 1.0") from None
    if not math.isfinite(value):
        raise _fail(source, key, f"{value} is not finite", "write a finite number")
    if positive and value <= 0:
        raise _fail(source, key, f"{value} must be > 0", "write a positive number")
    if ranged:
        limits.check_number(source, key, value)
    return value


def _triple(source: str, key: str, value: Any) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise _fail(source, key, f"expected a list of 3 numbers, got {limits.shown(value)}",
                    "write e.g. [1.0, 0.0, 0.001]")
    return tuple(_number(source, f"{key}[{i}]", v) for i, v in enumerate(value))  # type: ignore[return-value]


def _choice(source: str, key: str, value: Any, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise _fail(source, key, f"{limits.shown(value)} is not allowed",
                    _did_you_mean(value, allowed) + "use one of " + ", ".join(repr(a) for a in allowed))
    return value


def _table(source: str, key: str, value: Any, allowed: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise _fail(source, key, f"expected a table, got {type(value).__name__}", f"write a [{key}] table")
    for k in value:
        if k not in allowed:
            name = limits.shown(k)[1:-1]
            raise _fail(source, f"{key}.{name}" if key else name, "unknown key",
                        _did_you_mean(k, allowed) + "allowed keys: " + ", ".join(allowed))
    return value


def _did_you_mean(word: Any, choices: tuple[str, ...] | list[str]) -> str:
    """'did you mean 'k10'? ' for a near miss (a typo), else nothing."""
    import difflib

    if not isinstance(word, str) or len(word) > 100:
        return ""
    def plain(text: str) -> str:  # letters that look like digits (k1O for k10), and case
        return text.lower().translate(str.maketrans({"o": "0", "l": "1", "i": "1"}))

    same = [c for c in choices if plain(c) == plain(word)]
    close = same or difflib.get_close_matches(word, list(choices), n=1, cutoff=0.75)
    return f"did you mean {close[0]!r}? " if close else ""


def scenario_from_dict(data: dict[str, Any], source: str = "<dict>") -> Scenario:
    """Validate plain data (as read from TOML) and return a :class:`Scenario`.

    Parameters
    ----------
    data : dict
        The scenario tables and keys (see ``docs/scenario-format.md``).
    source : str
        Name used in error messages (usually the file name).

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        With a one-line message naming the key and the fix.
    """
    if not isinstance(data, dict):
        from labc.errors import LabcTypeError

        raise LabcTypeError(f"scenario_from_dict: expected a dict of tables and keys, got {type(data).__name__}")
    _table(source, "", data, TOP_KEYS)
    task, controller = _task_and_controller(source, data)
    required = ("duration", "initial") + (("gains",) if controller == "labc" else ())
    for key in required:
        if key not in data:
            raise _fail(source, key, "missing", f"add the key '{key}' (see docs/scenario-format.md)")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise _fail(source, "name", f"expected a string, got {limits.shown(name)}", 'write name = "my-run"')
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _fail(source, "description", f"expected a string, got {limits.shown(description)}",
                    "write a quoted text")
    duration = _number(source, "duration", data["duration"], positive=True)
    plant = _validate_plant(source, data.get("plant", {"kind": "chained"}))

    xi0, xi_dot0, initial_physical = _validate_initial(source, data["initial"], plant)

    gains = _validate_gains(source, data.get("gains")) if "gains" in data or controller == "labc" else None
    reference = _validate_reference(source, task, data.get("reference"), plant)
    simulation = _validate_simulation(source, data.get("simulation", {}))
    _check_run_length(source, duration, simulation, data.get("study"))
    plan = _validate_plan(source, task, data.get("plan"), duration)
    law_given = dict(_table(source, "law", data.get("law", {}), LAW_KEYS))
    plant_inputs = tuple(n for n in _built_plant(source, plant).input_names if n not in LIMIT_KEYS)
    input_limits = dict(_table(source, "limits", data.get("limits", {}), LIMIT_KEYS + plant_inputs))
    plant_limits = {k: _number(source, f"limits.{k}", input_limits.pop(k), positive=True)
                    for k in plant_inputs if k in input_limits}
    noise = _validate_noise(source, data.get("noise"), plant)
    scenario = Scenario(
        name=name,
        task=task,
        duration=duration,
        xi0=xi0,
        xi_dot0=xi_dot0,
        gains=gains,
        reference=reference,
        simulation=simulation,
        description=description,
        source=source,
        plan=plan,
        controller=controller,
        plant=plant,
        initial_physical=initial_physical,
        plant_limits=plant_limits,
        noise=noise,
    )
    law = _validate_law(source, scenario, law_given, input_limits)
    study = data.get("study")
    if study is not None:
        study = dict(_table(source, "study", study, STUDY_KEYS))
    controllers = _validate_controller_tables(source, data.get("controllers", {}))
    scenario = dataclasses.replace(scenario, law=law, law_given=law_given, study=study, controllers=controllers)
    scenario.references()  # parse every expression now, so errors surface at load time
    check_references(scenario)
    return scenario


def _task_and_controller(source: str, data: dict[str, Any]) -> tuple[str, str]:
    """The task and the controller name; ``controller = "tracking"`` (first format) means the task with LABC."""
    raw = data.get("controller", "labc")
    if raw in LEGACY_CONTROLLERS:
        task = data.get("task", raw)
        if task != raw:
            raise _fail(source, "task", f"{limits.shown(task)} contradicts controller = {raw!r}",
                        f"write task = {raw!r} and controller = 'labc' (or delete task)")
        return raw, "labc"
    if raw not in CONTROLLERS:
        names = ", ".join(repr(c) for c in CONTROLLERS)
        raise _fail(source, "controller", f"{raw!r} is not a registered controller",
                    f"use one of {names} (a controller of your own is registered from Python with "
                    "labc.register_controller; the command line cannot load your code)")
    controller = raw
    if "task" not in data:
        raise _fail(source, "task", "missing", "add task = 'tracking' or task = 'positioning'")
    return _choice(source, "task", data["task"], TASKS), controller


def _validate_controller_tables(source: str, table: Any) -> dict[str, dict[str, Any]]:
    """``[controllers.NAME]`` tables: NAME must be a registered controller, values numbers or strings."""
    if not isinstance(table, dict):
        raise _fail(source, "controllers", f"expected a table, got {type(table).__name__}",
                    "write [controllers.NAME] tables, e.g. [controllers.cascade]")
    out: dict[str, dict[str, Any]] = {}
    for name, options in table.items():
        if name not in CONTROLLERS:
            shown = limits.shown(name)[1:-1] if isinstance(name, str) else limits.shown(name)
            raise _fail(source, f"controllers.{shown}", "not a registered controller",
                        _did_you_mean(name, tuple(CONTROLLERS)) + "use one of " + ", ".join(map(repr, CONTROLLERS)))
        if not isinstance(options, dict):
            raise _fail(source, f"controllers.{name}", f"expected a table, got {type(options).__name__}",
                        f"write a [controllers.{name}] table of keys and values")
        out[name] = dict(options)
        if name in CONTROLLER_OPTIONS:  # keys and values now, even for a controller this scenario does not run
            from labc.controllers.options import read_options

            read_options(_TableSource(source, out), name, CONTROLLER_OPTIONS[name])
    return out


@dataclass(frozen=True)
class _TableSource:
    """What :func:`labc.controllers.options.read_options` reads of a scenario, before the scenario exists."""

    source: str
    tables: dict[str, dict[str, Any]]

    def controller_options(self, name: str) -> dict[str, Any]:
        return dict(self.tables.get(name, {}))


def _validate_plant(source: str, table: Any) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise _fail(source, "plant", f"expected a table, got {type(table).__name__}", "write a [plant] table")
    kind = _choice(source, "plant.kind", table.get("kind", "chained"), tuple(PLANTS))
    cls = PLANTS[kind]
    physical = [p for p in cls.parameters if p != "theta_max"]  # what a controller's model can get wrong
    _table(source, "plant", table, ("kind",) + tuple(cls.parameters) + (("model_error",) if physical else ()))
    out: dict[str, Any] = {"kind": kind}
    for key in cls.parameters:
        if key in table:
            out[key] = _number(source, f"plant.{key}", table[key])
    _built_plant(source, out)  # the constructor's own checks (a positive mass, ...) now, with the file's name
    if "model_error" in table:
        errors = _table(source, "plant.model_error", table["model_error"], tuple(physical))
        out["model_error"] = {}
        for key, value in errors.items():
            fraction = _number(source, f"plant.model_error.{key}", value)
            if not fraction > -1.0:
                raise _fail(source, f"plant.model_error.{key}", f"{fraction:g} would make the model's {key} <= 0",
                            "give a relative error above -1 (0.1: the controller's model has 1.1 times the true value)")
            out["model_error"][key] = fraction
        model = {**{k: v for k, v in out.items() if k != "model_error"}}
        true = _built_plant(source, model)
        for key, fraction in out["model_error"].items():
            model[key] = getattr(true, key) * (1.0 + fraction)
        _built_plant(source, model)
    return out


def _validate_noise(source: str, table: Any, plant_table: dict[str, Any]) -> dict[str, Any] | None:
    """``[noise]``: standard deviations of the measurements the controller reads, in the plant's coordinates."""
    if table is None:
        return None
    table = _table(source, "noise", table, NOISE_KEYS)
    chained = _built_plant(source, plant_table).is_chained
    allowed, other = (("xi", "xi_dot"), ("q", "q_dot")) if chained else (("q", "q_dot"), ("xi", "xi_dot"))
    wrong = [k for k in other if k in table]
    if wrong:
        raise _fail(source, f"noise.{wrong[0]}", f"plant {plant_table['kind']!r} is measured in "
                    f"{' and '.join(allowed)}", f"write noise.{allowed[0]} = [...] and noise.{allowed[1]} = [...]")
    out: dict[str, Any] = {}
    for key in allowed:
        if key in table:
            out[key] = list(_triple(source, f"noise.{key}", table[key]))
            if any(v < 0 for v in out[key]):
                raise _fail(source, f"noise.{key}", "a standard deviation is negative", "give values >= 0")
    if not out:
        raise _fail(source, "noise", "gives no standard deviation",
                    f"add noise.{allowed[0]} = [...] (and noise.{allowed[1]}), or delete [noise]")
    seed = table.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _fail(source, "noise.seed", f"expected a non-negative integer, got {limits.shown(seed)}",
                    "write e.g. seed = 1")
    out["seed"] = seed
    return out


def _built_plant(source: str, table: dict[str, Any]) -> Plant:
    """The plant of a validated ``[plant]`` table; its constructor's ValueError becomes a ScenarioError."""
    try:
        return PLANTS[table["kind"]](**{k: v for k, v in table.items() if k not in ("kind", "model_error")})
    except ValueError as exc:
        text = str(exc)
        key, _, problem = text.partition(": ")
        if not key.startswith("plant."):
            key, problem = "plant", text
        raise _fail(source, key, problem, "see docs/machines.md for each machine's parameters") from None


def _validate_initial(source: str, table: Any, plant_table: dict[str, Any]
                      ) -> tuple[tuple[float, float, float], tuple[float, float, float], dict[str, list[float]] | None]:
    """The chained initial state, from ``xi``/``xi_dot`` or (a machine) its own ``q``/``q_dot``.

    Returns the chained position and rate and, when the state was given in the plant's
    coordinates, those as written (``to_dict`` writes them back).
    """
    initial = _table(source, "initial", table, INITIAL_KEYS)
    plant = _built_plant(source, plant_table)
    kind = plant_table["kind"]
    physical = "q" in initial or "q_dot" in initial
    if physical and plant.is_chained:
        raise _fail(source, "initial.q", f"plant {kind!r} has the chained coordinates as its state",
                    "write xi = [xi1, xi2, xi3] and xi_dot = [...] instead")
    if physical and ("xi" in initial or "xi_dot" in initial):
        raise _fail(source, "initial", "gives both q (the machine's coordinates) and xi (chained ones)",
                    "keep one of them")
    if not physical:
        if "xi" not in initial:
            raise _fail(source, "initial.xi", "missing", "add xi = [xi1, xi2, xi3] at t = 0"
                        + ("" if plant.is_chained else " (or the machine's q = [...] and q_dot = [...])"))
        xi0 = _triple(source, "initial.xi", initial["xi"])
        xi_dot0 = _triple(source, "initial.xi_dot", initial.get("xi_dot", [0.0, 0.0, 0.0]))
        if not plant.is_chained:
            _check_region(source, "initial.xi", plant, plant.from_chained(np.array([*xi0, *xi_dot0])))
        return xi0, xi_dot0, None
    half = plant.n_states // 2
    names = plant.state_names
    if "q" not in initial:
        raise _fail(source, "initial.q", "missing", f"add q = [{', '.join(names[:half])}] at t = 0")
    q = _vector(source, "initial.q", initial["q"], names[:half])
    q_dot = _vector(source, "initial.q_dot", initial.get("q_dot", [0.0] * half), names[half:])
    x0 = np.array([*q, *q_dot])
    _check_region(source, "initial.q", plant, x0)
    xi = plant.to_chained(x0)
    if not np.all(np.isfinite(xi)):
        raise _fail(source, "initial.q", "maps to a non-finite chained state", "check the angle and rates")
    xi_t = tuple(float(v) for v in xi)
    return xi_t[:3], xi_t[3:], {"q": list(q), "q_dot": list(q_dot)}  # type: ignore[return-value]


def _vector(source: str, key: str, value: Any, names: tuple[str, ...]) -> tuple[float, ...]:
    """A list of one number per name (a machine's coordinates or rates)."""
    if not isinstance(value, list) or len(value) != len(names):
        raise _fail(source, key, f"expected a list of {len(names)} numbers, got {limits.shown(value)}",
                    f"write [{', '.join(names)}]")
    return tuple(_number(source, f"{key}[{i}]", v) for i, v in enumerate(value))


def _check_region(source: str, key: str, plant: Plant, x0: np.ndarray) -> None:
    """An initial state where the plant's map to the chained form does not hold is bad input."""
    margin = plant.validity_margin(x0)
    if margin is not None and not float(np.min(margin)) > 0:
        state = ", ".join(f"{n} = {v:.6g}" for n, v in zip(plant.state_names, x0))
        raise _fail(source, key, f"the machine starts at {state}, outside the region where its map to the chained "
                    f"form holds ({plant.validity})", "start within it, or raise plant.theta_max (below pi/2)")


def _validate_gains(source: str, table: Any) -> Gains:
    gains_table = _table(source, "gains", table, GAIN_NAMES)
    values = {}
    for gname in GAIN_NAMES:
        if gname not in gains_table:
            raise _fail(source, f"gains.{gname}", "missing", f"add {gname} = <positive number>")
        values[gname] = _number(source, f"gains.{gname}", gains_table[gname], ranged=False)
        if values[gname] <= 0:
            raise _fail(
                source,
                f"gains.{gname}",
                f"{values[gname]} must be > 0",
                "error equation s^2 + k_i1 s + k_i0 is stable only with positive gains",
            )
        limits.check_number(source, f"gains.{gname}", values[gname])
    return Gains(**values)


def _validate_plan(source: str, task: str, table: Any, duration: float) -> dict[str, float] | None:
    if table is None:
        return None
    table = _table(source, "plan", table, PLAN_KEYS)
    if task != "positioning":
        raise _fail(source, "plan", "only used with task = 'positioning'",
                    "delete [plan], or use task = 'positioning'")
    if "horizon" not in table:
        raise _fail(source, "plan.horizon", "missing", "add horizon = T, the arrival time in seconds")
    plan = {"horizon": _number(source, "plan.horizon", table["horizon"], positive=True)}
    if plan["horizon"] > duration:
        raise _fail(source, "plan.horizon", f"{plan['horizon']} is beyond duration = {duration}",
                    "use a horizon shorter than the duration")
    if "excursion" in table:
        plan["excursion"] = _number(source, "plan.excursion", table["excursion"])
    if "epsilon" in table:
        plan["epsilon"] = _number(source, "plan.epsilon", table["epsilon"], positive=True)
    return plan


def _validate_law(source: str, scenario: Scenario, law: dict[str, Any], input_limits: dict[str, Any]) -> LawOptions:
    default = "planned" if scenario.plan is not None else "ratio"
    rule = _choice(source, "law.sacrificed", law.get("sacrificed", default), SACRIFICED_RULES)
    epsilon = 0.0
    if "epsilon" in law:
        epsilon = _number(source, "law.epsilon", law["epsilon"], positive=True)
        if rule == "ratio":
            raise _fail(source, "law.epsilon", "the paper's ratio N/D has no epsilon",
                        "delete law.epsilon, or set law.sacrificed = 'damped' or 'planned'")
    if rule == "planned":
        if scenario.plan is None and not (scenario.task == "tracking" and "xi2" in scenario.reference
                                          and "xi3" not in scenario.reference):
            raise _fail(source, "law.sacrificed", "'planned' needs an admissible xi2 reference",
                        "add a [plan] (positioning), or give reference.xi2 without xi3 (tracking)")
        if epsilon == 0.0:
            if scenario.plan is None:
                raise _fail(source, "law.epsilon", "missing for sacrificed = 'planned'", "add law.epsilon = 1e-3")
            epsilon = scenario.plan.get("epsilon") or float(scenario.rest_to_rest_plan().epsilon)
    if rule == "damped" and epsilon == 0.0:
        raise _fail(source, "law.epsilon", "missing for sacrificed = 'damped'", "add law.epsilon = 1e-3")
    u_max = {k: _number(source, f"limits.{k}", v, positive=True) for k, v in input_limits.items()}
    return LawOptions(sacrificed=rule, epsilon=epsilon, u1_max=u_max.get("u1"), u2_max=u_max.get("u2"))


def _validate_reference(source: str, task: str, table: Any, plant_table: dict[str, Any]) -> dict[str, Any]:
    if task == "positioning":
        if table:
            raise _fail(
                source, "reference", "not used with task = 'positioning' (the reference is zero)",
                "delete the [reference] table or use task = 'tracking'",
            )
        return {}
    if table is None:
        raise _fail(source, "reference", "missing", "tracking needs a [reference] table with xi1 and xi2 or xi3")
    table = _table(source, "reference", table, REFERENCE_KEYS)
    out: dict[str, Any] = {}
    for key in ("xi1", "xi2", "xi3", *POINT_KEYS):
        if key in table:
            value = table[key]
            if isinstance(value, bool) or not isinstance(value, (int, float, str)):
                raise _fail(source, f"reference.{key}",
                            f"expected an expression in t or a number, got {limits.shown(value)}",
                            'write e.g. "0.5*t**2"')
            if isinstance(value, (int, float)):
                value = _number(source, f"reference.{key}", value)
            out[key] = value
    point = [k for k in POINT_KEYS if k in out]
    if point:
        if not isinstance(_built_plant(source, plant_table), PlanarMachine):
            raise _fail(source, f"reference.{point[0]}", f"plant {plant_table['kind']!r} has no point P to steer",
                        "give xi1 and xi3 (or xi2), or use a machine: [plant] kind = 'ppr' or 'hovercraft'")
        chained = [k for k in ("xi1", "xi2", "xi3") if k in out]
        if chained:
            raise _fail(source, f"reference.{chained[0]}", "mixed with the point's path p_x, p_y",
                        "give either p_x and p_y (the path of the machine's point P) or xi1 and xi3")
        missing = [k for k in POINT_KEYS if k not in out]
        if missing:
            raise _fail(source, f"reference.{missing[0]}", "missing", "give both p_x and p_y, in metres")
        if "xi3_initial" in table:
            raise _fail(source, "reference.xi3_initial", "only used when xi3 is built from xi1 and xi2",
                        "delete it")
        return out
    if "xi1" not in out:
        raise _fail(source, "reference.xi1", "missing", 'add xi1 = "<expression in t>"')
    if "xi2" not in out and "xi3" not in out:
        raise _fail(source, "reference", "needs xi2 or xi3 besides xi1",
                    "give xi3 (xi2_ref is then xi3''/xi1'') or xi2 (xi3 is then built admissible)")
    if "xi3_initial" in table:
        if "xi3" in out or "xi2" not in out:
            raise _fail(source, "reference.xi3_initial", "only used when xi3 is built from xi1 and xi2",
                        "delete it, or give xi2 instead of xi3")
        value = table["xi3_initial"]
        if not isinstance(value, list) or len(value) != 2:
            raise _fail(source, "reference.xi3_initial",
                        f"expected [xi3_ref(0), xi3_ref'(0)], got {limits.shown(value)}",
                        "write e.g. [0.0, 0.0]")
        out["xi3_initial"] = [_number(source, f"reference.xi3_initial[{i}]", v) for i, v in enumerate(value)]
    return out


def _check_run_length(source: str, duration: float, sim: SimulationSettings, study: Any) -> None:
    """Steps and samples that the duration and the step keys imply (``docs/limits.md``)."""
    if sim.sample_time is not None and sim.sample_time > duration:
        raise _fail(source, "simulation.sample_time",
                    f"{sim.sample_time:g} s is longer than the duration ({duration:g} s): the run would have one "
                    "sample",
                    "use a sample time shorter than the duration")
    if sim.max_step is not None:
        limits.check_run_length(source, "simulation.max_step", duration, sim.max_step, limits.MAX_INTEGRATOR_STEPS,
                                "MAX_INTEGRATOR_STEPS", "integrator steps")
    study = study if isinstance(study, dict) else {}
    step = study.get("step")
    if isinstance(step, (int, float)) and not isinstance(step, bool):
        step = _number(source, "study.step", step, positive=True)
        limits.check_run_length(source, "study.step", duration, step, limits.MAX_STUDY_STEPS, "MAX_STUDY_STEPS",
                                "RK4 steps")
    horizon = study.get("plan_horizon")  # the rest of [study] is checked by labc study
    if isinstance(horizon, (int, float)) and not isinstance(horizon, bool):
        _number(source, "study.plan_horizon", horizon, positive=True)


def _validate_simulation(source: str, table: Any) -> SimulationSettings:
    table = _table(source, "simulation", table, SIMULATION_KEYS)
    kw: dict[str, Any] = {}
    if "method" in table:
        kw["method"] = _choice(source, "simulation.method", table["method"], METHODS)
    for key in ("rtol", "atol", "max_step", "output_step", "sample_time", "max_xi2_ez", "divergence_bound",
                "wall_time"):
        if key in table:
            kw[key] = _number(source, f"simulation.{key}", table[key], positive=True)
    if "max_rows" in table:
        rows = _number(source, "simulation.max_rows", table["max_rows"], positive=True)
        if not rows.is_integer():
            raise _fail(source, "simulation.max_rows", f"{rows:g} is not a whole number", "write e.g. 2000000")
        kw["max_rows"] = int(rows)
    if "derivatives" in table:
        kw["derivatives"] = _choice(source, "simulation.derivatives", table["derivatives"], DERIVATIVE_MODES)
    if "on_singularity" in table:
        kw["on_singularity"] = _choice(source, "simulation.on_singularity", table["on_singularity"],
                                       SINGULARITY_ACTIONS)
    settings = SimulationSettings(**kw)
    if not settings.sampled:
        if settings.derivatives == "backward":
            raise _fail(source, "simulation.derivatives", "'backward' needs a digital controller",
                        "add simulation.sample_time = T0, or use 'exact'")
        if settings.on_singularity == "continue":
            raise _fail(source, "simulation.on_singularity",
                        "'continue' needs the sampled controller (the continuous closed loop blows up at a crossing)",
                        "add simulation.sample_time = T0, or use 'stop'")
    return settings


def _build_references(scenario: Scenario) -> References:
    if scenario.plan is not None:
        try:
            plan = scenario.rest_to_rest_plan()
        except ValueError as exc:
            raise _fail(scenario.source, "plan", str(exc), "change plan.excursion or plan.horizon") from None
        return References(xi1=plan.xi1, xi2=plan.xi2, xi3=plan.xi3, admissible=True, starts_on_state=True)
    if scenario.task == "positioning":
        return References.zero()
    ref = scenario.reference

    def parsed(key: str):
        try:
            return to_reference(ref[key])
        except ExpressionError as exc:
            raise _fail(scenario.source, f"reference.{key}", str(exc), "fix the expression") from None

    # One worker process does the symbolic work of every expression (labc.limits).
    with limits.worker_session():
        if "p_x" in ref:  # the path of a machine's point P: its chained outputs by the machine's own map
            xi1, xi3 = scenario.build_plant().chained_outputs(parsed("p_x"), parsed("p_y"))
            return References(xi1=xi1, xi2=None, xi3=xi3)
        xi1 = parsed("xi1")
        xi2 = parsed("xi2") if "xi2" in ref else None
        if "xi3" in ref:
            return References(xi1=xi1, xi2=xi2, xi3=parsed("xi3"))
        # xi1 and xi2 must be finite before SymPy integrates xi2*xi1'' (a clearer message).
        t = np.linspace(0.0, scenario.duration, REFERENCE_CHECK_POINTS)
        _check_finite(scenario, "reference.xi1", xi1, 4, t)
        _check_finite(scenario, "reference.xi2", xi2, 2, t)
        c0, c1 = ref.get("xi3_initial", [0.0, 0.0])
        try:
            xi3 = ChainedForm.admissible_xi3(xi1, xi2, c0, c1)
        except ExpressionError as exc:
            message = str(exc).replace("[reference] xi3", "reference.xi3")
            raise ScenarioError(f"{scenario.source}: reference (xi3 built from xi1 and xi2): {message}") from None
    return References(xi1=xi1, xi2=xi2, xi3=xi3, admissible=True)


def _check_finite(scenario: Scenario, key: str, ref: Any, order: int, t: np.ndarray) -> np.ndarray:
    """Derivatives 0..order of a reference on the grid ``t``; ScenarioError at the first non-finite one."""
    with np.errstate(all="ignore"):
        d = ref.derivatives(t, order)
    bad = ~np.all(np.isfinite(d), axis=0)
    if not bad.any():
        return d
    i = int(np.flatnonzero(bad)[0])
    k = int(np.flatnonzero(~np.isfinite(d[:, i]))[0])
    what = "the value" if k == 0 else f"derivative {k}"
    value = d[k, i]
    neighbours = [j for j in (i - 1, i + 1) if 0 <= j < len(t)]
    if np.isnan(value) and neighbours and all(np.isfinite(d[k, j]) for j in neighbours):
        raise _fail(scenario.source, key,
                    f"{what} is NaN at t = {t[i]:.6g} s although finite next to it: a 0/0 such as sin(t)/t at t = 0 "
                    "has a limit but cannot be evaluated there",
                    "rewrite the formula without the 0/0 at that time")
    cause = ("undefined there, e.g. log or sqrt of a negative number, or 0/0" if np.isnan(value)
             else "overflow or division by zero")
    raise _fail(scenario.source, key, f"{what} is not finite at t = {t[i]:.6g} s ({value}: {cause})",
                "use a reference that is smooth and finite on [0, duration]")


def check_references(scenario: Scenario, points: int = REFERENCE_CHECK_POINTS) -> None:
    """Refuse references that are not finite on the horizon, or whose xi2_ref is undefined or enormous.

    Checked on a grid of ``points`` times over [0, duration], t = 0 included. With only
    xi1 and xi3 given, xi2_ref = xi3_ref'' / xi1_ref'' must exist: xi1_ref'' may not vanish
    or change sign, and abs(xi2_ref) must stay below ``simulation.divergence_bound``.

    Raises
    ------
    ScenarioError
        Naming the reference, the first bad time and the fix.
    """
    if scenario.task != "tracking" and scenario.plan is None:
        return
    refs = scenario.references()
    t = np.linspace(0.0, scenario.duration, points)
    values: dict[str, np.ndarray] = {}
    for name, order in (("xi1", 4), ("xi2", 2), ("xi3", 4)):
        ref = refs.get(name)
        if ref is None:
            continue
        key = _reference_key(scenario, name)
        values[name] = _check_finite(scenario, key, ref, order, t)
    if refs.xi2 is None:
        xi2 = _check_derived_xi2(scenario, t, values)
        values["xi2"] = np.stack([xi2, np.gradient(xi2, t)])  # its rate only places the machine (theta')
    plant = scenario.build_plant()
    if not plant.is_chained:
        xi_ref = np.stack([values[n][i] for i in (0, 1) for n in ("xi1", "xi2", "xi3")], axis=-1)
        margin = plant.validity_margin(plant.from_chained(xi_ref))
        if margin is not None and not np.all(margin > 0):
            i = int(np.flatnonzero(~(margin > 0))[0])
            angle = float(np.degrees(np.arctan(xi_ref[i, 1])))
            raise _fail(scenario.source, _reference_key(scenario, "xi1"),
                        f"the references ask the machine for xi2_ref = tan theta = {xi_ref[i, 1]:.4g} (theta = "
                        f"{angle:.1f} deg) at t = {t[i]:.6g} s, outside the region where its map holds "
                        f"({plant.validity})", "give a path whose heading stays within the limit")


def _reference_key(scenario: Scenario, name: str) -> str:
    """The scenario key a chained reference comes from (a machine's point path p_x, p_y when given so)."""
    if scenario.plan is not None:
        return "plan"
    if "p_x" in scenario.reference:
        return {"xi1": "reference.p_x", "xi3": "reference.p_y"}.get(name, "reference (p_x, p_y)")
    return f"reference.{name}" if name in scenario.reference else "reference (xi3 built from xi1 and xi2)"


def _check_derived_xi2(scenario: Scenario, t: np.ndarray, values: dict[str, np.ndarray]) -> np.ndarray:
    """xi2_ref = xi3_ref'' / xi1_ref'' on the grid, refused where undefined or past the divergence bound."""
    d1 = values["xi1"][2]
    key = _reference_key(scenario, "xi1")
    sign = np.sign(d1)
    bad = (d1 == 0) | (sign != sign[0])
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        fix = ("give a path whose x acceleration p_x'' keeps one sign" if "p_x" in scenario.reference else
               "give reference.xi2 instead of xi3 (xi3 is then built admissible), all three references, or an "
               "xi1 whose second derivative keeps one sign")
        raise _fail(scenario.source, key,
                    f"xi1_ref'' = {d1[i] + 0.0:.3g} at t = {t[i]:.6g} s, so xi2_ref = xi3_ref''/xi1_ref'' is undefined there",
                    fix)
    with np.errstate(all="ignore"):
        xi2 = values["xi3"][2] / d1
    peak = float(np.max(np.abs(xi2)))
    if peak > scenario.simulation.divergence_bound:
        i = int(np.argmax(np.abs(xi2)))
        raise _fail(scenario.source, key,
                    f"xi2_ref = xi3_ref''/xi1_ref'' reaches {peak:.3g} at t = {t[i]:.6g} s, past "
                    f"simulation.divergence_bound = {scenario.simulation.divergence_bound:.3g}",
                    "give reference.xi2 instead of xi3, or an xi1 whose second derivative stays away from zero")
    return xi2


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file.

    Parameters
    ----------
    path : str or Path
        A TOML file, or the name of a shipped scenario (``paper-tracking``,
        ``paper-positioning``, ...; see :func:`shipped_scenarios`).

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        The file is missing, is not TOML, or a key is wrong (one-line message).
    """
    if not isinstance(path, (str, Path)):
        from labc.errors import LabcTypeError

        raise LabcTypeError(f"load_scenario: expected a file path or a shipped scenario name, got "
                            f"{type(path).__name__}; for a dict use labc.scenario_from_dict")
    path_str = str(path)
    if "\x00" in path_str or len(path_str) > 4096:
        raise ScenarioError(f"{path_str[:60]!r}: not a usable file name; give the path of a .toml file")
    shipped = shipped_scenarios()
    if path_str in shipped and not Path(path_str).exists():
        text = shipped[path_str].read_text(encoding="utf-8")
        source = f"{path_str}.toml"
    else:
        p = Path(path_str)
        if p.is_dir():
            raise ScenarioError(f"{path_str}: is a folder, not a scenario file; give the path of a .toml file")
        if not p.is_file():
            names = ", ".join(sorted(shipped))
            hint = _did_you_mean(path_str, list(shipped))
            raise ScenarioError(f"{path_str}: no such file; {hint}give a TOML scenario file or a shipped name "
                                f"({names})")
        try:
            limits.check_file_size(path_str, p.stat().st_size)  # before reading it
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"{path_str}: cannot read ({exc}); give a UTF-8 TOML file") from None
        source = p.name
    limits.check_toml_text(source, text)  # size and nesting, before the (recursive) TOML reader
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML ({exc}); fix the syntax at that line") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits (Python's own limit)
        reason = " ".join(str(exc).split())[:120]
        raise ScenarioError(f"{source}: a value cannot be read ({reason}); write numbers such as 1.0 or 1e9") from None
    except RecursionError:  # pragma: no cover - check_toml_text refuses deep nesting first
        raise ScenarioError(f"{source}: nested too deeply to read; flatten the arrays and tables") from None
    limits.check_data_depth(source, data)
    return scenario_from_dict(data, source=source)
