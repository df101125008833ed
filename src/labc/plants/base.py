"""The :class:`Plant` contract: what a plant must provide to run on every labc engine.

A plant is a system with named states and inputs. The controllers of labc (LABC and,
later, its baselines) act on the **chained coordinates** of the paper,

    xi = (xi1, xi2, xi3, xi1_dot, xi2_dot, xi3_dot),   v = (u1, u2),
    xi1'' = u1,  xi2'' = u2,  xi3'' = xi2 u1,

so a plant that is not the chained form itself brings the map to those coordinates and
back. The engines (continuous, sampled, batch) only ever call the methods below, with
arrays that may carry any number of leading batch axes: a state is ``(..., n)``, an input
``(..., m)``.

To add a plant, subclass :class:`Plant` and

* set ``kind`` (the name a scenario's ``[plant] kind = ...`` uses), ``state_names`` and
  ``input_names``;
* implement :meth:`rhs`;
* if the plant is not the chained form, implement :meth:`to_chained`,
  :meth:`from_chained`, :meth:`inputs_from_chained` (and :meth:`inputs_to_chained` for
  diagnostics);
* optionally override :meth:`hold_step` with an exact zero-order-hold flow (the default
  integrates the held input with classical Runge-Kutta sub-steps).

Register it with :func:`register_plant` to make it available to scenario files, or pass
an instance to ``labc.simulate(scenario, plant=...)``. ``docs/extending.md`` has a worked
example.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

#: The chained coordinates, in the order every chained-form array uses.
CHAINED_STATE_NAMES: tuple[str, ...] = ("xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot")
#: The chained-form inputs.
CHAINED_INPUT_NAMES: tuple[str, ...] = ("u1", "u2")


def rk4_stage_core(x, a, k):
    """The state of a classical Runge-Kutta stage, ``x + a k`` (:meth:`Plant.hold_step`).

    Arithmetic only: NumPy applies it to state arrays, Numba compiles it for one component
    (the compiled sampled engine's hold of a machine): one implementation of the sub-step.
    """
    return x + a * k


def rk4_update_core(x, dt, k1, k2, k3, k4):
    """The state after one classical Runge-Kutta step of length ``dt`` from its four slopes (as above)."""
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


class Plant(ABC):
    """Base class of plants. See the module docstring for the contract.

    Attributes
    ----------
    kind : str
        Registry name (``[plant] kind`` in a scenario).
    state_names, input_names : tuple of str
        Names of the state and input components, in array order; they become the
        columns of results.
    hold_substeps : int
        Runge-Kutta sub-steps of the default :meth:`hold_step`.
    validity_signal : str or None
        The state a ``left_region`` stop reports (the PPR arm's ``theta``).
    parameters : tuple of str
        Names of the constructor's keyword arguments a scenario's ``[plant]`` table may set.
    """

    kind: ClassVar[str] = ""
    parameters: ClassVar[tuple[str, ...]] = ()
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    hold_substeps: int = 16
    #: The state reported when a run leaves the region where the map holds (None: no region).
    validity_signal: str | None = None

    @property
    def n_states(self) -> int:
        """Number of state components."""
        return len(self.state_names)

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return len(self.input_names)

    @abstractmethod
    def rhs(self, t: float | np.ndarray, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Time derivative of the state.

        Parameters
        ----------
        t : float or ndarray
            Time, seconds (a scalar, or broadcastable to the batch shape).
        x : ndarray, shape (..., n_states)
            State.
        u : ndarray, shape (..., n_inputs)
            Input, in the plant's own units.

        Returns
        -------
        ndarray, shape (..., n_states)
        """

    def hold_step(self, t: float, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
        """Advance the state over ``h`` seconds with the input ``u`` held constant.

        The default integrates :meth:`rhs` with ``hold_substeps`` classical Runge-Kutta
        steps; plants with a closed-form flow override it (the chained form does).

        Parameters
        ----------
        t : float
            Start of the hold interval, seconds.
        x : ndarray, shape (..., n_states)
            State at ``t``.
        u : ndarray, shape (..., n_inputs)
            Held input.
        h : float
            Length of the interval, seconds.

        Returns
        -------
        ndarray, shape (..., n_states)
            State at ``t + h``.
        """
        x = np.asarray(x, dtype=float)
        n = max(1, int(self.hold_substeps))
        dt = h / n
        for k in range(n):
            s = t + k * dt
            k1 = self.rhs(s, x, u)
            k2 = self.rhs(s + dt / 2, rk4_stage_core(x, dt / 2, k1), u)
            k3 = self.rhs(s + dt / 2, rk4_stage_core(x, dt / 2, k2), u)
            k4 = self.rhs(s + dt, rk4_stage_core(x, dt, k3), u)
            x = rk4_update_core(x, dt, k1, k2, k3, k4)
        return x

    # -- chained coordinates -------------------------------------------------------------
    @property
    def is_chained(self) -> bool:
        """True when the plant's own coordinates are the chained ones (the maps are identities)."""
        return False

    def to_chained(self, x: np.ndarray) -> np.ndarray:
        """Chained state ``(xi1, xi2, xi3, xi1', xi2', xi3')`` of plant state ``x``, shape (..., 6)."""
        raise NotImplementedError(f"plant {self.kind or type(self).__name__!r} has no map to chained coordinates; "
                                  "implement to_chained, from_chained and inputs_from_chained")

    def from_chained(self, xi: np.ndarray) -> np.ndarray:
        """Plant state of chained state ``xi`` (shape (..., 6)): the inverse of :meth:`to_chained`."""
        raise NotImplementedError(f"plant {self.kind or type(self).__name__!r} has no map from chained coordinates")

    def inputs_from_chained(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Plant inputs that produce the chained inputs ``v = (u1, u2)`` at plant state ``x``."""
        raise NotImplementedError(f"plant {self.kind or type(self).__name__!r} has no input map from (u1, u2)")

    def inputs_to_chained(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Chained inputs ``(u1, u2)`` produced by plant inputs ``u`` at plant state ``x``."""
        raise NotImplementedError(f"plant {self.kind or type(self).__name__!r} has no input map to (u1, u2)")

    # -- where the plant's map holds ---------------------------------------------------------
    @property
    def validity(self) -> str | None:
        """Where the plant's map to chained coordinates holds, in words (None: everywhere)."""
        return None

    def validity_margin(self, x: np.ndarray) -> np.ndarray | None:
        """A margin positive while state ``x`` is where the map holds, zero at the border (None: no border).

        The engines stop a run whose margin reaches zero, with status ``left_region``,
        at the located time and with :meth:`left_region_message`.
        """
        return None

    def left_region_message(self, t: float, x: np.ndarray) -> str:
        """One line for a run that left the region at ``t`` with state ``x``."""
        return f"the plant left the region where its map holds ({self.validity}) at t = {t:.4f} s"

    def left_region_advice(self) -> str:
        """What to try after a run left the region (the end of its message)."""
        return "start within the region, or give references that stay in it"

    def crossing_meaning(self) -> str | None:
        """What a zero of LABC's D = xi1'' means on this plant, in words (None: the chained form itself)."""
        return None

    def describe(self) -> dict[str, object]:
        """The plant's kind and parameters (result metadata)."""
        return {"kind": self.kind, **{k: getattr(self, k) for k in self.parameters if hasattr(self, k)}}

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


#: Plants available to scenario files, by ``[plant] kind``.
PLANTS: dict[str, type[Plant]] = {}


def register_plant(cls: type[Plant]) -> type[Plant]:
    """Class decorator: make a :class:`Plant` subclass available as ``[plant] kind = cls.kind``."""
    if not (isinstance(cls, type) and issubclass(cls, Plant)) or not cls.kind:
        raise TypeError("register_plant needs a Plant subclass with a non-empty 'kind'")
    PLANTS[cls.kind] = cls
    return cls
