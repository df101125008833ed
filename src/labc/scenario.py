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
from importlib import resources
from pathlib import Path
from typing import Any

from labc.controllers import GAIN_NAMES, PAPER_LAW, SACRIFICED_RULES, Gains, LawOptions
from labc.errors import ScenarioError
from labc.references import Constant, ExpressionError, Reference, admissible_xi3, to_reference
from labc.references.planner import RestToRestPlan, plan_rest_to_rest

CONTROLLERS = ("tracking", "positioning")
METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
DERIVATIVE_MODES = ("exact", "backward")
SINGULARITY_ACTIONS = ("stop", "continue")

TOP_KEYS = (
    "name", "description", "controller", "duration", "initial", "gains", "reference", "plan", "law", "limits",
    "simulation", "study",
)  # fmt: skip
PLAN_KEYS = ("horizon", "excursion", "epsilon")
LAW_KEYS = ("sacrificed", "epsilon")
LIMIT_KEYS = ("u1", "u2")
STUDY_KEYS = ("xi_low", "xi_high", "xi_dot_low", "xi_dot_high", "variants", "damped_epsilon", "plan_horizon",
              "step", "tolerance")
INITIAL_KEYS = ("xi", "xi_dot")
REFERENCE_KEYS = ("xi1", "xi2", "xi3", "xi3_initial")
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
        The continuous simulator stops as singular when ``|xi2_ez| = |N/D|`` reaches this.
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

    @property
    def sampled(self) -> bool:
        """True when the digital (sample-and-hold) controller is simulated."""
        return self.sample_time is not None


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: plant initial state, controller, gains, references, settings.

    Build one with :func:`load_scenario` (from TOML) or :func:`scenario_from_dict`.
    Reference entries are kept as given (expression strings or numbers); the
    :meth:`references` method turns them into :class:`~labc.references.Reference` objects.
    """

    name: str
    controller: str
    duration: float
    xi0: tuple[float, float, float]
    xi_dot0: tuple[float, float, float]
    gains: Gains
    reference: dict[str, Any] = field(default_factory=dict)
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    description: str = ""
    source: str = "<dict>"
    plan: dict[str, float] | None = None
    law: LawOptions = PAPER_LAW
    law_given: dict[str, Any] = field(default_factory=dict)
    study: dict[str, Any] | None = None

    @property
    def initial_state(self) -> tuple[float, ...]:
        """The state at t = 0 in the package's order (xi1, xi2, xi3, xi1', xi2', xi3')."""
        return (*self.xi0, *self.xi_dot0)

    def references(self) -> tuple[Reference, Reference, Reference]:
        """Return ``(xi1_ref, xi2_ref, xi3_ref)`` as Reference objects.

        Positioning: all three are zero, or with a ``[plan]``, the planned rest-to-rest
        references. Tracking with ``xi1`` and ``xi2`` given:
        ``xi3_ref`` is the admissible reference (xi3_ref'' = xi2_ref xi1_ref'').
        Tracking with ``xi1`` and ``xi3``: ``xi2_ref = xi3_ref'' / xi1_ref''`` is derived for
        display; it is returned as ``None`` there. Built once per scenario (parsing and
        symbolic differentiation are not repeated).
        """
        return self._references

    @functools.cached_property
    def _references(self) -> tuple[Reference, Reference | None, Reference]:
        return _build_references(self)

    def with_simulation(self, **changes: Any) -> "Scenario":
        """Return a copy with some simulation settings changed (validated)."""
        data = self.to_dict()
        data["simulation"].update(changes)
        data["simulation"] = {k: v for k, v in data["simulation"].items() if v is not None}
        # Errors in the changed keys come from the caller (a command-line option), not the file.
        names = ", ".join(f"simulation.{k}" for k in changes)
        return scenario_from_dict(data, source=f"{self.source} with options {names}")

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario as plain data (every default filled in)."""
        # None means "not set"; TOML has no null, so unset keys are left out.
        sim = {k: v for k, v in dataclasses.asdict(self.simulation).items() if v is not None}
        data: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "controller": self.controller,
            "duration": self.duration,
            "initial": {"xi": list(self.xi0), "xi_dot": list(self.xi_dot0)},
            "gains": self.gains.as_dict(),
            "simulation": sim,
        }
        if self.controller == "tracking":
            data["reference"] = dict(self.reference)
        if self.plan is not None:
            data["plan"] = dict(self.plan)
        if self.law_given:
            data["law"] = dict(self.law_given)
        limits = {k: v for k, v in (("u1", self.law.u1_max), ("u2", self.law.u2_max)) if v is not None}
        if limits:
            data["limits"] = limits
        if self.study is not None:
            data["study"] = dict(self.study)
        return data

    def rest_to_rest_plan(self) -> RestToRestPlan | None:
        """The planned references of a ``[plan]`` positioning scenario (None otherwise)."""
        return self._plan

    @functools.cached_property
    def _plan(self) -> RestToRestPlan | None:
        if self.plan is None:
            return None
        return plan_rest_to_rest(self.xi0, self.xi_dot0, self.plan["horizon"], self.plan.get("excursion"))


