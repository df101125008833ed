"""Admissible rest-to-rest plans: from any state to the origin at t = T, then at rest.

The plan is three polynomials on [0, T], identically zero after T:

* ``xi1_ref = (T - t)^5 (c0 + c1 t) + A t^2 (T - t)^5 / b_max``: meets xi1(0), xi1'(0) and
  vanishes at T with its first four derivatives, so the zero continuation is C^4 (the
  controller uses four derivatives). The second term is an *excursion* of peak A (a
  there-and-back xi1 motion), needed when xi1 alone does not move but xi3 must.
* ``xi2_ref = (T - t)^3 (d0 + d1 t + d2 t^2 + d3 t^3)``: meets xi2(0), xi2'(0), vanishes at T
  with two derivatives (C^2, as u2 needs), and d2, d3 solve the two linear conditions
  xi3_ref(T) = xi3_ref'(T) = 0.
* ``xi3_ref = xi3(0) + xi3'(0) t + double integral of xi2_ref xi1_ref''``: admissible by
  construction, and zero at T with four derivatives.

Because the plan starts at the measured state, every tracking error starts at zero, and the
error equations (19), (21), (24) are homogeneous: the errors stay zero, N = xi2_ref D at all
times, and the zeros of D = xi1_ref'' are removable. See docs/singularity.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.polynomial.polynomial as npoly
from numpy.typing import ArrayLike

from .base import MAX_ORDER, Reference, _check_order
from ._lazy import sympy
from .expression import time_symbol

#: Relative regularisation of the planned sacrificed variable: eps = this * max |xi1_ref''|.
PLAN_EPSILON_FRACTION = 0.3
#: Floor of the suggested regularisation (a plan that does not move at all).
MIN_EPSILON = 1e-12
#: Excursion amplitudes tried, in units of sqrt(|xi3(0)| + T |xi3'(0)|).
EXCURSION_FACTORS = (0.0, 0.25, -0.25, 0.5, -0.5, 1.0, -1.0, 2.0, -2.0)


class TruncatedPolynomial(Reference):
    """A polynomial in s = t / scale for t < T, and zero for t >= T.

    The scaled variable keeps the evaluation well conditioned: with ``scale = T`` the
    coefficients multiply powers of s in [0, 1], instead of powers of t up to T^14 whose
    cancellation near t = T would leave rounding noise in the reference.

    ``coefficients`` may carry leading batch axes, shape ``(..., m)``: then
    :meth:`derivatives` returns shape ``(order + 1,) + batch + shape(t)``, one reference per
    batch member (used to simulate many plans at once).

    Parameters
    ----------
    coefficients : array_like, shape (..., m)
        Ascending polynomial coefficients.
    horizon : float
        The time T after which the reference is zero.
    scale : float
        Time unit of the polynomial variable, s = t / scale (default 1: a polynomial in t).
    """

    __slots__ = ("coefficients", "horizon", "scale", "_ders", "_lists")

    def __init__(self, coefficients: ArrayLike, horizon: float, scale: float = 1.0) -> None:
        coeffs = np.array(coefficients, dtype=np.float64)
        if coeffs.ndim == 0 or coeffs.shape[-1] == 0 or not np.all(np.isfinite(coeffs)):
            raise ValueError("TruncatedPolynomial needs finite coefficients of shape (..., m), m >= 1")
        if not float(horizon) > 0:
            raise ValueError(f"horizon must be > 0, got {horizon!r}")
        if not float(scale) > 0:
            raise ValueError(f"scale must be > 0, got {scale!r}")
        coeffs.setflags(write=False)
        self._set("coefficients", coeffs)
        self._set("horizon", float(horizon))
        self._set("scale", float(scale))
        ders = [coeffs]
        for _ in range(MAX_ORDER):
            c = ders[-1]
            ders.append(c[..., 1:] * np.arange(1, c.shape[-1]) if c.shape[-1] > 1 else np.zeros_like(c))
        # d^k/dt^k = scale^-k d^k/ds^k
        self._set("_ders", tuple(d / float(scale) ** k for k, d in enumerate(ders)))
        self._set("_lists", tuple(d.tolist() for d in self._ders) if coeffs.ndim == 1 else ())

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Leading batch axes of the coefficients (``()`` for a single polynomial)."""
        return self.coefficients.shape[:-1]

    def member(self, index: int) -> "TruncatedPolynomial":
        """The polynomial of one member of a batch (itself when not batched)."""
        if self.coefficients.ndim == 1:
            return self
        return TruncatedPolynomial(self.coefficients.reshape(-1, self.coefficients.shape[-1])[index], self.horizon,
                                   self.scale)

    def select(self, indices: ArrayLike) -> "TruncatedPolynomial":
        """The polynomials of the batch members ``indices`` (flat indices), as a batch in that order."""
        flat = self.coefficients.reshape(-1, self.coefficients.shape[-1])
        return TruncatedPolynomial(flat[np.asarray(indices, dtype=int)], self.horizon, self.scale)

    def derivatives(self, t: ArrayLike, order: int = MAX_ORDER) -> np.ndarray:
        order = _check_order(order)
        tt = np.asarray(t, dtype=np.float64)
        batch = self.coefficients.shape[:-1]
        out = np.empty((order + 1,) + batch + tt.shape)
        self._fill(tt, order, out)
        return out

    def magnitudes(self, t: ArrayLike, order: int = MAX_ORDER, values: np.ndarray | None = None) -> np.ndarray:
        order = _check_order(order)
        tt = np.asarray(t, dtype=np.float64)
        out = np.empty((order + 1,) + self.coefficients.shape[:-1] + tt.shape)
        self._fill(tt, order, out, absolute=True)
        return out

    def _fill(self, t: np.ndarray, order: int, out: np.ndarray, absolute: bool = False) -> None:
        if t.ndim == 0 and self.coefficients.ndim == 1:  # one time, one polynomial: plain floats are faster
            tt = float(t)
            if not tt < self.horizon:
                out[...] = 0.0
                return
            sv = abs(tt / self.scale) if absolute else tt / self.scale
            for k in range(order + 1):
                acc = 0.0
                for c in reversed(self._lists[k]):
                    acc = acc * sv + (abs(c) if absolute else c)
                out[k] = acc
            return
        inside = t < self.horizon
        s = np.abs(t / self.scale) if absolute else t / self.scale
        tail = (1,) * t.ndim  # batch axes first, then the axes of t
        for k in range(order + 1):
            c = np.abs(self._ders[k]) if absolute else self._ders[k]
            batch, m = c.shape[:-1], c.shape[-1]
            cr = c.reshape(batch + tail + (m,))  # coefficients broadcast against (batch, t)
            out[k] = _horner(cr, s, inside, batch + t.shape)

    def derivative_along(self, t: ArrayLike, k: int, members: ArrayLike, absolute: bool = False) -> np.ndarray:
        """Derivative ``k`` of member ``members[r]`` at the times ``t[r]``, for every row r at once.

        Row r is the same float, element by element, as ``self.member(members[r]).derivatives(t[r], k)[k]``
        (or its :meth:`magnitudes` with ``absolute``): the same Horner steps on the same
        coefficients. Used to evaluate many members of a batch, each at its own times.

        Parameters
        ----------
        t : array_like, shape (R, K)
            Times of each row (at least one dimension: the scalar shortcut of one polynomial
            at one time is not taken).
        k : int
            Derivative order, 0..4.
        members : array_like of int, shape (R,)
            Flat index of the member of each row.
        absolute : bool
            The magnitudes of the terms instead of the derivative.

        Returns
        -------
        ndarray, shape (R, K)
        """
        k = _check_order(k)
        tt = np.asarray(t, dtype=np.float64)
        rows = np.asarray(members, dtype=int)
        c = self._ders[k].reshape(-1, self._ders[k].shape[-1])[rows]
        if absolute:
            c = np.abs(c)
        m = c.shape[-1]
        cr = c.reshape((len(rows),) + (1,) * (tt.ndim - 1) + (m,))
        inside = tt < self.horizon
        if tt.ndim == 2 and not inside.all():
            # Zero from the horizon on: Horner only on the columns where some row is before it
            # (elementwise, so the values there are the same floats).
            out = np.zeros(tt.shape)
            cols = np.flatnonzero(inside.any(axis=0))
            if len(cols):
                ts = tt[:, cols]
                s = np.abs(ts / self.scale) if absolute else ts / self.scale
                out[:, cols] = _horner(cr, s, inside[:, cols], ts.shape)
            return out
        s = np.abs(tt / self.scale) if absolute else tt / self.scale
        return _horner(cr, s, inside, tt.shape)

    def to_sympy(self) -> sympy.Expr:
        if self.coefficients.ndim != 1:
            raise ValueError("to_sympy needs a single (not batched) polynomial")
        TIME = time_symbol()
        s = TIME / sympy.Float(self.scale)
        poly = sympy.Add(*(sympy.Float(float(c)) * s**k for k, c in enumerate(self.coefficients)))
        return sympy.Piecewise((poly, TIME < self.horizon), (sympy.Integer(0), True))

    def _init_args(self) -> tuple[Any, ...]:
        return (self.coefficients.tolist(), self.horizon, self.scale)

    def __repr__(self) -> str:
        return f"TruncatedPolynomial(degree {self.coefficients.shape[-1] - 1}, horizon={self.horizon:g})"


