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

#: Relative regularisation of the planned sacrificed variable: eps = this * max abs(xi1_ref'').
PLAN_EPSILON_FRACTION = 0.3
#: Floor of the suggested regularisation (a plan that does not move at all).
MIN_EPSILON = 1e-12
#: Excursion amplitudes tried, in units of sqrt(abs(xi3(0)) + T abs(xi3'(0))).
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


# --- Batched polynomial arithmetic, float for float that of numpy.polynomial ----------------------
#
# A batch of polynomials is a pair (c, n): coefficients c of shape (R, W) and lengths n of shape
# (R,), row r being the series c[r, :n[r]] and every entry from n[r] on exactly +0.0. numpy's
# polynomial functions trim trailing zeros (so the length of a series depends on its values), and
# np.convolve adds the terms of an output in an order that depends on the two lengths, so the
# functions below follow the lengths row by row: they reproduce the very floating-point operations
# (same operands, same order, same signs of zero) of polyadd, polymul, polyder, polyint and polyval
# on each row. Horner's rule on a row padded with +0.0 gives the same floats as on the row itself
# (the padded steps compute +0.0 and the first real step c[n-1] + 0.0 * x is polyval's first step).


def _trim(c: np.ndarray, n: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``polyutils.trimseq`` on every row: drop trailing zeros (of either sign), keep at least one.

    ``n``: the lengths before trimming (default: the full width); entries beyond are +0.0.
    """
    R, W = c.shape
    nonzero = c != 0  # NaN counts as non-zero, as in trimseq; the +0.0 padding does not
    m = np.where(nonzero.any(axis=1), W - np.argmax(nonzero[:, ::-1], axis=1), 1)
    width = int(m.max(initial=1))
    if n is not None and width == W and np.array_equal(m, n):
        return c, n  # nothing to trim (the usual case: no trailing zero)
    out = np.where(np.arange(width) < m[:, None], c[:, :width], 0.0)  # +0.0 beyond the length
    return out, m


def _add(a: np.ndarray, na: np.ndarray, b: np.ndarray, nb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``npoly.polyadd`` row by row: the longer series keeps its own coefficients beyond the shorter."""
    a, na = _trim(a, na)  # as_series trims both
    b, nb = _trim(b, nb)
    W = max(a.shape[1], b.shape[1])
    a = np.pad(a, ((0, 0), (0, W - a.shape[1])))
    b = np.pad(b, ((0, 0), (0, W - b.shape[1])))
    idx = np.arange(W)[None, :]
    longer = np.where((na > nb)[:, None], a, b)  # pu._add: the first wins only when strictly longer
    out = np.where(idx < np.minimum(na, nb)[:, None], a + b, longer)
    return _trim(out, np.maximum(na, nb))


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``DOUBLE_dot`` (numpy's inner product of two strided vectors, BLAS ddot when available) per row.

    A (1, n) @ (n, 1) matmul calls the very function np.convolve calls for each output on the edges,
    with contiguous rows, so each row gets the same floats whatever the BLAS does (e.g. fused
    multiply-adds in OpenBLAS' short-vector loop).
    """
    R, n = x.shape
    if R == 0:
        return np.zeros(0)
    return np.matmul(np.ascontiguousarray(x)[:, None, :], np.ascontiguousarray(y)[:, :, None]).reshape(R)


def _convolve(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``np.convolve(a[r], v[r])`` for every row r, all rows of ``a`` (and of ``v``) of one length.

    np.convolve is ``correlate(a, v[::-1], 'full')`` with the longer series first;
    ``_pyarray_correlate`` computes the n2 - 1 outputs at each end with DOUBLE_dot on the
    overlapping parts, and the middle ones with ``small_correlate`` (kernels of up to 11
    terms): ``s = 0; s += a[i + j] * vrev[j]`` for j ascending, separately rounded.
    """
    if v.shape[1] > a.shape[1]:
        a, v = v, a
    R, n1 = a.shape
    n2 = v.shape[1]
    a = np.ascontiguousarray(a)
    vrev = np.ascontiguousarray(v[:, ::-1])
    out = np.empty((R, n1 + n2 - 1))
    for k in range(n2 - 1):  # left end: a[0..k] . vrev[n2-1-k..n2-1]
        out[:, k] = _dot(a[:, : k + 1], vrev[:, n2 - 1 - k:])
    middle = n1 - n2 + 1
    if n2 <= 11:
        s = np.zeros((R, middle))
        for j in range(n2):
            s += a[:, j: j + middle] * vrev[:, j: j + 1]
        out[:, n2 - 1: n1] = s
    else:
        for i in range(middle):
            out[:, n2 - 1 + i] = _dot(a[:, i: i + n2], vrev)
    for r in range(n2 - 1):  # right end: a[n1-n2+1+r..n1-1] . vrev[0..n2-2-r]
        out[:, n1 + r] = _dot(a[:, n1 - n2 + 1 + r:], vrev[:, : n2 - 1 - r])
    return out


def _mul(a: np.ndarray, na: np.ndarray, b: np.ndarray, nb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``npoly.polymul`` row by row: trimmed operands, np.convolve on each pair of lengths, trimmed."""
    a, na = _trim(a, na)
    b, nb = _trim(b, nb)
    R = a.shape[0]
    out = np.zeros((R, a.shape[1] + b.shape[1] - 1))
    lengths = na * (b.shape[1] + 1) + nb
    for key in np.unique(lengths):  # rows with the same pair of lengths: the same operation order
        rows = np.flatnonzero(lengths == key)
        la, lb = int(na[rows[0]]), int(nb[rows[0]])
        out[rows, : la + lb - 1] = _convolve(a[rows, :la], b[rows, :lb])
    return _trim(out, na + nb - 1)


def _der2(c: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``npoly.polyder(c, 2)`` row by row (not trimmed): ``j * (j + 1) * c`` as two rounded steps."""
    R, W = c.shape
    if W < 3:
        c = np.pad(c, ((0, 0), (0, 3 - W)))
        W = 3
    first = c[:, 1:] * np.arange(1, W)  # der[j - 1] = j * c[j]
    second = first[:, 1:] * np.arange(1, W - 1)
    short = n <= 2  # polyder: c[:1] * 0 when the order is at least the length
    second[short] = 0.0
    second[short, 0] = c[short, 0] * 0
    return second, np.where(short, 1, n - 2)


def _polyval(x: float | np.ndarray, c: np.ndarray) -> np.ndarray:
    """``npoly.polyval(x, c[r])`` for every row r: ``c0 = c[-1] + x * 0``, then ``c[-i] + c0 * x``.

    ``x`` is a float (result shape (R,)) or a 1-D grid (result shape (R, len(x))).
    """
    xs = np.asarray(x, dtype=np.float64)
    cols = c[:, :, None] if xs.ndim else c
    acc = cols[:, -1] + xs * 0
    for i in range(c.shape[1] - 2, -1, -1):
        acc *= xs
        acc += cols[:, i]
    return acc


def _int(c: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``npoly.polyint(c)`` row by row (one integration, constant 0 at lower bound 0, not trimmed)."""
    R, W = c.shape
    tmp = np.zeros((R, W + 1))
    tmp[:, 1] = c[:, 0]
    tmp[:, 2:] = c[:, 1:] / np.arange(2, W + 1)  # tmp[j + 1] = c[j] / (j + 1)
    tmp[:, 0] = c[:, 0] * 0
    tmp[:, 0] += 0 - _polyval(0.0, tmp)  # tmp[0] += k - polyval(lbnd, tmp)
    lone_zero = (n == 1) & (c[:, 0] == 0)  # polyint: c[0] += k, the length stays 1
    tmp[lone_zero] = 0.0
    tmp[lone_zero, 0] = c[lone_zero, 0] + 0
    return tmp, np.where(lone_zero, 1, n + 1)


def _integral(c: np.ndarray, n: np.ndarray, T: float) -> np.ndarray:
    """``float(npoly.polyval(T, npoly.polyint(c)))`` per row: the integral over [0, T]."""
    return _polyval(T, _int(c, n)[0])


def _rows(*columns: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """A batch of series from per-row (or constant) coefficients, lengths before trimming."""
    cols = np.broadcast_arrays(*[np.asarray(col, dtype=np.float64) for col in columns])
    c = np.stack(cols, axis=-1).reshape(-1, len(columns))
    return c, np.full(c.shape[0], len(columns))


def _constant(c: np.ndarray, R: int) -> tuple[np.ndarray, np.ndarray]:
    """The same series on R rows."""
    return np.broadcast_to(c, (R, len(c))), np.full(R, len(c))


def _guarded(fn: Any, args: np.ndarray, finite: np.ndarray,
             shape: tuple[int, ...] = ()) -> tuple[np.ndarray, dict[int, Exception]]:
    """``fn`` of the rows of ``args``: the finite rows at once, the others one by one.

    numpy.linalg raises for a whole stack when one matrix fails (e.g. 'SVD did not converge'
    on NaN); a failure is only possible with non-finite data, so those rows go one at a time
    and their LinAlgError is returned under the row, to be raised where the member-by-member
    loop would have raised it. Rows that raised get NaN.
    """
    out = np.full((len(args),) + shape, np.nan)
    failures: dict[int, Exception] = {}
    good = np.flatnonzero(finite)
    if len(good):
        out[good] = fn(args[good])
    for r in np.flatnonzero(~finite):
        try:
            out[r] = fn(args[r: r + 1])[0]
        except np.linalg.LinAlgError as err:
            failures[int(r)] = err
    return out, failures


def _solve(system: np.ndarray) -> np.ndarray:
    """``np.linalg.solve`` of each (2, 3) row ``[matrix | rhs]``: LAPACK gesv, as for one system."""
    return np.linalg.solve(system[:, :, :2], system[:, :, 2:])[:, :, 0]


def _plan_rows(x: np.ndarray, v: np.ndarray, T: float, A: np.ndarray) -> dict[str, Any]:
    """The plans with excursions ``A`` from the rows of ``x``, ``v`` (shape (R, 3)), all at once.

    Row r is the plan of (x[r], v[r], A[r]): the same floats as a computation of that row alone
    with numpy.polynomial (see the helpers above).

    Returns
    -------
    dict
        ``r1``, ``q``, ``r3``, ``w``: (coefficients, lengths) of xi1, xi2, xi3 and xi1'' (in s);
        ``ok``: whether a plan exists (False: degenerate); ``failures``: row -> LinAlgError
        raised for that row (non-finite data).
    """
    R = x.shape[0]
    P5, P3 = _P(T, 5), _P(T, 3)
    c0 = x[:, 0] / T**5
    c1 = (v[:, 0] + 5.0 * x[:, 0] / T) / T**5
    b_max = (2 * T / 7) ** 2 * (5 * T / 7) ** 5
    p5 = _constant(P5, R)
    r1 = _add(*_mul(*p5, *_rows(c0, c1)), *_mul(*p5, *_rows(0.0, 0.0, A / b_max)))
    w = _der2(*r1)
    d0 = x[:, 1] / T**3
    d1 = (v[:, 1] + 3.0 * x[:, 1] / T) / T**3
    p3 = _constant(P3, R)
    q_p = _mul(*p3, *_rows(d0, d1))
    phi2, phi3 = npoly.polymul(P3, [0, 0, 1.0]), npoly.polymul(P3, [0, 0, 0, 1.0])
    weight = _constant(np.array([T, -1.0]), R)  # (T - s), for the value of xi3_ref at T

    def functionals(q: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        f = _mul(*q, *w)
        return _integral(*f, T), _integral(*_mul(*weight, *f), T)

    i_p, j_p = functionals(q_p)
    i2, j2 = functionals(_constant(phi2, R))
    i3, j3 = functionals(_constant(phi3, R))
    matrix = np.stack([np.stack([i2, i3], axis=-1), np.stack([j2, j3], axis=-1)], axis=-2)
    rhs = np.stack([-v[:, 2] - i_p, -x[:, 2] - v[:, 2] * T - j_p], axis=-1)
    scale = np.abs(matrix).max(axis=(1, 2), initial=-np.inf)
    still = scale == 0.0  # xi1 does not move: feasible only if xi3 need not move either
    moving = ~still
    # cond and solve as the per-member code calls them: cond only where xi1 moves, solve only
    # where the system is well conditioned.
    where = np.flatnonzero(moving)
    cond = np.full(R, np.nan)
    cond[where], fails = _guarded(np.linalg.cond, matrix[where], np.isfinite(matrix[where]).all(axis=(1, 2)))
    failures = {int(where[r]): err for r, err in fails.items()}
    ok = np.where(still, ~(np.abs(rhs).max(axis=1, initial=-np.inf) > 0.0), ~(cond > 1e12))
    ok[list(failures)] = False
    where = np.flatnonzero(moving & ok)
    system = np.concatenate([matrix[where], rhs[where][:, :, None]], axis=2)
    d = np.zeros((R, 2))
    d[where], fails = _guarded(_solve, system, np.isfinite(system).all(axis=(1, 2)), (2,))
    failures.update({int(where[r]): err for r, err in fails.items()})
    ok[list(failures)] = False
    d2, d3 = d[:, :1], d[:, 1:]
    q = _add(*q_p, *_add(d2 * phi2, np.full(R, len(phi2)), d3 * phi3, np.full(R, len(phi3))))
    r3 = _add(*_rows(x[:, 2], v[:, 2]), *_int(*_int(*_mul(*q, *w))))
    return {"r1": r1, "q": q, "r3": r3, "w": w, "ok": ok, "failures": failures}


def _grid_peak(c: np.ndarray, grid: np.ndarray, chunk: int = 128) -> np.ndarray:
    """``np.abs(npoly.polyval(grid, c[r])).max()`` for every row r (in chunks that stay in cache)."""
    out = np.empty(c.shape[0])
    for start in range(0, c.shape[0], chunk):
        block = c[start: start + chunk]
        out[start: start + chunk] = np.abs(_polyval(grid, block)).max(axis=1)
    return out


def plan_rest_to_rest(xi0: ArrayLike, xi_dot0: ArrayLike, horizon: float,
                      excursion: float | None = None) -> RestToRestPlan:
    """Plan admissible references from ``(xi0, xi_dot0)`` to the origin, at rest at t = T.

    All members (and all candidate excursions) are planned at once, with NumPy on arrays of
    coefficients; every float is the one numpy.polynomial gives member by member (the
    helpers above reproduce its order of operations), so a batch of one is the plan of
    that member, and a member's plan does not depend on the batch it is in.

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
    B = x_all.shape[0]
    # Plan in s = t / T on [0, 1]: velocities scale by T, and xi3'' = xi2 xi1'' is unchanged
    # (both sides scale by T^-2), so the plan in s is the plan in t.
    grid = np.linspace(0.0, 1.0, 401)
    if excursion is not None:
        amplitudes = np.full((B, 1), float(excursion))
    else:
        scale = np.sqrt(np.abs(x_all[:, 2]) + T * np.abs(v_all[:, 2]))
        amplitudes = np.array(EXCURSION_FACTORS)[None, :] * scale[:, None]
    K = amplitudes.shape[1]
    # Row i * K + k: member i with its k-th candidate excursion.
    rows = _plan_rows(np.repeat(x_all, K, axis=0), np.repeat(v_all * T, K, axis=0), 1.0, amplitudes.reshape(-1))
    ok = rows["ok"].reshape(B, K)
    q = rows["q"][0]
    q = q.reshape(B, K, q.shape[-1])
    size = np.abs(amplitudes)
    # The first candidate, then each one clearly cheaper than the best so far. The peak of
    # xi2_ref (a Horner on the grid, most of the work) is only evaluated for the candidates
    # that could be taken: cost = max(|A|, peak) >= |A| cannot be cheaper when |A| alone is not.
    best = np.full(B, -1)
    best_cost = np.zeros(B)
    for k in range(K):
        threshold = best_cost * (1 - 1e-9)
        open_ = ok[:, k] & ~((best >= 0) & (size[:, k] >= threshold))
        rows_k = np.flatnonzero(open_)
        peak = _grid_peak(q[rows_k, k], grid)
        cost = np.where(peak > size[rows_k, k], peak, size[rows_k, k])  # max(abs(A), peak), as Python's max
        take = (best[rows_k] < 0) | (cost < threshold[rows_k])
        best[rows_k[take]] = k
        best_cost[rows_k[take]] = cost[take]
    # The member-by-member loop stops at the first member without a plan (or whose data made
    # numpy raise): the same error, from the same member.
    failed = best < 0
    raised = np.zeros(B, dtype=bool)
    for r in rows["failures"]:
        raised[r // K] = True
    stop = np.flatnonzero(failed | raised)
    if len(stop):
        i = int(stop[0])
        for k in range(K):
            if i * K + k in rows["failures"]:
                raise rows["failures"][i * K + k]
        raise ValueError(
            f"no rest-to-rest plan from xi = {x_all[i].tolist()}, xi_dot = {v_all[i].tolist()} with excursion = "
            f"{excursion}; leave plan.excursion unset (automatic) or give a non-zero one"
        )
    chosen = np.arange(B) * K + best
    w, _ = rows["w"]
    peak_u1 = _grid_peak(w[chosen], grid) / T**2
    eps = PLAN_EPSILON_FRACTION * peak_u1
    eps = np.where(MIN_EPSILON > eps, MIN_EPSILON, eps)  # max(eps, MIN_EPSILON), as Python's max

    def stack(key: str) -> np.ndarray:
        c, n = rows[key]
        width = max(n[chosen].tolist())  # the longest member's series, the others padded with 0.0
        return c[chosen, :width].reshape(batch + (width,))

    refs = [TruncatedPolynomial(stack(key), T, scale=T) for key in ("r1", "q", "r3")]
    return RestToRestPlan(xi1=refs[0], xi2=refs[1], xi3=refs[2], horizon=T,
                          excursion=amplitudes[np.arange(B), best].reshape(batch), epsilon=eps.reshape(batch))