def _fail(source: str, key: str, problem: str, fix: str) -> ScenarioError:
    return ScenarioError(f"{source}: {key}: {problem}; {fix}")


def _number(source: str, key: str, value: Any, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(source, key, f"expected a number, got {type(value).__name__} {value!r}", "write a number such as 1.0")
    value = float(value)
    if not math.isfinite(value):
        raise _fail(source, key, f"{value} is not finite", "write a finite number")
    if positive and value <= 0:
        raise _fail(source, key, f"{value} must be > 0", "write a positive number")
    return value


def _triple(source: str, key: str, value: Any) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise _fail(source, key, f"expected a list of 3 numbers, got {value!r}", "write e.g. [1.0, 0.0, 0.001]")
    return tuple(_number(source, f"{key}[{i}]", v) for i, v in enumerate(value))  # type: ignore[return-value]


def _choice(source: str, key: str, value: Any, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise _fail(source, key, f"{value!r} is not allowed", "use one of " + ", ".join(repr(a) for a in allowed))
    return value


def _table(source: str, key: str, value: Any, allowed: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise _fail(source, key, f"expected a table, got {type(value).__name__}", f"write a [{key}] table")
    for k in value:
        if k not in allowed:
            raise _fail(source, f"{key}.{k}" if key else k, "unknown key", "allowed keys: " + ", ".join(allowed))
    return value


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
    _table(source, "", data, TOP_KEYS)
    for required in ("controller", "duration", "initial", "gains"):
        if required not in data:
            raise _fail(source, required, "missing", f"add the key '{required}' (see docs/scenario-format.md)")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise _fail(source, "name", f"expected a string, got {name!r}", 'write name = "my-run"')
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _fail(source, "description", f"expected a string, got {description!r}", "write a quoted text")
    controller = _choice(source, "controller", data["controller"], CONTROLLERS)
    duration = _number(source, "duration", data["duration"], positive=True)

    initial = _table(source, "initial", data["initial"], INITIAL_KEYS)
    if "xi" not in initial:
        raise _fail(source, "initial.xi", "missing", "add xi = [xi1, xi2, xi3] at t = 0")
    xi0 = _triple(source, "initial.xi", initial["xi"])
    xi_dot0 = _triple(source, "initial.xi_dot", initial.get("xi_dot", [0.0, 0.0, 0.0]))

    gains_table = _table(source, "gains", data["gains"], GAIN_NAMES)
    values = {}
    for gname in GAIN_NAMES:
        if gname not in gains_table:
            raise _fail(source, f"gains.{gname}", "missing", f"add {gname} = <positive number>")
        values[gname] = _number(source, f"gains.{gname}", gains_table[gname])
        if values[gname] <= 0:
            raise _fail(
                source,
                f"gains.{gname}",
                f"{values[gname]} must be > 0",
                "error equation s^2 + k_i1 s + k_i0 is stable only with positive gains",
            )
    gains = Gains(**values)

    reference = _validate_reference(source, controller, data.get("reference"))
    simulation = _validate_simulation(source, data.get("simulation", {}))
    plan = _validate_plan(source, controller, data.get("plan"), duration)
    law_given = dict(_table(source, "law", data.get("law", {}), LAW_KEYS))
    limits = _table(source, "limits", data.get("limits", {}), LIMIT_KEYS)
    scenario = Scenario(
        name=name,
        controller=controller,
        duration=duration,
        xi0=xi0,
        xi_dot0=xi_dot0,
        gains=gains,
        reference=reference,
        simulation=simulation,
        description=description,
        source=source,
        plan=plan,
    )
    law = _validate_law(source, scenario, law_given, limits)
    study = data.get("study")
    if study is not None:
        study = dict(_table(source, "study", study, STUDY_KEYS))
    scenario = dataclasses.replace(scenario, law=law, law_given=law_given, study=study)
    scenario.references()  # parse every expression now, so errors surface at load time
    return scenario


def _validate_plan(source: str, controller: str, table: Any, duration: float) -> dict[str, float] | None:
    if table is None:
        return None
    table = _table(source, "plan", table, PLAN_KEYS)
    if controller != "positioning":
        raise _fail(source, "plan", "only used with controller = 'positioning'",
                    "delete [plan], or use controller = 'positioning'")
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


def _validate_law(source: str, scenario: Scenario, law: dict[str, Any], limits: dict[str, Any]) -> LawOptions:
    default = "planned" if scenario.plan is not None else "ratio"
    rule = _choice(source, "law.sacrificed", law.get("sacrificed", default), SACRIFICED_RULES)
    epsilon = 0.0
    if "epsilon" in law:
        epsilon = _number(source, "law.epsilon", law["epsilon"], positive=True)
        if rule == "ratio":
            raise _fail(source, "law.epsilon", "the paper's ratio N/D has no epsilon",
                        "delete law.epsilon, or set law.sacrificed = 'damped' or 'planned'")
    if rule == "planned":
        if scenario.plan is None and not (scenario.controller == "tracking" and "xi2" in scenario.reference
                                          and "xi3" not in scenario.reference):
            raise _fail(source, "law.sacrificed", "'planned' needs an admissible xi2 reference",
                        "add a [plan] (positioning), or give reference.xi2 without xi3 (tracking)")
        if epsilon == 0.0:
            if scenario.plan is None:
                raise _fail(source, "law.epsilon", "missing for sacrificed = 'planned'", "add law.epsilon = 1e-3")
            epsilon = scenario.plan.get("epsilon") or float(scenario.rest_to_rest_plan().epsilon)
    if rule == "damped" and epsilon == 0.0:
        raise _fail(source, "law.epsilon", "missing for sacrificed = 'damped'", "add law.epsilon = 1e-3")
    u_max = {k: _number(source, f"limits.{k}", v, positive=True) for k, v in limits.items()}
    return LawOptions(sacrificed=rule, epsilon=epsilon, u1_max=u_max.get("u1"), u2_max=u_max.get("u2"))


def _validate_reference(source: str, controller: str, table: Any) -> dict[str, Any]:
    if controller == "positioning":
        if table:
            raise _fail(
                source, "reference", "not used with controller = 'positioning' (the reference is zero)",
                "delete the [reference] table or use controller = 'tracking'",
            )
        return {}
    if table is None:
        raise _fail(source, "reference", "missing", "tracking needs a [reference] table with xi1 and xi2 or xi3")
    table = _table(source, "reference", table, REFERENCE_KEYS)
    out: dict[str, Any] = {}
    for key in ("xi1", "xi2", "xi3"):
        if key in table:
            value = table[key]
            if isinstance(value, bool) or not isinstance(value, (int, float, str)):
                raise _fail(source, f"reference.{key}", f"expected an expression in t or a number, got {value!r}",
                            'write e.g. "0.5*t**2"')
            if isinstance(value, (int, float)):
                value = _number(source, f"reference.{key}", value)
            out[key] = value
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
            raise _fail(source, "reference.xi3_initial", f"expected [xi3_ref(0), xi3_ref'(0)], got {value!r}",
                        "write e.g. [0.0, 0.0]")
        out["xi3_initial"] = [_number(source, f"reference.xi3_initial[{i}]", v) for i, v in enumerate(value)]
    return out


def _validate_simulation(source: str, table: Any) -> SimulationSettings:
    table = _table(source, "simulation", table, SIMULATION_KEYS)
    kw: dict[str, Any] = {}
    if "method" in table:
        kw["method"] = _choice(source, "simulation.method", table["method"], METHODS)
    for key in ("rtol", "atol", "max_step", "output_step", "sample_time", "max_xi2_ez"):
        if key in table:
            kw[key] = _number(source, f"simulation.{key}", table[key], positive=True)
    if kw.get("rtol", 1.0) < 1e-14:
        raise _fail(source, "simulation.rtol", f"{kw['rtol']} is below what double precision can honour",
                    "use rtol >= 1e-14")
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


def _build_references(scenario: Scenario) -> tuple[Reference, Reference | None, Reference]:
    if scenario.plan is not None:
        try:
            plan = scenario.rest_to_rest_plan()
        except ValueError as exc:
            raise _fail(scenario.source, "plan", str(exc), "change plan.excursion or plan.horizon") from None
        return plan.xi1, plan.xi2, plan.xi3
    if scenario.controller == "positioning":
        zero = Constant(0.0)
        return zero, zero, zero
    ref = scenario.reference
    try:
        xi1 = to_reference(ref["xi1"])
    except ExpressionError as exc:
        raise _fail(scenario.source, "reference.xi1", str(exc), "fix the expression") from None
    xi2 = None
    if "xi2" in ref:
        try:
            xi2 = to_reference(ref["xi2"])
        except ExpressionError as exc:
            raise _fail(scenario.source, "reference.xi2", str(exc), "fix the expression") from None
    if "xi3" in ref:
        try:
            xi3 = to_reference(ref["xi3"])
        except ExpressionError as exc:
            raise _fail(scenario.source, "reference.xi3", str(exc), "fix the expression") from None
    else:
        c0, c1 = ref.get("xi3_initial", [0.0, 0.0])
        try:
            xi3 = admissible_xi3(xi1, xi2, c0, c1)
        except ExpressionError as exc:
            reason = str(exc).split("; give [reference] xi3 explicitly")[0]
            raise _fail(scenario.source, "reference (xi3 built from xi1 and xi2)", reason,
                        "check xi1 and xi2 at t = 0, or give reference.xi3 explicitly") from None
    return xi1, xi2, xi3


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
    path_str = str(path)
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
            raise ScenarioError(f"{path_str}: no such file; give a TOML scenario file or a shipped name ({names})")
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"{path_str}: cannot read ({exc}); give a UTF-8 TOML file") from None
        source = p.name
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML ({exc}); fix the syntax at that line") from None
    return scenario_from_dict(data, source=source)


def shipped_scenarios() -> dict[str, Any]:
    """Names of the scenarios shipped with the package, mapped to their resources."""
    folder = resources.files("labc") / "scenarios"
    return {entry.name[:-5]: entry for entry in folder.iterdir() if entry.name.endswith(".toml")}
