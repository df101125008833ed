"""Closed-form solutions of the linear error equations of the paper.

Error equations (19) and (21): ``e'' + k1 e' + k0 e = 0``. Their solution from
``(e(t0), e'(t0))`` is evaluated in closed form for many times at once, in a form that is
accurate for distinct, repeated and complex poles alike.
"""

from __future__ import annotations

import numpy as np

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from labc.controllers import Gains


def error_solution(k0: float, k1: float, e0: float, e_dot0: float, t: np.ndarray, t0: float = 0.0,
                   magnitudes: bool = False) -> np.ndarray:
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
    magnitudes : bool
        Also return the magnitudes of the terms each value is summed from (their rounding
        error is about eps times that).

    Returns
    -------
    ndarray, shape (3,) + shape(t), or (5,) + shape(t) with ``magnitudes``
        ``e``, ``e'`` and ``e''`` at ``t`` (then the term magnitudes of ``e`` and ``e'``).
    """
    t = np.asarray(t, dtype=float)
    s = t.reshape(-1) - t0
    # Fundamental solution phi (phi(0) = 0, phi'(0) = 1) of s^2 + k1 s + k0 with roots m +- d:
    # phi = exp(m s) sinh(d s) / d, written so that it stays accurate for repeated roots
    # (d -> 0) and does not overflow for well-separated real roots.
    m = -k1 / 2.0
    d2 = m * m - k0
    if d2 < 0:  # complex poles m +- i w
        w = np.sqrt(-d2)
        decay = np.exp(m * s)
        S, C = decay * np.sin(w * s) / w, decay * np.cos(w * s)
    elif np.sqrt(d2) * max(float(np.max(np.abs(s), initial=0.0)), 1e-300) < 1e-3:  # (nearly) repeated
        d = np.sqrt(d2)
        decay = np.exp(m * s)
        x2 = (d * s) ** 2
        S, C = decay * s * (1 + x2 / 6 + x2 * x2 / 120), decay * (1 + x2 / 2 + x2 * x2 / 24)
    else:  # distinct real poles m +- d, both negative for positive gains
        d = np.sqrt(d2)
        fast, slow = np.exp((m - d) * s), np.exp((m + d) * s)
        S, C = (slow - fast) / (2 * d), (slow + fast) / 2
    phi, phi_d = S, m * S + C
    phi_dd = -k1 * phi_d - k0 * phi
    b = e_dot0 + k1 * e0
    e = e0 * phi_d + b * phi
    ed = e0 * phi_dd + b * phi_d
    edd = -k1 * ed - k0 * e
    if not magnitudes:
        return np.stack([e, ed, edd]).reshape((3,) + t.shape)
    mag_e = abs(e0) * np.abs(phi_d) + abs(b) * np.abs(phi)
    mag_ed = abs(e0) * np.abs(phi_dd) + abs(b) * np.abs(phi_d)
    return np.stack([e, ed, edd, mag_e, mag_ed]).reshape((5,) + t.shape)


def pole_ordering_holds(gains: "Gains") -> bool:
    """Remarks 3 and 6: the e1 poles lie closer to the imaginary axis than the e3 poles.

    True when the slowest e1 pole has a real part strictly closer to zero than the slowest
    e3 pole, so that e3 decays faster than e1.
    """
    slowest1 = float(np.max(gains.poles(1).real))
    slowest3 = float(np.max(gains.poles(3).real))
    return slowest1 > slowest3
