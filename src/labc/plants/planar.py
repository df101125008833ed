"""Planar machines that reduce exactly to the second-order chained form.

A body moving in the plane with heading ``theta``, a reference point ``(x, y)`` on it and a
second point P at distance ``lam`` ahead of it along the heading, whose acceleration the
machine's forces can only push along the heading (P is a centre of percussion, or, for a
body driven by a force through its centre of mass, that centre itself with ``lam = 0``).
The lateral acceleration of P vanishing is the second-order nonholonomic constraint, and

    xi1 = x + lam (cos theta - 1),   xi2 = tan theta,   xi3 = y + lam sin theta

turns it into xi3'' = xi2 xi1'', the chained form, with u1 = xi1'' and u2 = xi2''. The
origin xi = 0 is the machine at x = y = theta = 0. The map holds for abs(theta) < pi/2;
xi2 grows without bound as theta approaches pi/2, where the heading is perpendicular
to the xi1 axis.

:class:`PlanarMachine` holds everything that follows from this geometry alone: the maps
of states, their inverses, and the accelerations ``(x'', y'', theta'')`` that produce given
chained inputs. A machine adds its dynamics: forward (:meth:`PlanarMachine.accelerations`)
and inverse (:meth:`PlanarMachine.forces`). Its states are always
``(x, y, theta, x_dot, y_dot, theta_dot)``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from labc.plants.base import Plant
from labc.plants.planar_core import (accelerations_from_chained_core, chained_from_accelerations_core,
                                     from_chained_core, to_chained_core, validity_margin_core)

#: The physical state of a planar machine, in array order.
PLANAR_STATE_NAMES: tuple[str, ...] = ("x", "y", "theta", "x_dot", "y_dot", "theta_dot")
#: Default largest abs(theta) a run may reach, radians: the map's limit is pi/2.
DEFAULT_THETA_MAX = 1.5


def _split(a: np.ndarray) -> tuple[np.ndarray, ...]:
    a = np.asarray(a, dtype=float)
    return tuple(a[..., i] for i in range(a.shape[-1]))


def _stack(parts: tuple) -> np.ndarray:
    """The components a core function returned, as one array ``(..., len(parts))`` (broadcast together)."""
    shape = np.broadcast_shapes(*(np.shape(p) for p in parts))
    out = np.empty(shape + (len(parts),))
    for i, p in enumerate(parts):
        out[..., i] = p
    return out


class PlanarMachine(Plant):
    """Base of the planar machines: the exact map to the chained form (module docstring).

    Subclasses set ``lam`` (the distance from the reference point to P, metres) in their
    constructor and implement :meth:`accelerations` and :meth:`forces`.

    Attributes
    ----------
    lam : float
        Distance from ``(x, y)`` to the point P whose coordinates are xi1 + lam and xi3, m.
    theta_max : float
        Largest abs(theta) a run may reach (radians, below pi/2): a run that gets there stops
        with status ``left_region``.
    point_name : str
        What P is, for messages and figures.
    """

    state_names = PLANAR_STATE_NAMES
    validity_signal = "theta"
    lam: float = 0.0
    theta_max: float = DEFAULT_THETA_MAX
    point_name: ClassVar[str] = "P"
    #: What theta is on the machine, for messages.
    angle_name: ClassVar[str] = "angle"
    #: Scenario names of the coordinates of P (references may be given in them).
    point_outputs: ClassVar[tuple[str, str]] = ("p_x", "p_y")

    def _set_theta_max(self, theta_max: float) -> None:
        theta_max = float(theta_max)
        if not 0.0 < theta_max < np.pi / 2:
            raise ValueError(f"plant.theta_max: {theta_max!r} rad is outside (0, pi/2) = (0, 1.5708); use a smaller value")
        self.theta_max = theta_max

    # -- dynamics, per machine ---------------------------------------------------------------
    def accelerations(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``(x'', y'', theta'')`` of the machine at state ``x`` under its inputs ``u`` (forward dynamics)."""
        raise NotImplementedError

    def forces(self, x: np.ndarray, acc: np.ndarray) -> np.ndarray:
        """The inputs that give accelerations ``acc = (x'', y'', theta'')`` at state ``x`` (inverse dynamics).

        Only accelerations that satisfy the machine's constraint (P's lateral acceleration
        zero) can be produced; those of :meth:`accelerations_from_chained` do.
        """
        raise NotImplementedError

    def rhs(self, t: Any, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The machine's equations of motion in its own coordinates."""
        x = np.asarray(x, dtype=float)
        acc = self.accelerations(x, u)
        return np.concatenate([x[..., 3:6], acc], axis=-1)

    # -- the exact map to the chained form --------------------------------------------------
    def to_chained(self, x: np.ndarray) -> np.ndarray:
        """``(xi1, xi2, xi3, xi1', xi2', xi3')`` of the machine state (:func:`~labc.plants.planar_core.to_chained_core`)."""
        return _stack(to_chained_core(*_split(x), self.lam))

    def from_chained(self, xi: np.ndarray) -> np.ndarray:
        """The machine state of a chained state (abs(theta) < pi/2): the inverse of :meth:`to_chained`."""
        return _stack(from_chained_core(*_split(xi), self.lam))

    def accelerations_from_chained(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``(x'', y'', theta'')`` that give the chained inputs ``v = (u1, u2)`` at machine state ``x``.

        From xi2 = tan theta: theta'' = u2 cos^2 theta - 2 tan theta theta'^2; then
        x'' = u1 + lam (sin theta theta'' + cos theta theta'^2) and
        y'' = tan theta u1 - lam (cos theta theta'' - sin theta theta'^2)
        (:func:`~labc.plants.planar_core.accelerations_from_chained_core`).
        """
        x, v = np.asarray(x, dtype=float), np.asarray(v, dtype=float)
        return _stack(accelerations_from_chained_core(x[..., 2], x[..., 5], v[..., 0], v[..., 1], self.lam))

    def chained_from_accelerations(self, x: np.ndarray, acc: np.ndarray) -> np.ndarray:
        """``(u1, u2) = (xi1'', xi2'')`` of machine accelerations ``acc`` at state ``x``."""
        x, acc = np.asarray(x, dtype=float), np.asarray(acc, dtype=float)
        return _stack(chained_from_accelerations_core(x[..., 2], x[..., 5], acc[..., 0], acc[..., 2], self.lam))

    def inputs_from_chained(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The machine's inputs that produce the chained inputs ``v`` (exact; abs(theta) < pi/2)."""
        return self.forces(x, self.accelerations_from_chained(x, v))

    def inputs_to_chained(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The chained inputs ``(u1, u2)`` that the machine's inputs ``u`` produce at ``x``."""
        return self.chained_from_accelerations(x, self.accelerations(x, u))

    def point(self, x: np.ndarray) -> np.ndarray:
        """Coordinates ``(..., 2)`` of P, the point whose path the chained outputs are: ``(xi1 + lam, xi3)``."""
        x = np.asarray(x, dtype=float)
        th = x[..., 2]
        return np.stack([x[..., 0] + self.lam * np.cos(th), x[..., 1] + self.lam * np.sin(th)], axis=-1)

    def chained_outputs(self, p_x: Any, p_y: Any) -> tuple[Any, Any]:
        """(xi1, xi3) of the point P at ``(p_x, p_y)``: ``(p_x - lam, p_y)``.

        Works on numbers, arrays and :class:`~labc.references.Reference` objects alike (a
        path of P given in a scenario becomes the references of xi1 and xi3 this way).
        """
        return p_x - self.lam, p_y

    def point_of_chained(self, xi1: Any, xi3: Any) -> tuple[Any, Any]:
        """The point P ``(p_x, p_y)`` of chained outputs: the inverse of :meth:`chained_outputs`."""
        return xi1 + self.lam, xi3

    # -- where the map holds ----------------------------------------------------------------
    @property
    def validity(self) -> str:
        return f"|theta| < theta_max = {self.theta_max:g} rad (the map xi2 = tan theta holds for |theta| < pi/2)"

    def validity_margin(self, x: np.ndarray) -> np.ndarray:
        """theta_max - abs(theta): positive while the machine is where its map holds."""
        return validity_margin_core(np.asarray(x, dtype=float)[..., 2], self.theta_max)

    def left_region_message(self, t: float, x: np.ndarray) -> str:
        th = float(np.asarray(x, dtype=float)[..., 2].reshape(-1)[0])
        return (f"the {self.angle_name} theta reached {th:+.4f} rad ({np.degrees(th):+.1f} deg) at t = {t:.4f} s, "
                f"the limit theta_max = {self.theta_max:g} rad of the chained-form map (xi2 = tan theta = "
                f"{np.tan(th):.3g}; the forces that keep the chained form grow as 1/cos theta)")

    def left_region_advice(self) -> str:
        return ("the controller asked for a heading the machine cannot follow: try a path or initial state that "
                "needs a smaller xi2 = tan theta, a [plan], or raise plant.theta_max (below pi/2)")

    # -- the chained quantities in words ----------------------------------------------------
    def crossing_meaning(self) -> str:
        """What a zero of LABC's D = xi1'' means on this machine (``labc analyze`` prints it)."""
        return (f"on the {self.kind} machine D = xi1'' is the acceleration of its {self.point_name} along x; at a "
                f"zero of D where N does not vanish, xi2_ez = N/D asks for xi2 = tan theta -> +-infinity, a "
                f"{self.angle_name} of +-90 deg: a continuous run stops with status left_region (exit 5) when "
                f"|theta| reaches plant.theta_max = {self.theta_max:g} rad ({np.degrees(self.theta_max):.1f} deg), "
                "just before the zero")

    def describe(self) -> dict[str, Any]:
        """The machine's parameters and derived lengths (result metadata)."""
        return {"kind": self.kind, **{k: getattr(self, k) for k in self.parameters}, "lam": self.lam}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={getattr(self, k)!r}" for k in self.parameters)
        return f"{type(self).__name__}({args})"


def positive(name: str, value: float, allow_zero: bool = False) -> float:
    """A physical parameter checked: finite and positive (or zero when allowed), as a float."""
    value = float(value)
    if not np.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        need = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"plant.{name}: {value!r}; it must be finite and {need}")
    return value
