"""The closed loop of any :class:`~labc.plants.Plant` and any :class:`~labc.controllers.Controller`.

:class:`ClosedLoop` is the only place that connects the two: it evaluates the references
the controller asks for, maps the plant state to chained coordinates (for a controller
that works in them) and the controller's inputs back to the plant's, and names every
signal of a result. All engines (continuous, sampled, batch) go through it, so the
columns, errors and metrics of a run do not depend on the engine.

The state the engines integrate is the loop's: the plant's state followed by the
controller's own states (``Controller.state_names``, e.g. the flatness law's u1 and u1'),
so a dynamic controller runs on every engine without an engine knowing about it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from labc.controllers.base import Controller, Evaluation
from labc.errors import ScenarioError
from labc.plants.base import CHAINED_INPUT_NAMES, CHAINED_STATE_NAMES, Plant
from labc.references import REFERENCE_NAMES, References

#: Tasks: follow the references, or bring the chained state to the origin.
TASKS: tuple[str, ...] = ("tracking", "positioning")


@dataclass(frozen=True)
class LoopStep:
    """One evaluation of the closed loop: the plant input and what the controller said."""

    u: np.ndarray
    evaluation: Evaluation


class ClosedLoop:
    """A plant driven by a controller along references.

    Parameters
    ----------
    plant : Plant
        The plant (its state is what the engines integrate).
    controller : Controller
        The controller.
    references : References
        References of the chained outputs (zero for positioning).
    task : str
        ``"tracking"`` (the target is the references) or ``"positioning"`` (the target is
        the origin; references, if any, are a plan towards it).
    model : Plant, optional
        The plant the controller believes it drives (default: ``plant`` itself). Its maps
        take the state to chained coordinates and the controller's inputs back to the
        plant's; ``plant`` alone is integrated and every recorded signal is the true one.
        A machine whose masses the controller knows only roughly is a ``model`` of other
        parameters (``[plant.model_error]``).
    input_limits : dict of str to float, optional
        Actuator limits in the plant's own units (``{"F1": 20.0}``: abs(F1) <= 20 N): the
        plant receives, and the results record, the saturated inputs.
    true_references : References, optional
        The task's references in the true plant's chained coordinates, when they differ from
        ``references`` (the controller's, through its model's map: a machine's path of P
        maps to xi1 = p_x - lam with the model's lam). The recorded references and errors
        use them; the controller, its zeros and their verdicts use ``references``.
    """

    def __init__(self, plant: Plant, controller: Controller, references: References, task: str = "tracking",
                 model: Plant | None = None, input_limits: Mapping[str, float] | None = None,
                 true_references: References | None = None) -> None:
        if not isinstance(plant, Plant):
            raise TypeError(f"plant: expected a labc.plants.Plant, got {type(plant).__name__}")
        if not isinstance(controller, Controller):
            raise TypeError(f"controller: expected a labc.controllers.Controller, got {type(controller).__name__}")
        if not isinstance(references, References):
            raise TypeError(f"references: expected labc.references.References, got {type(references).__name__}")
        if task not in TASKS:
            raise ValueError(f"task: {task!r}; use 'tracking' or 'positioning'")
        unknown = [k for k in controller.reference_orders if k not in REFERENCE_NAMES]
        if unknown:
            raise ValueError(f"controller {controller.name!r} asks for references {unknown}; "
                             f"there are {', '.join(REFERENCE_NAMES)}")
        self.plant = plant
        self.model = plant if model is None else model
        if not isinstance(self.model, Plant) or self.model.state_names != plant.state_names:
            raise TypeError("model: expected a Plant with the states of the plant (the same machine, other parameters)")
        self.input_limits = _input_limits(plant, input_limits or {})
        self.controller = controller
        self.references = references
        self.true_references = references if true_references is None else true_references
        self.task = task
        self.has_chained = plant.is_chained or type(plant).to_chained is not Plant.to_chained
        if controller.coordinates == "chained" and not self.has_chained:
            raise ScenarioError(f"plant {plant.kind or type(plant).__name__!r} has no map to chained coordinates, "
                                f"which controller {controller.name!r} works in; implement Plant.to_chained")
        if controller.coordinates not in ("chained", "plant"):
            raise ValueError(f"controller.coordinates: {controller.coordinates!r}; use 'chained' or 'plant'")
        expected = CHAINED_INPUT_NAMES if controller.coordinates == "chained" else plant.input_names
        if tuple(controller.input_names) != tuple(expected):
            raise ValueError(f"controller {controller.name!r} computes inputs {tuple(controller.input_names)}; "
                             f"the loop needs {tuple(expected)}")
        self._orders = dict(controller.reference_orders)
        self.n_plant_states = plant.n_states
        self.state_names: tuple[str, ...] = (*plant.state_names, *controller.state_names)
        self.columns = self._columns()

    def with_parts(self, controller: Controller | None = None, references: References | None = None,
                   true_references: References | None = None) -> "ClosedLoop":
        """The same loop (plant, model, limits, task) with another controller or references (batch members).

        Given ``references`` without ``true_references``, the two are the same.
        """
        limits = None if self.input_limits is None else \
            {n: float(b) for n, b in zip(self.plant.input_names, self.input_limits) if np.isfinite(b)}
        if references is None:
            references, true_references = self.references, self.true_references
        return ClosedLoop(self.plant, controller if controller is not None else self.controller, references, self.task,
                          model=self.model, input_limits=limits, true_references=true_references)

    def member(self, index: int) -> "ClosedLoop":
        """The unbatched loop of batch member ``index``: its row of the controller's parameters and its references.

        A loop whose parameters and references are shared by every member gives an equal
        loop (the same controller and references). A single-run engine (the sampled one)
        runs a member of a batch through it.
        """
        i = int(index)
        return self.with_parts(self.controller.members(np.asarray(i)), self.references.member(i),
                               self.true_references.member(i))

    @property
    def n_states(self) -> int:
        """Length of the loop's state: the plant's states, then the controller's."""
        return len(self.state_names)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The plant's part and the controller's part of a loop state ``(..., n_states)``."""
        x = np.asarray(x, dtype=float)
        return x[..., :self.n_plant_states], x[..., self.n_plant_states:]

    def initial_state(self, t0: float, x0: np.ndarray) -> np.ndarray:
        """The loop's initial state from the plant's, ``(..., n_plant_states)``: the controller's states appended."""
        x0 = np.asarray(x0, dtype=float)
        if not self.controller.state_names:
            return x0
        xc = self.model.to_chained(x0) if self.controller.coordinates == "chained" else x0
        z0 = np.asarray(self.controller.initial_state(t0, xc, self.reference_derivatives(t0)), dtype=float)
        return np.concatenate([x0, np.broadcast_to(z0, x0.shape[:-1] + z0.shape[-1:])], axis=-1)

    # -- names ---------------------------------------------------------------------------
    def _columns(self) -> tuple[str, ...]:
        plant_states = tuple(self.state_names)
        chained = tuple(n for n in CHAINED_STATE_NAMES if n not in plant_states) if self.has_chained else ()
        refs = tuple(f"{n}_ref" for n in REFERENCE_NAMES) if self.has_chained else ()
        inputs = tuple(self.plant.input_names)
        chained_inputs = tuple(n for n in CHAINED_INPUT_NAMES if n not in inputs) if self.has_chained else ()
        errors = self.error_names
        return ("t", *plant_states, *chained, *refs, *self.controller.signal_names, *inputs, *chained_inputs,
                *errors)

    @property
    def error_names(self) -> tuple[str, ...]:
        """Tracking errors e_i = xi_i,ref - xi_i (eq. (4)) of the chained outputs."""
        return ("e1", "e2", "e3") if self.has_chained else ()

    @property
    def target_names(self) -> tuple[str, ...]:
        """Signals that measure the distance to the task's target: the errors, or (positioning) xi1..xi3."""
        if not self.has_chained:
            return ()
        return ("xi1", "xi2", "xi3") if self.task == "positioning" else self.error_names

    def region_margin(self, x: np.ndarray) -> np.ndarray | None:
        """The plant's validity margin at loop states ``x`` (positive inside; None: the map holds everywhere)."""
        return self.plant.validity_margin(self.split(x)[0])

    @property
    def has_region(self) -> bool:
        """True when the plant's map to the chained form holds only in a region (a machine's angle limit)."""
        return type(self.plant).validity_margin is not Plant.validity_margin

    # -- evaluation ----------------------------------------------------------------------
    def reference_derivatives(self, t: float | np.ndarray) -> dict[str, np.ndarray | None]:
        """The references and derivatives the controller asks for, at ``t``."""
        return self.references.evaluate(t, self._orders)

    def chained(self, x: np.ndarray) -> np.ndarray:
        """The chained state of a loop state (its plant part mapped by ``plant.to_chained``)."""
        return self.plant.to_chained(self.split(x)[0])

    def controller_state(self, x: np.ndarray) -> np.ndarray:
        """The state in the controller's coordinates (through its model's map), its own states appended."""
        xp, z = self.split(x)
        xc = self.model.to_chained(xp) if self.controller.coordinates == "chained" else xp
        return np.concatenate([xc, z], axis=-1) if z.shape[-1] else xc

    def evaluate(self, t: float | np.ndarray, x: np.ndarray, memory: Any = None) -> LoopStep:
        """The controller at ``(t, x)`` and the plant input it produces (saturated at ``input_limits``)."""
        xc = self.controller_state(x)
        ev = self.controller.evaluate(t, xc, self.reference_derivatives(t), memory)
        xp = self.split(x)[0]
        u = self.model.inputs_from_chained(xp, ev.u) if self.controller.coordinates == "chained" else ev.u
        u = np.asarray(u, dtype=float)
        if self.input_limits is not None:
            u = np.clip(u, -self.input_limits, self.input_limits)
        return LoopStep(u=u, evaluation=ev)

    def derivative(self, t: float | np.ndarray, x: np.ndarray, step: LoopStep) -> np.ndarray:
        """The loop state's derivative at ``(t, x)`` given the loop evaluated there."""
        xp, z = self.split(x)
        dx = self.plant.rhs(t, xp, step.u)
        if not z.shape[-1]:
            return dx
        rate = np.broadcast_to(np.asarray(step.evaluation.state_rate, dtype=float), z.shape)
        return np.concatenate([dx, rate], axis=-1)

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        """The closed-loop state derivative (continuous controllers only)."""
        return self.derivative(t, x, self.evaluate(t, x))

    def hold_step(self, t: float, x: np.ndarray, step: LoopStep, h: float) -> np.ndarray:
        """The loop state after ``h`` seconds with the input of ``step`` held (the sampled engine)."""
        xp, z = self.split(x)
        xn = self.plant.hold_step(t, xp, step.u, h)
        if not z.shape[-1]:
            return xn
        return np.concatenate([xn, self.controller.hold_state(z, step.evaluation, h)], axis=-1)

    # -- signals -------------------------------------------------------------------------
    def signals(self, t: np.ndarray | float, x: np.ndarray, step: LoopStep) -> dict[str, np.ndarray]:
        """Every column of a result at times ``t`` (shape (n,)) or for a batch at one time.

        Parameters
        ----------
        t : float or ndarray
            Times (one per row of ``x``), or one time for a batch of states.
        x : ndarray, shape (..., n_states)
            Loop states (the plant's, then the controller's own).
        step : LoopStep
            The loop evaluated at ``(t, x)``.

        Returns
        -------
        dict of str to ndarray
            One array of the batch shape of ``x`` per name in :attr:`columns`.
        """
        x = np.asarray(x, dtype=float)
        shape = x.shape[:-1]
        out: dict[str, np.ndarray] = {"t": np.broadcast_to(np.asarray(t, dtype=float), shape)}
        for i, name in enumerate(self.state_names):
            out[name] = x[..., i]
        u = np.broadcast_to(step.u, shape + (self.plant.n_inputs,)) if step.u.ndim else step.u
        x = self.split(x)[0]
        if self.has_chained:
            xi = self.plant.to_chained(x)
            for i, name in enumerate(CHAINED_STATE_NAMES):
                out.setdefault(name, xi[..., i])
            refs = self.true_references.values(t)
            for name in REFERENCE_NAMES:
                out[f"{name}_ref"] = np.broadcast_to(refs[name], shape)
            for i, name in enumerate(("e1", "e2", "e3")):
                out[name] = out[f"xi{i + 1}_ref"] - xi[..., i]
        for name in self.controller.signal_names:
            out[name] = np.broadcast_to(np.asarray(step.evaluation.signals[name], dtype=float), shape)
        for i, name in enumerate(self.plant.input_names):
            out[name] = u[..., i]
        if self.has_chained and any(n not in out for n in CHAINED_INPUT_NAMES):
            v = self.plant.inputs_to_chained(x, u)
            for i, name in enumerate(CHAINED_INPUT_NAMES):
                out.setdefault(name, v[..., i])
        return {name: np.asarray(out[name]) for name in self.columns}

    def __repr__(self) -> str:
        return f"ClosedLoop({self.plant!r}, {self.controller!r}, task={self.task!r})"


def _input_limits(plant: Plant, limits: Mapping[str, float]) -> np.ndarray | None:
    """The limits as one bound per plant input (inf where none), or None when there are none."""
    unknown = [k for k in limits if k not in plant.input_names]
    if unknown:
        raise ValueError(f"input_limits: plant {plant.kind or type(plant).__name__!r} has no input named "
                         f"{unknown[0]!r}; its inputs are {', '.join(plant.input_names)}")
    if not limits:
        return None
    bounds = np.array([float(limits.get(n, np.inf)) for n in plant.input_names])
    if np.any(~(bounds > 0)):
        raise ValueError(f"input_limits: {dict(limits)!r}; every limit must be > 0")
    return bounds


def describe(loop: ClosedLoop) -> Mapping[str, Any]:
    """Plain-data description of a loop for result metadata."""
    c = loop.controller
    extra: dict[str, Any] = {}
    if loop.model is not loop.plant:
        extra["model"] = loop.model.describe()
    if loop.input_limits is not None:
        extra["plant_input_limits"] = {n: float(b) for n, b in zip(loop.plant.input_names, loop.input_limits)
                                       if np.isfinite(b)}
    if not loop.plant.is_chained:
        extra["plant_parameters"] = loop.plant.describe()
    return {**extra, "plant": loop.plant.kind or type(loop.plant).__name__, "controller": c.name or type(c).__name__,
            "task": loop.task, "columns": list(loop.columns),
            "denominator": c.singularity.denominator if c.singularity is not None else None}
