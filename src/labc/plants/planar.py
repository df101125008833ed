"""Planar machines that reduce exactly to the second-order chained form.

A body moving in the plane with heading ``theta``, a reference point ``(x, y)`` on it and a
second point P at distance ``lam`` ahead of it along the heading, whose acceleration the
machine's forces can only push along the heading (P is a centre of percussion, or, for a
body driven by a force through its centre of mass, that centre itself with ``lam = 0``).
The lateral acceleration of P vanishing is the second-order nonholonomic constraint, and

    xi1 = x + lam (cos theta - 1),   xi2 = tan theta,   xi3 = y + lam sin theta

turns it into xi3'' = xi2 xi1'', the chained form, with u1 = xi1'' and u2 = xi2''. The
origin xi = 0 is the machine at x = y = theta = 0. The map holds for |theta| < pi/2;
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

#: The physical state of a planar machine, in array order.
PLANAR_STATE_NAMES: tuple[str, ...] = ("x", "y", "theta", "x_dot", "y_dot", "theta_dot")
#: Default largest |theta| a run may reach, radians: the map's limit is pi/2.
DEFAULT_THETA_MAX = 1.5


def _split(a: np.ndarray) -> tuple[np.ndarray, ...]:
    a = np.asarray(a, dtype=float)
    return tuple(a[..., i] for i in range(a.shape[-1]))


class PlanarMachine(Plant):
    """Base of the planar machines: the exact map to the chained form (module docstring).

    Subclasses set ``lam`` (the distance from the reference point to P, metres) in their
    constructor and implement :meth:`accelerations` and :meth:`forces`.

    Attributes
    ----------
    lam : float
        Distance from ``(x, y)`` to the point P whose coordinates are xi1 + lam and xi3, m.
    theta_max : float
        Largest |theta| a run may reach (radians, below pi/2): a run that gets there stops
        with status ``left_region``.
    point_name : str
        What P is, for messages and figures.
    """

    state_names = PLANAR_STATE_NAMES
    lam: float = 0.0
    theta_max: float = DEFAULT_THETA_MAX
    point_name: ClassVar[str] = "P"
    #: Scenario names of the coordinates of P (references may be given in them).
    point_outputs: ClassVar[tuple[str, str]] = ("p_x", "p_y")

    def _set_theta_max(self, theta_max: float) -> None:
        theta_max = float(theta_max)
        if not 0.0 < theta_max < np.pi / 2:
            raise ValueError(f"plant.theta_max: {theta_max!r} rad; use a value in (0, pi/2) = (0, 1.5708)")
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
        """``(xi1, xi2, xi3, xi1', xi2', xi3')`` of the machine state (module docstring)."""
        q1, q2, th, v1, v2, w = _split(x)
        c, s, lam = np.cos(th), np.sin(th), self.lam
        xi = np.empty(np.shape(q1) + (6,))
        xi[..., 0] = q1 + lam * (c - 1.0)
        xi[..., 1] = np.tan(th)
        xi[..., 2] = q2 + lam * s
        xi[..., 3] = v1 - lam * s * w
        xi[..., 4] = w / (c * c)
        xi[..., 5] = v2 + lam * c * w
        return xi

    def from_chained(self, xi: np.ndarray) -> np.ndarray:
        """The machine state of a chained state (|theta| < pi/2): the inverse of :meth:`to_chained`."""
        a1, a2, a3, b1, b2, b3 = _split(xi)
        th = np.arctan(a2)
        c, s, lam = np.cos(th), np.sin(th), self.lam
        w = b2 * c * c
        x = np.empty(np.shape(a1) + (6,))
        x[..., 0] = a1 - lam * (c - 1.0)
        x[..., 1] = a3 - lam * s
        x[..., 2] = th
        x[..., 3] = b1 + lam * s * w
        x[..., 4] = b3 - lam * c * w
        x[..., 5] = w
        return x

    def accelerations_from_chained(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``(x'', y'', theta'')`` that give the chained inputs ``v = (u1, u2)`` at machine state ``x``.

        From xi2 = tan theta: theta'' = u2 cos^2 theta - 2 tan theta theta'^2; then
        x'' = u1 + lam (sin theta theta'' + cos theta theta'^2) and
        y'' = tan theta u1 - lam (cos theta theta'' - sin theta theta'^2).
        """
        th, w = np.asarray(x, dtype=float)[..., 2], np.asarray(x, dtype=float)[..., 5]
        v = np.asarray(v, dtype=float)
        u1, u2 = v[..., 0], v[..., 1]
        c, s, lam = np.cos(th), np.sin(th), self.lam
        th_dd = u2 * c * c - 2.0 * np.tan(th) * w * w
        acc = np.empty(np.broadcast_shapes(np.shape(th), np.shape(u1)) + (3,))
        acc[..., 0] = u1 + lam * (s * th_dd + c * w * w)
        acc[..., 1] = np.tan(th) * u1 - lam * (c * th_dd - s * w * w)
        acc[..., 2] = th_dd
        return acc

    def chained_from_accelerations(self, x: np.ndarray, acc: np.ndarray) -> np.ndarray:
        """``(u1, u2) = (xi1'', xi2'')`` of machine accelerations ``acc`` at state ``x``."""
        th, w = np.asarray(x, dtype=float)[..., 2], np.asarray(x, dtype=float)[..., 5]
        acc = np.asarray(acc, dtype=float)
        c, s, lam = np.cos(th), np.sin(th), self.lam
        v = np.empty(np.broadcast_shapes(np.shape(th), acc.shape[:-1]) + (2,))
        v[..., 0] = acc[..., 0] - lam * (s * acc[..., 2] + c * w * w)
        v[..., 1] = (acc[..., 2] + 2.0 * np.tan(th) * w * w) / (c * c)
        return v

    def inputs_from_chained(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The machine's inputs that produce the chained inputs ``v`` (exact; |theta| < pi/2)."""
        return self.forces(x, self.accelerations_from_chained(x, v))

    def inputs_to_chained(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The chained inputs ``(u1, u2)`` that the machine's inputs ``u`` produce at ``x``."""
        return self.chained_from_accelerations(x, self.accelerations(x, u))

    def point(self, x: np.ndarray) -> np.ndarray:
        """Coordinates ``(..., 2)`` of P, the point whose path the chained outputs are: ``(xi1 + lam, xi3)``."""
        x = np.asarray(x, dtype=float)
        th = x[..., 2]
        return np.stack([x[..., 0] + self.lam * np.cos(th), x[..., 1] + self.lam * np.sin(th)], axis=-1)

    # -- where the map holds ----------------------------------------------------------------
    @property
    def validity(self) -> str:
        return f"|theta| < theta_max = {self.theta_max:g} rad (the map xi2 = tan theta holds for |theta| < pi/2)"

    def validity_margin(self, x: np.ndarray) -> np.ndarray:
        """theta_max - |theta|: positive while the machine is where its map holds."""
        return self.theta_max - np.abs(np.asarray(x, dtype=float)[..., 2])

    def left_region_message(self, t: float, x: np.ndarray) -> str:
        th = float(np.asarray(x, dtype=float)[..., 2].reshape(-1)[0])
        return (f"the passive angle theta reached {th:+.4f} rad ({np.degrees(th):+.1f} deg) at t = {t:.4f} s, "
                f"the limit theta_max = {self.theta_max:g} rad of the chained-form map (xi2 = tan theta = "
                f"{np.tan(th):.3g}; the forces that keep the chained form grow as 1/cos theta): the controller "
                "asked for a heading the machine cannot follow; try a reference or initial state with a smaller "
                "xi2, or raise plant.theta_max (below pi/2)")

    # -- the chained quantities in words ----------------------------------------------------
    def meaning(self) -> dict[str, str]:
        """What the chained coordinates and inputs are on this machine (``labc analyze`` prints it)."""
        p = self.point_name
        return {
            "xi1": f"x of the {p} minus lam = {self.lam:.4g} m",
            "xi2": "tan theta",
            "xi3": f"y of the {p}",
            "u1": f"acceleration of the {p} along x",
            "D": f"the {p}'s acceleration along x: at D = 0 it is at rest along x or accelerating along y "
                 "only, and LABC's virtual xi2 = N/D asks for theta = +-pi/2",
        }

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
