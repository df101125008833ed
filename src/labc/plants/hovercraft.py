"""The hovercraft: a planar rigid body on a frictionless surface, driven by a surge force.

A body of mass m and inertia J about its centre of mass (x, y), heading theta. A surge
force F acts through the centre of mass along the heading; the body turns under either

* a torque tau (``d = 0``, the default), or
* a lateral force F_lat at distance d behind the centre of mass (``d > 0``), which also
  pushes the body sideways.

Equations of motion (e = (cos theta, sin theta), n = (-sin theta, cos theta)):

    m (x'', y'') = F e + F_lat n,   J theta'' = tau   or   J theta'' = -d F_lat.

The point P = (x, y) + lam e with lam = J / (m d) (lam = 0, the centre of mass, for a
torque) has no acceleration across the heading: the lateral push of F_lat and the
rotation it causes cancel there (P is the centre of percussion of the lateral thruster).
With P the chained form of :mod:`labc.plants.planar` follows:
xi1 = x + lam (cos theta - 1), xi2 = tan theta, xi3 = y + lam sin theta, for
abs(theta) < pi/2. Positioning parks the hovercraft at the origin with heading 0.

Reference: Fantoni, Lozano, Mazenc, Pettersen, "Stabilization of a nonlinear
underactuated hovercraft", Int. J. Robust Nonlinear Control 10, 2000 (the model without
drag); the chained form of a body with a force through its centre of mass is the
second-order chained form of the planar acceleration-constrained body.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from labc.plants.base import register_plant
from labc.plants.planar import DEFAULT_THETA_MAX, PlanarMachine, _stack, positive
from labc.plants.planar_core import hovercraft_accelerations_core, hovercraft_forces_core


@register_plant
class Hovercraft(PlanarMachine):
    """The hovercraft (``[plant] kind = "hovercraft"``), SI units.

    Parameters
    ----------
    m : float
        Mass, kg.
    J : float
        Inertia about the centre of mass, kg m^2.
    d : float
        0 (default): the body turns under a torque, inputs ``(F, tau)``. d > 0: under a
        lateral force at d metres behind the centre of mass, inputs ``(F, F_lat)``.
    theta_max : float
        Largest abs(theta) a run may reach, rad (below pi/2).
    """

    kind = "hovercraft"
    parameters = ("m", "J", "d", "theta_max")
    point_name: ClassVar[str] = "chained point"
    point_outputs: ClassVar[tuple[str, str]] = ("p_x", "p_y")
    angle_name: ClassVar[str] = "heading"

    def __init__(self, m: float = 2.0, J: float = 0.1, d: float = 0.0, theta_max: float = DEFAULT_THETA_MAX) -> None:
        self.m = positive("m", m)
        self.J = positive("J", J)
        self.d = positive("d", d, allow_zero=True)
        self._set_theta_max(theta_max)
        self.lam = self.J / (self.m * self.d) if self.d > 0 else 0.0
        self.input_names = ("F", "F_lat") if self.d > 0 else ("F", "tau")
        self.point_name = "centre of percussion" if self.d > 0 else "centre of mass"

    def kinetic_energy(self, x: np.ndarray) -> np.ndarray:
        """T = m (x'^2 + y'^2) / 2 + J theta'^2 / 2, J."""
        x = np.asarray(x, dtype=float)
        return 0.5 * self.m * (x[..., 3] ** 2 + x[..., 4] ** 2) + 0.5 * self.J * x[..., 5] ** 2

    def accelerations(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``(x'', y'', theta'')`` under the inputs (module docstring; :func:`~labc.plants.planar_core.hovercraft_accelerations_core`)."""
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        return _stack(hovercraft_accelerations_core(x[..., 2], u[..., 0], u[..., 1], self.m, self.J, self.d))

    def forces(self, x: np.ndarray, acc: np.ndarray) -> np.ndarray:
        """The inputs that give ``acc``: F from the acceleration along the heading, the second from theta''."""
        x, acc = np.asarray(x, dtype=float), np.asarray(acc, dtype=float)
        return _stack(hovercraft_forces_core(x[..., 2], acc[..., 0], acc[..., 1], acc[..., 2], self.m, self.J, self.d))
