"""The LABC law's arithmetic, written once for every engine.

:func:`labc_core` and :func:`second_input_core` take plain numbers or NumPy arrays (any
batch shape, broadcasting) and use nothing but arithmetic, ``np.abs``, ``np.minimum`` and
``np.maximum``, which NumPy applies elementwise and Numba compiles for scalars. So the
NumPy path (:func:`labc.controllers.labc.sacrificed_variable`, used by the python
engines) and the compiled engine (``labc.compiled``, which ``numba.njit``-compiles these
very functions) run one implementation of the law: there is no second copy to drift.

Conventions: a missing input limit is ``inf`` (clipping to [-inf, inf] is exact, and every
input is then "free"); ``regularised`` selects c + M D / (D^2 + eps^2) (the damped and
planned rules) over the paper's c + M / D; c = (c0, c1, c2) is xi2_ref and its two
derivatives for the planned rule, zero otherwise. The formulas and their derivation are in
the docstring of :mod:`labc.controllers.labc`.
"""

from __future__ import annotations

import numpy as np


def labc_core(x0, x1, x2, x3, x4, x5,
              r10, r11, r12, r13, r14,
              r30, r31, r32, r33, r34,
              c0, c1, c2,
              k10, k11, k30, k31,
              regularised, eps, u1_max):
    """D, N, xi2_ez, its exact first two derivatives, and the applied u1.

    Parameters
    ----------
    x0 .. x5 : float or ndarray
        The chained state (xi1, xi2, xi3, xi1', xi2', xi3').
    r10 .. r14, r30 .. r34 : float or ndarray
        xi1_ref and xi3_ref with their derivatives of order 1 to 4.
    c0, c1, c2 : float or ndarray
        xi2_ref and two derivatives (planned rule), else zeros.
    k10, k11, k30, k31 : float
        Gains of the xi1 and xi3 error equations.
    regularised : bool
        Damped or planned rule (eps > 0) instead of the paper's ratio.
    eps : float or ndarray
        Regularisation (unused by the ratio).
    u1_max : float
        Limit on abs(u1) (``inf``: none).

    Returns
    -------
    tuple
        ``(D, N, xi2_ez, xi2_ez_dot, xi2_ez_ddot, u1)``.
    """
    e1 = r10 - x0
    e1d = r11 - x3
    e3 = r30 - x2
    e3d = r31 - x5
    D = r12 + k11 * e1d + k10 * e1
    N = r32 + k31 * e3d + k30 * e3
    u1 = np.minimum(np.maximum(D, -u1_max), u1_max)
    free = np.abs(D) < u1_max  # u1 follows D (not saturated): its rate is D's
    # Closed-loop identities: xi1'' = u1 (= D unless clipped), xi3'' = xi2 u1.
    e1dd = r12 - u1
    Dd = r13 + k11 * e1dd + k10 * e1d
    u1d = Dd * free
    e1ddd = r13 - u1d
    Ddd = r14 + k11 * e1ddd + k10 * e1dd
    e3dd = r32 - x1 * u1
    e3ddd = r33 - (x4 * u1 + x1 * u1d)
    Nd = r33 + k31 * e3dd + k30 * e3d
    Ndd = r34 + k31 * e3ddd + k30 * e3dd
    # M = N - c D and its derivatives; xi2_ez = c + M g(D).
    M = N - c0 * D
    Md = Nd - c1 * D - c0 * Dd
    Mdd = Ndd - c2 * D - 2.0 * c1 * Dd - c0 * Ddd
    if regularised:
        eps2 = eps * eps
        q = D * D + eps2
        g0 = D / q
        g1 = (eps2 - D * D) / (q * q)
        g2 = 2.0 * D * (D * D - 3.0 * eps2) / (q * q * q)
        dev = M * g0
        dev_d = Md * g0 + M * g1 * Dd
        dev_dd = Mdd * g0 + 2.0 * Md * g1 * Dd + M * (g2 * Dd * Dd + g1 * Ddd)
    else:
        dev = M / D
        dev_d = (Md - dev * Dd) / D
        dev_dd = (Mdd - 2.0 * dev_d * Dd - dev * Ddd) / D
    return D, N, c0 + dev, c1 + dev_d, c2 + dev_dd, u1


def second_input_core(x1, x4, z, zd, zdd, k20, k21, u2_max):
    """u2 of eq. (16), ``xi2_ez'' + k21 (xi2_ez' - xi2') + k20 (xi2_ez - xi2)``, clipped to ``u2_max``."""
    u2 = zdd + k21 * (zd - x4) + k20 * (z - x1)
    return np.minimum(np.maximum(u2, -u2_max), u2_max)


def backward_differences_core(z, z1, z2, count, T0):
    """xi2_ez' and xi2_ez'' of a digital controller: backward differences of its xi2_ez samples.

    Parameters
    ----------
    z, z1, z2 : float or ndarray
        xi2_ez at this sample and the two before it.
    count : int
        How many past samples the controller has (0, 1, or 2 and more).
    T0 : float
        The sample time.

    Returns
    -------
    tuple
        ``(zd, zdd)``: (z - z1) / T0 and (z - 2 z1 + z2) / T0^2, each 0 until enough past
        samples exist (the start-up of a discrete derivative block). T0^2 is written
        ``T0 * T0``: NumPy's and Numba's ``**`` round differently in the last bit.
    """
    zd = (z - z1) / T0 if count >= 1 else 0.0
    zdd = (z - 2 * z1 + z2) / (T0 * T0) if count >= 2 else 0.0
    return zd, zdd
