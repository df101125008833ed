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
    phi, phi_d, phi_dd = fundamental_solution(k0, k1, s)
    out = combine_solution(k0, k1, e0, e_dot0, phi, phi_d, phi_dd, magnitudes)
    return np.stack(out).reshape((len(out),) + t.shape)


def nearly_repeated(k0: float, k1: float, span: float | np.ndarray) -> bool | np.ndarray:
    """Which form :func:`fundamental_solution` uses: the series for (nearly) repeated real poles.

    Parameters
    ----------
    k0, k1 : float
        Coefficients of the error equation.
    span : float or ndarray
        Largest ``abs(t - t0)`` of the times evaluated together (NaN if one is NaN).

    Returns
    -------
    bool or ndarray of bool
        False for complex poles; for real poles ``m +- d``, whether ``d span < 1e-3``.
    """
    m = -k1 / 2.0
    d2 = m * m - k0
    if d2 < 0:
        return np.zeros(np.shape(span), dtype=bool) if np.ndim(span) else False
    # np.maximum is Python's max(span, 1e-300) here, NaN included (both give NaN, then False).
    return np.sqrt(d2) * np.maximum(span, 1e-300) < 1e-3


def fundamental_solution(k0: float, k1: float, s: np.ndarray,
                         repeated: bool | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``phi``, ``phi'`` and ``phi''`` of ``e'' + k1 e' + k0 e = 0`` with ``phi(0) = 0``, ``phi'(0) = 1``.

    Parameters
    ----------
    k0, k1 : float
        Coefficients of the error equation.
    s : ndarray
        Times since the start, evaluated together.
    repeated : bool, optional
        The form for (nearly) repeated real poles (default: :func:`nearly_repeated` over
        the largest ``abs(s)``). Given, it lets a caller evaluate times of several
        evaluations at once, each with the form it would have on its own.

    Returns
    -------
    tuple of ndarray
        Each of the shape of ``s``.
    """
    # phi = exp(m s) sinh(d s) / d, written so that it stays accurate for repeated roots
    # (d -> 0) and does not overflow for well-separated real roots.
    m = -k1 / 2.0
    d2 = m * m - k0
    if repeated is None:
        repeated = bool(nearly_repeated(k0, k1, float(np.max(np.abs(s), initial=0.0))))
    if d2 < 0:  # complex poles m +- i w
        w = np.sqrt(-d2)
        decay = np.exp(m * s)
        S, C = decay * np.sin(w * s) / w, decay * np.cos(w * s)
    elif repeated:  # (nearly) repeated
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
    return phi, phi_d, phi_dd


def combine_solution(k0: float, k1: float, e0: float | np.ndarray, e_dot0: float | np.ndarray,
                     phi: np.ndarray, phi_d: np.ndarray, phi_dd: np.ndarray,
                     magnitudes: bool = False) -> tuple[np.ndarray, ...]:
    """The solution from ``(e0, e_dot0)`` out of the fundamental solution (elementwise arithmetic only).

    ``e0`` and ``e_dot0`` may be arrays that broadcast against ``phi`` (one initial error
    per row): every value is the same float as for that initial error alone.

    Returns
    -------
    tuple of ndarray
        ``e``, ``e'``, ``e''`` (and with ``magnitudes`` the term magnitudes of ``e`` and ``e'``).
    """
    e, ed, edd, mag_e, mag_ed = solution_terms(k0, k1, e0, e_dot0, phi, phi_d, phi_dd)
    return (e, ed, edd, mag_e, mag_ed) if magnitudes else (e, ed, edd)


def solution_terms(k0, k1, e0, e_dot0, phi, phi_d, phi_dd):
    """``e``, ``e'``, ``e''`` and the term magnitudes of ``e`` and ``e'``: arithmetic and ``np.abs`` only.

    Written once for NumPy arrays (any broadcasting shapes) and for Numba, which compiles it
    for scalars (:mod:`labc.compiled.grids`): both give the same floats.
    """
    b = e_dot0 + k1 * e0
    e = e0 * phi_d + b * phi
    ed = e0 * phi_dd + b * phi_d
    edd = -k1 * ed - k0 * e
    mag_e = np.abs(e0) * np.abs(phi_d) + np.abs(b) * np.abs(phi)
    mag_ed = np.abs(e0) * np.abs(phi_dd) + np.abs(b) * np.abs(phi_d)
    return e, ed, edd, mag_e, mag_ed


def pole_ordering_holds(gains: "Gains") -> bool:
    """Remarks 3 and 6: the e1 poles lie closer to the imaginary axis than the e3 poles.

    True when the slowest e1 pole has a real part strictly closer to zero than the slowest
    e3 pole, so that e3 decays faster than e1.
    """
    slowest1 = float(np.max(gains.poles(1).real))
    slowest3 = float(np.max(gains.poles(3).real))
    return slowest1 > slowest3
