"""The planar machines' arithmetic, written once for every engine.

The functions here take plain numbers or NumPy arrays (any batch shape, broadcasting) and use
nothing but arithmetic, ``np.sin``, ``np.cos``, ``np.arctan`` and ``np.abs``,
which NumPy applies elementwise and Numba compiles for scalars (as
:mod:`labc.controllers.labc_core` does for the LABC law). The NumPy methods of
:class:`~labc.plants.planar.PlanarMachine`, :class:`~labc.plants.ppr.PPRManipulator` and
:class:`~labc.plants.hovercraft.Hovercraft` call them, and the compiled engine
(``labc.compiled.machines``) compiles these very functions: there is no second copy of a map
or of a machine's dynamics to drift.

tan theta is computed as sin theta / cos theta, not with ``np.tan``: NumPy's float64 ``tan``
is its own vectorised routine, which differs from the C library's ``tan`` that Numba calls in
the last bit for about 1 angle in 200, while NumPy's ``sin`` and ``cos`` gave the C library's
values for all of 200 000 angles in (-1.6, 1.6) on the machine of docs/performance.md. There
the two engines compute the same floats for a machine's maps and dynamics (elsewhere they
agree to rounding).

A state is passed as its six components ``(x, y, theta, x_dot, y_dot, theta_dot)`` (only those
a function needs), accelerations as ``(x'', y'', theta'')``; every function returns a tuple.
The formulas are derived in the docstrings of :mod:`labc.plants.planar`,
:mod:`labc.plants.ppr` and :mod:`labc.plants.hovercraft`.
"""

from __future__ import annotations

import numpy as np


# -- the exact map to the chained form (any planar machine, its lam) ----------------------------
def to_chained_core(q1, q2, th, v1, v2, w, lam):
    """``(xi1, xi2, xi3, xi1', xi2', xi3')`` of the machine state; ``lam``: the distance to P, m."""
    c, s = np.cos(th), np.sin(th)
    return (q1 + lam * (c - 1.0), s / c, q2 + lam * s,
            v1 - lam * s * w, w / (c * c), v2 + lam * c * w)


def from_chained_core(a1, a2, a3, b1, b2, b3, lam):
    """The machine state ``(x, y, theta, x', y', theta')`` of a chained state: the inverse of :func:`to_chained_core`."""
    th = np.arctan(a2)
    c, s = np.cos(th), np.sin(th)
    w = b2 * c * c
    return a1 - lam * (c - 1.0), a3 - lam * s, th, b1 + lam * s * w, b3 - lam * c * w, w


def accelerations_from_chained_core(th, w, u1, u2, lam):
    """``(x'', y'', theta'')`` that give the chained inputs ``(u1, u2)`` at heading ``th``, rate ``w``.

    theta'' = u2 cos^2 theta - 2 tan theta theta'^2 (from xi2 = tan theta), then
    x'' = u1 + lam (sin theta theta'' + cos theta theta'^2) and
    y'' = tan theta u1 - lam (cos theta theta'' - sin theta theta'^2).
    """
    c, s = np.cos(th), np.sin(th)
    tn = s / c  # tan theta (module docstring)
    th_dd = u2 * c * c - 2.0 * tn * w * w
    return (u1 + lam * (s * th_dd + c * w * w),
            tn * u1 - lam * (c * th_dd - s * w * w),
            th_dd)


def chained_from_accelerations_core(th, w, xdd, thdd, lam):
    """``(u1, u2) = (xi1'', xi2'')`` of the machine's accelerations (y'' does not enter)."""
    c, s = np.cos(th), np.sin(th)
    return xdd - lam * (s * thdd + c * w * w), (thdd + 2.0 * (s / c) * w * w) / (c * c)  # s / c: tan theta


def validity_margin_core(th, theta_max):
    """theta_max - |theta|: positive while the machine is where its map holds."""
    return theta_max - np.abs(th)


# -- the PPR arm with a passive joint ----------------------------------------------------------
def ppr_accelerations_core(th, w, F1, F2, m1, m2, m3, l, lam):
    """``(x'', y'', theta'')`` of the PPR arm under the forces ``(F1, F2)``: M q'' = F + centripetal terms, solved.

    ``lam = (I3 + m3 l^2) / (m3 l)``, the distance of the link's centre of percussion, as the
    arm computes it (passed so that every caller uses the same rounded value).
    """
    c, s, ml = np.cos(th), np.sin(th), m3 * l
    a, b = m1 + m2 + m3, m2 + m3
    k = 1.0 / lam  # theta'' = k (sin theta x'' - cos theta y''), the passive joint
    r1 = F1 + ml * c * w * w
    r2 = F2 + ml * s * w * w
    # Rows 1 and 2 with theta'' eliminated: a 2x2 system in (x'', y'').
    a11, a12 = a - ml * k * s * s, ml * k * s * c
    a21, a22 = a12, b - ml * k * c * c
    det = a11 * a22 - a12 * a21
    xdd = (r1 * a22 - a12 * r2) / det
    ydd = (a11 * r2 - a21 * r1) / det
    return xdd, ydd, k * (s * xdd - c * ydd)


def ppr_forces_core(th, w, xdd, ydd, thdd, m1, m2, m3, l):
    """``(F1, F2)`` that give the accelerations (rows 1 and 2 of the Euler-Lagrange equations)."""
    c, s, ml = np.cos(th), np.sin(th), m3 * l
    return ((m1 + m2 + m3) * xdd - ml * (s * thdd + c * w * w),
            (m2 + m3) * ydd + ml * (c * thdd - s * w * w))


# -- the hovercraft ----------------------------------------------------------------------------
def hovercraft_accelerations_core(th, F, G, m, J, d):
    """``(x'', y'', theta'')`` under the surge force F and G: the torque (``d = 0``) or the lateral force (``d > 0``)."""
    c, s = np.cos(th), np.sin(th)
    if d > 0:
        lateral = G
        turn = -d * G
    else:
        lateral = 0.0 * G  # no lateral force; 0 * G keeps a non-finite input non-finite
        turn = G
    return (F * c - lateral * s) / m, (F * s + lateral * c) / m, turn / J


def hovercraft_forces_core(th, xdd, ydd, thdd, m, J, d):
    """The inputs that give the accelerations: F from the acceleration along the heading, the second from theta''."""
    c, s = np.cos(th), np.sin(th)
    second = -J * thdd / d if d > 0 else J * thdd
    return m * (xdd * c + ydd * s), second
