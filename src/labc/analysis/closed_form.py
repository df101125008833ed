"""Closed-form solutions of the linear error equations of the paper.

Error equations (19) and (21): ``e'' + k1 e' + k0 e = 0``. Their solution from
``(e(t0), e'(t0))`` is the matrix exponential of the companion matrix, which this module
evaluates for many times at once.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from labc.controllers import Gains


def companion(k0: float, k1: float) -> np.ndarray:
    """Companion matrix of ``s^2 + k1 s + k0``: d/dt (e, e') = A (e, e')."""
    return np.array([[0.0, 1.0], [-k0, -k1]])


def error_solution(k0: float, k1: float, e0: float, e_dot0: float, t: np.ndarray, t0: float = 0.0) -> np.ndarray:
    """Solution of ``e'' + k1 e' + k0 e = 0`` with ``e(t0) = e0``, ``e'(t0) = e_dot0``.

    Parameters
    ----------
    k0, k1 : float
        Coefficients of the error equation.
    e0, e_dot0 : float
        Initial error and its rate at ``t0``.
    t : array_like
        Times, seconds.
    t0 : float
        Initial time.

    Returns
    -------
    ndarray, shape (3,) + shape(t)
        ``e``, ``e'`` and ``e''`` at ``t``.
    """
    t = np.asarray(t, dtype=float)
    s = t.reshape(-1) - t0
    lam1, lam2 = np.roots([1.0, k1, k0]).astype(complex)
    if abs(lam1 - lam2) > 1e-6 * max(1.0, abs(lam1)):
        # Distinct poles: e = c1 exp(lam1 s) + c2 exp(lam2 s).
        c1 = (e_dot0 - lam2 * e0) / (lam1 - lam2)
        c2 = (lam1 * e0 - e_dot0) / (lam1 - lam2)
        m1, m2 = c1 * np.exp(lam1 * s), c2 * np.exp(lam2 * s)
        e, ed = (m1 + m2).real, (lam1 * m1 + lam2 * m2).real
    else:
        # (Nearly) repeated poles: the matrix exponential stays accurate where the modal form would not.
        flows = expm(s[:, None, None] * companion(k0, k1))  # (n, 2, 2)
        x = flows @ np.array([e0, e_dot0])
        e, ed = x[:, 0], x[:, 1]
    edd = -k1 * ed - k0 * e
    return np.stack([e, ed, edd]).reshape((3,) + t.shape)


def pole_ordering_holds(gains: Gains) -> bool:
    """Remarks 3 and 6: the e1 poles lie closer to the imaginary axis than the e3 poles.

    True when the slowest e1 pole has a real part strictly closer to zero than the slowest
    e3 pole, so that e3 decays faster than e1.
    """
    slowest1 = float(np.max(gains.poles(1).real))
    slowest3 = float(np.max(gains.poles(3).real))
    return slowest1 > slowest3
