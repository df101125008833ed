"""The PPR planar manipulator with a passive revolute joint, in the horizontal plane.

Two actuated prismatic joints carry a passive revolute joint at (x, y): joint 1 (force
F1, along x) moves the masses m1 and m2 and the link, joint 2 (force F2, along y) moves
m2 and the link. The link (mass m3, inertia I3 about its centre of mass) turns freely
about the revolute joint; its centre of mass lies at distance l from the joint, at
(x + l cos theta, y + l sin theta). No gravity acts in the plane.

Lagrangian dynamics in q = (x, y, theta): kinetic energy T = q'^T M(theta) q' / 2 with

    M = [[m1 + m2 + m3,  0,            -m3 l sin theta],
         [0,             m2 + m3,       m3 l cos theta],
         [-m3 l sin theta, m3 l cos theta, I3 + m3 l^2]],

and Euler-Lagrange equations M q'' + (-m3 l cos theta theta'^2, -m3 l sin theta theta'^2, 0)
= (F1, F2, 0). The passive joint's equation, (I3 + m3 l^2) theta'' = m3 l (sin theta x''
- cos theta y''), says that the centre of percussion of the link, at distance
lam = (I3 + m3 l^2) / (m3 l) from the joint, has no acceleration across the link: the
second-order nonholonomic constraint of :mod:`labc.plants.planar`, with

    xi1 = x + lam (cos theta - 1),   xi2 = tan theta,   xi3 = y + lam sin theta.

References:
    Imura, Kobayashi, Yoshikawa, "Nonholonomic control of 3 link planar manipulator with a
    free joint", Proc. IEEE CDC 1996 (the PPR arm with a free joint and its chained form);
    Arai, Tanie, Shiroma, "Nonholonomic control of a three-DOF planar underactuated
    manipulator", IEEE Trans. Robotics and Automation 14(5), 1998.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from labc.plants.base import register_plant
from labc.plants.planar import DEFAULT_THETA_MAX, PlanarMachine, _stack, positive
from labc.plants.planar_core import ppr_accelerations_core, ppr_forces_core


@register_plant
class PPRManipulator(PlanarMachine):
    """The PPR arm with a passive revolute joint (``[plant] kind = "ppr"``), SI units.

    Parameters
    ----------
    m1 : float
        Mass moved by joint 1 only (its carriage), kg.
    m2 : float
        Mass moved by joint 2 (the second carriage, which joint 1 also carries), kg. It may be 0
        only when ``I3 > 0`` (otherwise the mass matrix is singular at theta = 0).
    m3 : float
        Mass of the passive link, kg.
    I3 : float
        Inertia of the link about its centre of mass, kg m^2.
    l : float
        Distance from the passive joint to the link's centre of mass, m.
    theta_max : float
        Largest abs(theta) a run may reach, rad (below pi/2).

    Notes
    -----
    States ``(x, y, theta, x_dot, y_dot, theta_dot)`` (m, rad, m/s, rad/s); inputs
    ``(F1, F2)`` in newtons.
    """

    kind = "ppr"
    parameters = ("m1", "m2", "m3", "I3", "l", "theta_max")
    input_names = ("F1", "F2")
    point_name: ClassVar[str] = "centre of percussion"
    point_outputs: ClassVar[tuple[str, str]] = ("p_x", "p_y")
    angle_name: ClassVar[str] = "passive angle"

    def __init__(self, m1: float = 1.0, m2: float = 1.0, m3: float = 0.5, I3: float = 0.01, l: float = 0.2,
                 theta_max: float = DEFAULT_THETA_MAX) -> None:
        self.m1 = positive("m1", m1, allow_zero=True)
        self.m2 = positive("m2", m2, allow_zero=True)
        self.m3 = positive("m3", m3)
        self.I3 = positive("I3", I3, allow_zero=True)
        self.l = positive("l", l)
        if self.m2 == 0 and self.I3 == 0:
            # det M = I3 (m1 + m2 + m3)(m2 + m3) + m3 l^2 (m2 (m1 + m2 + m3) + m1 m3 sin^2 theta): zero at
            # theta = 0, where F2 pushes a point-mass link through a massless joint across the link.
            raise ValueError("plant.m2 = 0 with plant.I3 = 0: the arm's mass matrix is singular at theta = 0 "
                             "(F2 would push a point-mass link through a massless joint); make m2 or I3 positive")
        self._set_theta_max(theta_max)
        self.lam = (self.I3 + self.m3 * self.l ** 2) / (self.m3 * self.l)

    def mass_matrix(self, theta: np.ndarray) -> np.ndarray:
        """M(theta), shape (..., 3, 3) (module docstring)."""
        theta = np.asarray(theta, dtype=float)
        c, s, ml = np.cos(theta), np.sin(theta), self.m3 * self.l
        M = np.zeros(theta.shape + (3, 3))
        M[..., 0, 0] = self.m1 + self.m2 + self.m3
        M[..., 1, 1] = self.m2 + self.m3
        M[..., 2, 2] = self.I3 + self.m3 * self.l ** 2
        M[..., 0, 2] = M[..., 2, 0] = -ml * s
        M[..., 1, 2] = M[..., 2, 1] = ml * c
        return M

    def kinetic_energy(self, x: np.ndarray) -> np.ndarray:
        """T = q'^T M q' / 2, J (constant when no force acts)."""
        x = np.asarray(x, dtype=float)
        qd = x[..., 3:6]
        return 0.5 * np.einsum("...i,...ij,...j->...", qd, self.mass_matrix(x[..., 2]), qd)

    def accelerations(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``(x'', y'', theta'')`` under forces ``u = (F1, F2)``: M q'' = F + centripetal terms, solved
        (:func:`~labc.plants.planar_core.ppr_accelerations_core`)."""
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        return _stack(ppr_accelerations_core(x[..., 2], x[..., 5], u[..., 0], u[..., 1], self.m1, self.m2, self.m3,
                                             self.l, self.lam))

    def forces(self, x: np.ndarray, acc: np.ndarray) -> np.ndarray:
        """``(F1, F2)`` that give the accelerations ``acc`` (rows 1 and 2 of the Euler-Lagrange equations)."""
        x, acc = np.asarray(x, dtype=float), np.asarray(acc, dtype=float)
        return _stack(ppr_forces_core(x[..., 2], x[..., 5], acc[..., 0], acc[..., 1], acc[..., 2], self.m1, self.m2,
                                      self.m3, self.l))