def _horner(cr: np.ndarray, s: np.ndarray, inside: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Horner's rule on coefficients ``cr`` (last axis, ascending) at ``s``, zero where not ``inside``."""
    m = cr.shape[-1]
    acc = np.array(np.broadcast_to(cr[..., m - 1], shape))
    for j in range(m - 2, -1, -1):  # in place
        acc *= s
        acc += cr[..., j]
    return np.where(inside, acc, 0.0)


@dataclass(frozen=True)
class RestToRestPlan:
    """An admissible plan from a state to the origin (batched over leading axes).

    Attributes
    ----------
    xi1, xi2, xi3 : TruncatedPolynomial
        The three references.
    horizon : float
        Arrival time T.
    excursion : ndarray
        The excursion amplitude A chosen for each member.
    epsilon : ndarray
        Suggested regularisation of the planned sacrificed variable for each member:
        ``PLAN_EPSILON_FRACTION * max |xi1_ref''|`` on [0, T].
    """

    xi1: TruncatedPolynomial
    xi2: TruncatedPolynomial
    xi3: TruncatedPolynomial
    horizon: float
    excursion: np.ndarray
    epsilon: np.ndarray


def _P(T: float, power: int) -> np.ndarray:
    """(T - t)^power as ascending coefficients."""
    return npoly.polypow([T, -1.0], power)


def _integral(c: np.ndarray, T: float) -> float:
    """Integral of a polynomial over [0, T]."""
    return float(npoly.polyval(T, npoly.polyint(c)))


def _plan_one(x: np.ndarray, v: np.ndarray, T: float, A: float) -> tuple[np.ndarray, ...] | None:
    """Coefficients (xi1, xi2, xi3) of the plan with excursion A, or None if degenerate."""
    P5, P3 = _P(T, 5), _P(T, 3)
    c0 = x[0] / T**5
    c1 = (v[0] + 5.0 * x[0] / T) / T**5
    b_max = (2 * T / 7) ** 2 * (5 * T / 7) ** 5
    r1 = npoly.polyadd(npoly.polymul(P5, [c0, c1]), npoly.polymul(P5, [0.0, 0.0, A / b_max]))
    w = npoly.polyder(r1, 2)
    d0 = x[1] / T**3
    d1 = (v[1] + 3.0 * x[1] / T) / T**3
    q_p = npoly.polymul(P3, [d0, d1])
    phi2, phi3 = npoly.polymul(P3, [0, 0, 1.0]), npoly.polymul(P3, [0, 0, 0, 1.0])
    weight = [T, -1.0]  # (T - s), for the value of xi3_ref at T

    def functionals(q: np.ndarray) -> tuple[float, float]:
        f = npoly.polymul(q, w)
        return _integral(f, T), _integral(npoly.polymul(weight, f), T)

    i_p, j_p = functionals(q_p)
    i2, j2 = functionals(phi2)
    i3, j3 = functionals(phi3)
    matrix = np.array([[i2, i3], [j2, j3]])
    rhs = np.array([-v[2] - i_p, -x[2] - v[2] * T - j_p])
    scale = np.abs(matrix).max()
    if scale == 0.0:
        if np.abs(rhs).max() > 0.0:
            return None  # xi1 does not move but xi3 must
        d2 = d3 = 0.0
    else:
        if np.linalg.cond(matrix) > 1e12:
            return None
        d2, d3 = np.linalg.solve(matrix, rhs)
    q = npoly.polyadd(q_p, npoly.polyadd(d2 * phi2, d3 * phi3))
    r3 = npoly.polyadd([x[2], v[2]], npoly.polyint(npoly.polymul(q, w), 2))
    return r1, q, r3


def plan_rest_to_rest(xi0: ArrayLike, xi_dot0: ArrayLike, horizon: float,
                      excursion: float | None = None) -> RestToRestPlan:
    """Plan admissible references from ``(xi0, xi_dot0)`` to the origin, at rest at t = T.

    Parameters
    ----------
    xi0, xi_dot0 : array_like, shape (..., 3)
        Initial positions and velocities (leading batch axes allowed).
    horizon : float
        Arrival time T, seconds (> 0).
    excursion : float, optional
        Peak of the there-and-back xi1 motion. Default: chosen per member among multiples
        of sqrt(abs(xi3(0)) + T abs(xi3'(0))) to make max(abs(A), peak abs(xi2_ref))
        smallest: the xi3 displacement is the product of the xi1 and xi2 motions, so this
        balances them, and adds no excursion when xi1's own motion suffices.

    Returns
    -------
    RestToRestPlan

    Raises
    ------
    ValueError
        If no plan exists with the excursion asked for (e.g. ``excursion = 0`` while xi1
        neither moves nor must move but xi3 must).
    """
    T = float(horizon)
    if not T > 0:
        raise ValueError(f"horizon must be > 0, got {horizon!r}")
    x_all = np.asarray(xi0, dtype=float)
    v_all = np.asarray(xi_dot0, dtype=float)
    batch = np.broadcast_shapes(x_all.shape, v_all.shape)[:-1]
    x_all = np.broadcast_to(x_all, batch + (3,)).reshape(-1, 3)
    v_all = np.broadcast_to(v_all, batch + (3,)).reshape(-1, 3)
    # Plan in s = t / T on [0, 1]: velocities scale by T, and xi3'' = xi2 xi1'' is unchanged
    # (both sides scale by T^-2), so the plan in s is the plan in t.
    grid = np.linspace(0.0, 1.0, 401)
    coeffs: list[list[np.ndarray]] = [[], [], []]
    chosen, eps = [], []
    for x, v in zip(x_all, v_all):
        scale = np.sqrt(abs(x[2]) + T * abs(v[2]))
        amplitudes = [excursion] if excursion is not None else [f * scale for f in EXCURSION_FACTORS]
        best = None
        for A in amplitudes:
            plan = _plan_one(x, v * T, 1.0, float(A))
            if plan is None:
                continue
            cost = max(abs(float(A)), float(np.abs(npoly.polyval(grid, plan[1])).max()))
            if best is None or cost < best[0] * (1 - 1e-9):
                best = (cost, float(A), plan)
        if best is None:
            raise ValueError(
                f"no rest-to-rest plan from xi = {x.tolist()}, xi_dot = {v.tolist()} with excursion = {excursion}; "
                "leave plan.excursion unset (automatic) or give a non-zero one"
            )
        _, A, plan = best
        for store, c in zip(coeffs, plan):
            store.append(c)
        chosen.append(A)
        peak_u1 = float(np.abs(npoly.polyval(grid, npoly.polyder(plan[0], 2))).max()) / T**2
        eps.append(max(PLAN_EPSILON_FRACTION * peak_u1, MIN_EPSILON))

    def stack(items: list[np.ndarray]) -> np.ndarray:
        width = max(len(c) for c in items)
        out = np.zeros((len(items), width))
        for i, c in enumerate(items):
            out[i, : len(c)] = c
        return out.reshape(batch + (width,))

    refs = [TruncatedPolynomial(stack(c), T, scale=T) for c in coeffs]
    return RestToRestPlan(xi1=refs[0], xi2=refs[1], xi3=refs[2], horizon=T,
                          excursion=np.array(chosen).reshape(batch), epsilon=np.array(eps).reshape(batch))
