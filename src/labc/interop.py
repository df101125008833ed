"""python-control interop: labc's plants and controllers as blocks of a python-control diagram.

python-control (https://python-control.readthedocs.io) is an optional extra
(``pip install 'labc[control]'``); ``import labc`` never imports it, this module imports it
on first use.

* :func:`to_nlsys` makes a ``control.NonlinearIOSystem`` of a :class:`~labc.plants.Plant`
  (states, inputs and outputs named as the plant's: the outputs are the full state) or of
  a :class:`~labc.controllers.Controller` (inputs: the plant's states, under the plant's
  output names, so ``control.interconnect`` connects the two by name; outputs: the plant's
  inputs, then the controller's diagnostic signals such as LABC's ``xi2_ez``, ``D``, ``N``;
  states: the controller's own, for a dynamic feedback such as the flatness law).
* :func:`blocks` and :func:`closed_loop` build those blocks, or their interconnection, for
  a scenario: the same loop :func:`labc.simulate` runs (the controller's model of a machine,
  actuator limits, measurement noise); :func:`initial_state` gives the matching ``X0``.
* :func:`error_dynamics` is the LABC error equations as a ``control.StateSpace`` (poles,
  step responses, Bode plots), :func:`error_loop` the loop transfer function of one of them
  (root loci).

The blocks call labc's own :meth:`Plant.rhs` and :meth:`Controller.evaluate` through
:class:`~labc.simulate.loop.ClosedLoop`: there is one implementation of each law and plant.

**References live inside the controller block**, as functions of time: the LABC law needs
xi1_ref and xi3_ref with their derivatives up to the 4th order, which signals of a diagram
do not carry. A reference the user wants to see is one ``labc.References.values(t)`` away.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from labc.controllers.base import Controller
from labc.errors import LabcError, LabcTypeError
from labc.plants.base import Plant

#: What to run when python-control is missing.
INSTALL_HINT = "pip install 'labc[control]'"


class ControlMissingError(LabcError, ImportError):
    """python-control is not installed (the message says how to install it)."""


def _control() -> Any:
    """The ``control`` module, or a one-line error naming the extra to install."""
    try:
        import control
    except ImportError:
        raise ControlMissingError(f"labc.interop needs python-control, which is not installed; run "
                                  f"{INSTALL_HINT}") from None
    return control


def to_nlsys(obj: Plant | Controller, references: Any = None, *, plant: Plant | None = None,
             task: str = "tracking", name: str | None = None) -> Any:
    """A labc plant or controller as a ``control.NonlinearIOSystem`` with named signals.

    Parameters
    ----------
    obj : Plant or Controller
        What to wrap.
    references : labc.References, optional
        The controller's references (required for a controller, ignored for a plant):
        evaluated inside the block at the simulation time, with every derivative the
        law asks for. A positioning task with no plan takes ``labc.References.zero()``.
    plant : Plant, optional
        The plant the controller drives (default :class:`~labc.plants.ChainedForm`): its
        state names become the block's inputs, its input names the block's outputs, and
        its maps take the state to chained coordinates and the law's (u1, u2) back to the
        plant's inputs.
    task : str
        ``"tracking"`` or ``"positioning"`` (as a scenario's ``task``).
    name : str, optional
        The block's name (default ``"plant"`` or ``"controller"``).

    Returns
    -------
    control.NonlinearIOSystem
        Plant: states and outputs ``plant.state_names``, inputs ``plant.input_names``.
        Controller: inputs ``plant.state_names``, outputs ``plant.input_names`` then
        ``controller.signal_names``, states ``controller.state_names`` (none for a static law).

    Raises
    ------
    ControlMissingError
        python-control is not installed.
    LabcTypeError
        ``obj`` is neither, or a controller comes without references.

    Examples
    --------
    >>> import control, labc
    >>> from labc.interop import to_nlsys
    >>> sc = labc.load_scenario("paper-tracking")
    >>> P = to_nlsys(labc.ChainedForm())
    >>> C = to_nlsys(sc.build_controller(), sc.references())
    >>> loop = control.interconnect([P, C], outputs=P.output_labels)
    """
    if isinstance(obj, Plant):
        return _plant_block(obj, name or "plant")
    if isinstance(obj, Controller):
        from labc.references import References
        from labc.simulate.loop import ClosedLoop

        if not isinstance(references, References):
            raise LabcTypeError(f"references: a controller block needs labc.References (scenario.references(), or "
                                f"labc.References.zero() to position at the origin), got {type(references).__name__}")
        if plant is None:
            from labc.plants import ChainedForm

            plant = ChainedForm()
        return _controller_block(ClosedLoop(plant, obj, references, task), name or "controller")
    raise LabcTypeError(f"to_nlsys: expected a labc Plant or Controller, got {type(obj).__name__}; a scenario's "
                        "blocks come from labc.interop.blocks(scenario)")


def _plant_block(plant: Plant, name: str) -> Any:
    control = _control()
    states = list(plant.state_names)

    def update(t, x, u, params):
        return plant.rhs(t, np.asarray(x, dtype=float), np.asarray(u, dtype=float))

    def output(t, x, u, params):
        return np.asarray(x, dtype=float)

    return control.nlsys(update, output, inputs=list(plant.input_names), outputs=states, states=states, name=name)


def _controller_block(loop: Any, name: str) -> Any:
    """The controller side of a :class:`~labc.simulate.loop.ClosedLoop` as a block (its plant integrated elsewhere)."""
    control = _control()
    controller = loop.controller
    if controller.discrete:
        raise LabcTypeError(f"controller {controller.name!r} is digital (it keeps a memory between samples); "
                            "to_nlsys builds continuous blocks: use a continuous law, or labc.simulate with "
                            "simulation.sample_time")
    signals = tuple(controller.signal_names)
    last: dict[str, Any] = {}

    def step(t, z, u):
        # python-control asks for the update and the output at the same (t, x, u): evaluate the law once
        xl = np.concatenate([np.asarray(u, dtype=float), np.asarray(z, dtype=float)])
        key = (float(t), xl.tobytes())
        if last.get("key") != key:
            last["key"], last["step"] = key, loop.evaluate(t, xl)
        return last["step"]

    def output(t, z, u, params):
        s = step(t, z, u)
        extra = [float(np.asarray(s.evaluation.signals[n], dtype=float)) for n in signals]
        return np.concatenate([np.asarray(s.u, dtype=float).ravel(), extra])

    kwargs = dict(inputs=list(loop.plant.state_names), outputs=[*loop.plant.input_names, *signals], name=name)
    if not controller.state_names:
        return control.nlsys(None, output, **kwargs)

    def update(t, z, u, params):
        return np.asarray(step(t, z, u).evaluation.state_rate, dtype=float)

    return control.nlsys(update, output, states=list(controller.state_names), **kwargs)


def blocks(scenario: Any, *, controller: Controller | None = None, plant: Plant | None = None) -> tuple[Any, Any]:
    """The plant and controller blocks of a scenario: the loop :func:`labc.simulate` runs, as two blocks.

    Parameters
    ----------
    scenario : labc.Scenario
        The scenario (its plant, controller, references, task, ``[limits]``, model error, noise).
    controller, plant : optional
        Used instead of the scenario's, as in :func:`labc.simulate`.

    Returns
    -------
    (control.NonlinearIOSystem, control.NonlinearIOSystem)
        ``(plant, controller)``, named ``"plant"`` and ``"controller"``. The true plant is
        the plant block; the controller block holds what the controller side of the loop
        does: its model's maps, the actuator limits (the block's outputs are saturated) and
        the measurement noise.
    """
    from labc.simulate import closed_loop as labc_loop

    loop = labc_loop(scenario, controller, plant)
    return _plant_block(loop.plant, "plant"), _controller_block(loop, "controller")


def closed_loop(scenario: Any, *, controller: Controller | None = None, plant: Plant | None = None,
                name: str = "labc") -> Any:
    """The scenario's closed loop as one ``control.InterconnectedSystem`` (no inputs).

    Outputs: the plant's states, then the controller block's outputs (the plant's inputs
    and the controller's diagnostic signals). Simulate it with
    ``control.input_output_response(system, t, 0, initial_state(scenario))``.

    Parameters
    ----------
    scenario : labc.Scenario
        The scenario.
    controller, plant : optional
        Used instead of the scenario's.
    name : str
        The system's name.

    Returns
    -------
    control.InterconnectedSystem
    """
    control = _control()
    p, c = blocks(scenario, controller=controller, plant=plant)
    return control.interconnect([p, c], inputs=[], outputs=[*p.output_labels, *c.output_labels], name=name)


def initial_state(scenario: Any, *, controller: Controller | None = None, plant: Plant | None = None) -> list:
    """``X0`` of the scenario's blocks: ``[plant's initial state, controller's initial state]``.

    python-control concatenates a list given as ``X0``, so this is the initial state of
    :func:`closed_loop` and of any interconnection that lists the plant and the controller
    block first (append the initial states of your own blocks after it). The plant's state
    is the scenario's ``[initial]`` in the plant's coordinates; a dynamic controller's
    states are its ``initial_state`` there (an empty array for a static law).
    """
    from labc.simulate import closed_loop as labc_loop

    loop = labc_loop(scenario, controller, plant)
    x0 = loop.initial_state(0.0, loop.plant.from_chained(np.array(scenario.initial_state, dtype=float)))
    return [np.asarray(x0[:loop.n_plant_states], dtype=float), np.asarray(x0[loop.n_plant_states:], dtype=float)]


# -- the error equations --------------------------------------------------------------------


GAIN_NAMES = ("k10", "k11", "k20", "k21", "k30", "k31")


def _gain_values(gains: Any) -> dict[str, float]:
    """The six gains of a Gains, a dict or a scenario, checked by :class:`labc.Gains`."""
    from labc.controllers.labc import Gains

    if hasattr(gains, "gains") and not isinstance(gains, Mapping):  # a Scenario
        if gains.gains is None:
            raise LabcTypeError(f"gains: scenario {gains.name!r} has no [gains] table; add k10, k11, k20, k21, k30, "
                                "k31 to it, or pass the gains themselves")
        gains = gains.gains
    if isinstance(gains, Mapping):
        missing = [k for k in GAIN_NAMES if k not in gains]
        if missing:
            raise LabcTypeError(f"gains: missing {', '.join(missing)}; give all six of {', '.join(GAIN_NAMES)}")
        gains = Gains(**{k: gains[k] for k in GAIN_NAMES})
    if not isinstance(gains, Gains):
        raise LabcTypeError(f"gains: expected labc.Gains, a dict of {', '.join(GAIN_NAMES)} or a scenario with "
                            f"[gains], got {type(gains).__name__}")
    return gains.as_dict()


def _equations(equation: int | Sequence[int] | None) -> tuple[int, ...]:
    chosen = (1, 2, 3) if equation is None else (equation,) if isinstance(equation, int) else tuple(equation)
    if not chosen or any(isinstance(i, bool) or i not in (1, 2, 3) for i in chosen):
        raise ValueError(f"equation: {equation!r}; use 1, 2, 3, a list of them, or None for all three")
    return chosen


def error_dynamics(gains: Any, equation: int | Sequence[int] | None = None, name: str = "labc_errors") -> Any:
    """The LABC error equations ``e_i'' + k_i1 e_i' + k_i0 e_i = w_i`` as a ``control.StateSpace``.

    Under the LABC law (``docs/controller.md``) e1 = xi1_ref - xi1 obeys (19) and
    e2 = xi2_ez - xi2 obeys (21) with ``w = 0``; e3 = xi3_ref - xi3 obeys the same form with
    ``w3 = e2 u1``, the coupling through the sacrificed variable (zero once e2 has
    vanished). The inputs ``w_i`` are these forcings: a step in ``w_i`` is a constant
    disturbance on error equation i, and the transfer function from ``w_i`` to ``e_i`` is
    ``1 / (s^2 + k_i1 s + k_i0)``.

    Parameters
    ----------
    gains : labc.Gains, dict or labc.Scenario
        The six gains ``k10, k11, k20, k21, k30, k31`` (``[gains]`` of a scenario).
    equation : int, list of int, or None
        Which error equations (1, 2, 3); default all three, decoupled, in that order.
    name : str
        The system's name.

    Returns
    -------
    control.StateSpace
        States ``e1, e1_dot, ...``, inputs ``w1, ...``, outputs ``e1, ...`` of the chosen
        equations. ``control.poles(sys)`` are the roots of each ``s^2 + k_i1 s + k_i0``;
        ``control.tf(sys)`` is the transfer-function matrix; ``control.initial_response(sys,
        t, [e1(0), e1'(0), ...])`` is the errors' free response.
    """
    control = _control()
    k = _gain_values(gains)
    chosen = _equations(equation)
    n = len(chosen)
    A, B, C = np.zeros((2 * n, 2 * n)), np.zeros((2 * n, n)), np.zeros((n, 2 * n))
    for j, i in enumerate(chosen):
        A[2 * j, 2 * j + 1] = 1.0
        A[2 * j + 1, 2 * j], A[2 * j + 1, 2 * j + 1] = -k[f"k{i}0"], -k[f"k{i}1"]
        B[2 * j + 1, j] = 1.0
        C[j, 2 * j] = 1.0
    states = [s for i in chosen for s in (f"e{i}", f"e{i}_dot")]
    return control.ss(A, B, C, np.zeros((n, n)), states=states, inputs=[f"w{i}" for i in chosen],
                      outputs=[f"e{i}" for i in chosen], name=name)


def error_transfer_function(gains: Any, equation: int) -> Any:
    """``1 / (s^2 + k_i1 s + k_i0)``: error equation ``equation`` from its forcing w_i to e_i, a ``control.TransferFunction``."""
    control = _control()
    return control.tf(error_dynamics(gains, equation), name=f"e{equation}")


def error_loop(gains: Any, equation: int) -> Any:
    """The loop transfer function ``(k_i1 s + k_i0) / s^2`` of error equation ``equation``.

    The error equation is a double integrator (xi_i'' is the input) under the PD feedback
    ``k_i1 s + k_i0``: its closed-loop poles are the roots of ``1 + K L(s) = 0`` at K = 1,
    so ``control.root_locus_map(error_loop(gains, 1))`` shows how the poles of (19) move
    as both gains scale together.
    """
    control = _control()
    k = _gain_values(gains)
    (i,) = _equations(equation)
    return control.tf([k[f"k{i}1"], k[f"k{i}0"]], [1.0, 0.0, 0.0], inputs=f"v{i}", outputs=f"e{i}",
                      name=f"loop{i}")


__all__ = ["ControlMissingError", "INSTALL_HINT", "blocks", "closed_loop", "error_dynamics", "error_loop",
           "error_transfer_function", "initial_state", "to_nlsys"]
