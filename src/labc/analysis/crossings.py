"""One crossing analysis for ``labc analyze``, every engine, the batch and the study.

A controller that divides by a signal (LABC: xi2_ez = N / D) is singular where the
denominator crosses zero while the numerator does not vanish. This module answers two
questions the same way for everyone who asks them:

1. **Where is the denominator zero?** :func:`find_zeros` scans a function (or sampled
   values) on a grid and reports every zero on the horizon exactly once:

   * ``crossing``: a sign change, refined by bracketing (Brent's method on the function,
     linear interpolation on samples). A bracket runs between two samples whose sign is
     *definite* (above the rounding level of the denominator there), so a sample that
     rounding set to zero cannot produce a second root of the same crossing;
   * ``tangency``: the denominator reaches its rounding level without changing sign (a
     touch), including between two grid samples (found by refining local minima of its
     magnitude, which also finds pairs of crossings closer than the grid);
   * ``interval``: the denominator stays at rounding level over three or more samples
     (e.g. a planned positioning at rest after its horizon, where D = 0 identically).

   Nothing is dropped for being small: a zero is a zero whatever the size of the
   denominator around it; only values inside the rounding level have no sign.

2. **Is that zero singular?** :func:`verdict` compares the numerator there with its own
   error (rounding, and the integrator's tolerance for a simulated run):

   * ``removable``: the numerator vanishes there by structure (it is identically zero,
     or the references start on the state so that N = xi2_ref D exactly);
   * ``undetermined``: the numerator is within its error of zero: floating point
     cannot tell whether the exact closed loop is singular;
   * ``singular``: the numerator is bounded away from zero: the ratio has a pole.

   A law with the unbounded ratio (the paper's N/D) cannot pass a singular zero:
   :func:`stops_run` says so, and every engine stops exactly there (it judges each zero it
   reaches with its own numerator), so ``labc analyze`` and ``labc run`` agree on where a
   run ends. At an undetermined zero the pole's residue is at the level of the errors: a
   run tries to pass it and, if the integrator cannot (the residue is real but tiny), stops
   there with the verdict ``undetermined`` said in its message; :func:`may_stop_run`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

#: Points of the scan of the denominator over the horizon (analyze, run and batch alike).
SCAN_POINTS = 40001
#: Safety factor on rounding (eps times the magnitude of the terms) and on integrator error.
ERROR_FACTOR = 100.0
#: A run of at least this many samples at rounding level is an interval, not a point.
INTERVAL_SAMPLES = 3

KINDS: tuple[str, ...] = ("crossing", "tangency", "interval")
VERDICTS: tuple[str, ...] = ("singular", "removable", "undetermined")

EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class Zero:
    """A zero of the denominator.

    Attributes
    ----------
    kind : str
        ``"crossing"``, ``"tangency"`` or ``"interval"``.
    time : float
        The zero (for an interval: its start), seconds.
    end : float
        Equal to ``time`` except for an interval (its end).
    slope : float
        Rate of change of the denominator at a crossing (NaN otherwise).
    noise : float
        Rounding level of the denominator there.
    numerator : float or None
        The numerator at the zero (filled in by whoever knows it).
    numerator_noise : float or None
        Its error there.
    verdict : str or None
        ``"singular"``, ``"removable"`` or ``"undetermined"`` (None until judged).
    """

    kind: str
    time: float
    end: float
    slope: float = float("nan")
    noise: float = 0.0
    numerator: float | None = None
    numerator_noise: float | None = None
    verdict: str | None = None

    @property
    def N(self) -> float | None:
        """The numerator at the zero (LABC's N)."""
        return self.numerator

    def judged(self, numerator: float | None, numerator_noise: float | None, structural: bool) -> "Zero":
        """This zero with the numerator there and its verdict."""
        return replace(self, numerator=numerator, numerator_noise=numerator_noise,
                       verdict=verdict(numerator, numerator_noise, structural))

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        out = {"kind": self.kind, "time": self.time, "N": self.numerator, "N_error": self.numerator_noise,
               "verdict": self.verdict, "singular": self.verdict == "singular",
               "D_rounding": self.noise}
        if self.kind == "interval":
            out["end"] = self.end
        if self.kind == "crossing":
            out["D_slope"] = self.slope
        return out


def verdict(numerator: float | None, numerator_noise: float | None, structural: bool) -> str:
    """``removable``, ``undetermined`` or ``singular`` for a zero with this numerator.

    Parameters
    ----------
    numerator : float or None
        The numerator at the zero (None or NaN: unknown, judged undetermined).
    numerator_noise : float or None
        Its error (rounding and integration).
    structural : bool
        True when the numerator vanishes at every zero of the denominator by structure.

    Returns
    -------
    str
    """
    if structural or numerator == 0.0:
        return "removable"
    if numerator is None or not np.isfinite(numerator):
        return "undetermined"
    if abs(numerator) <= (numerator_noise or 0.0):
        return "undetermined"
    return "singular"


def stops_run(zero: Zero, bounded: bool) -> bool:
    """True when a law whose ratio is unbounded (``bounded = False``) cannot pass this zero: it is singular."""
    return not bounded and zero.verdict == "singular"


def may_stop_run(zero: Zero, bounded: bool) -> bool:
    """True when a run may stop at this zero: singular, or undetermined (the residue is at error level)."""
    return not bounded and zero.verdict in ("singular", "undetermined")


def approach_window(value: float, slope: float, margin: float) -> float:
    """How far a zero may lie from a point where the denominator is ``value`` and changes at ``slope``.

    Four times the linear estimate of the distance to the zero (a tangency halves the
    slope's reach), plus ``margin``: used by every engine to decide whether something that
    ran away did so because it is approaching a zero of the denominator.
    """
    return 4.0 * abs(value) / max(abs(slope), 1e-300) + margin


def first_stop(zeros: list[Zero], bounded: bool) -> Zero | None:
    """The first zero that stops a run (None when the run passes all of them)."""
    return next((z for z in zeros if stops_run(z, bounded)), None)


def find_zeros(
    t: np.ndarray,
    values: np.ndarray,
    noise: np.ndarray,
    func: Callable[[float], float] | None = None,
    noise_func: Callable[[float], float] | None = None,
    vector_func: Callable[[np.ndarray], np.ndarray] | None = None,
) -> list[Zero]:
    """Every zero of a function on the grid ``t``, each once, none dropped for being small.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Ascending times.
    values : ndarray, shape (n,)
        The function at ``t``.
    noise : ndarray, shape (n,) or float
        Its rounding level at ``t``: values within it have no definite sign.
    func : callable, optional
        The function itself, ``func(s) -> float``: crossings are refined by Brent's method
        and near-tangencies between samples are found. Without it (sampled data) the
        crossing time is linearly interpolated between the bracketing samples.
    noise_func : callable, optional
        The rounding level at any time (default: interpolated from ``noise``).
    vector_func : callable, optional
        The function on an array of times: then all crossings are refined together, by
        bisection to the same precision as Brent's method (1e-14 s plus 4 eps relative).

    Returns
    -------
    list of Zero
        Ascending in time.
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float)
    nz = np.broadcast_to(np.asarray(noise, dtype=float), v.shape)
    n = len(t)
    if n == 0:
        return []
    finite = np.isfinite(v)
    definite = finite & (np.abs(v) > nz)
    sign = np.where(definite, np.sign(v), 0.0)
    if noise_func is None:
        def noise_func(s: float) -> float:
            return float(np.interp(s, t, nz))
    zeros: list[Zero] = []
    brackets: list[tuple[int, int]] = []
    refine = func if vector_func is None else None
    idx = np.flatnonzero(definite)
    if len(idx) == 0:
        # At rounding level (or undefined) everywhere: one interval over the whole grid.
        return [Zero("interval", float(t[0]), float(t[-1]), noise=float(np.max(nz)))]

    def quiet_run(a: int, b: int) -> None:
        """Samples a..b (inclusive) are at rounding level, between definite samples (or the ends)."""
        left = sign[a - 1] if a > 0 else 0.0
        right = sign[b + 1] if b + 1 < n else 0.0
        length = b - a + 1
        if length >= INTERVAL_SAMPLES:
            zeros.append(Zero("interval", float(t[a]), float(t[b]), noise=float(np.max(nz[a:b + 1]))))
        elif left != 0.0 and right != 0.0 and left != right:
            if vector_func is not None:
                brackets.append((a - 1, b + 1))
            else:
                zeros.append(_crossing(t, v, nz, a - 1, b + 1, refine, noise_func))
        else:
            k = a + int(np.argmin(np.abs(np.where(finite[a:b + 1], v[a:b + 1], 0.0))))
            zeros.append(Zero("tangency", float(t[k]), float(t[k]), noise=float(nz[k])))

    if idx[0] > 0:
        quiet_run(0, int(idx[0]) - 1)
    a_all, b_all = idx[:-1], idx[1:]
    interesting = (b_all > a_all + 1) | (sign[a_all] != sign[b_all])  # a quiet run, or a sign change
    for a, b in zip(a_all[interesting], b_all[interesting]):
        a, b = int(a), int(b)
        if b > a + 1:
            quiet_run(a + 1, b - 1)
        elif vector_func is not None:
            brackets.append((a, b))
        else:
            zeros.append(_crossing(t, v, nz, a, b, refine, noise_func))
    if idx[-1] < n - 1:
        quiet_run(int(idx[-1]) + 1, n - 1)
    if brackets:
        zeros += _crossings_together(t, v, brackets, vector_func, noise_func)
    if func is not None:
        zeros += _hidden_zeros(t, v, nz, sign, func, noise_func)
    zeros.sort(key=lambda z: z.time)
    return _merged(zeros, t)


def _crossing(t: np.ndarray, v: np.ndarray, nz: np.ndarray, a: int, b: int,
              func: Callable[[float], float] | None, noise_func: Callable[[float], float]) -> Zero:
    """The sign change between definite samples a < b."""
    ta, tb, va, vb = float(t[a]), float(t[b]), float(v[a]), float(v[b])
    slope = (vb - va) / (tb - ta)
    if func is None:
        time = ta + va / (va - vb) * (tb - ta)
    else:
        from scipy.optimize import brentq  # here: a run without zeros never imports scipy.optimize

        try:
            time = float(brentq(func, ta, tb, xtol=1e-14, rtol=4 * EPS, maxiter=200))
        except (ValueError, RuntimeError):  # the function disagrees with its samples: keep the secant root
            time = ta + va / (va - vb) * (tb - ta)
    return Zero("crossing", time, time, slope=slope, noise=float(noise_func(time)))


def _crossings_together(t: np.ndarray, v: np.ndarray, brackets: list[tuple[int, int]],
                        vector_func: Callable[[np.ndarray], np.ndarray],
                        noise_func: Callable[[float], float]) -> list[Zero]:
    """Refine every bracketing pair of samples at once, by bisection on the function."""
    ia = np.array([a for a, _ in brackets])
    ib = np.array([b for _, b in brackets])
    lo, hi = t[ia].astype(float), t[ib].astype(float)
    f_lo = v[ia].astype(float)
    slope = (v[ib] - v[ia]) / (t[ib] - t[ia])
    for _ in range(200):
        width = hi - lo
        todo = width > 2e-14 + 8 * EPS * np.maximum(np.abs(lo), np.abs(hi))
        if not todo.any():
            break
        mid = 0.5 * (lo + hi)
        with np.errstate(all="ignore"):
            f_mid = np.asarray(vector_func(mid), dtype=float)
        same = np.sign(f_mid) == np.sign(f_lo)
        move_lo = todo & same & (f_mid != 0)
        move_hi = todo & ~same
        lo = np.where(move_lo, mid, lo)
        f_lo = np.where(move_lo, f_mid, f_lo)
        hi = np.where(move_hi, mid, hi)
        exact = todo & (f_mid == 0)
        lo, hi = np.where(exact, mid, lo), np.where(exact, mid, hi)
    roots = 0.5 * (lo + hi)
    return [Zero("crossing", float(r), float(r), slope=float(k), noise=float(noise_func(float(r))))
            for r, k in zip(roots, slope)]


def _hidden_zeros(t: np.ndarray, v: np.ndarray, nz: np.ndarray, sign: np.ndarray, func: Callable[[float], float],
                  noise_func: Callable[[float], float]) -> list[Zero]:
    """Zeros between samples of equal sign: a touch, or two crossings closer than the grid."""
    out: list[Zero] = []
    s = sign[1:-1]
    mag = np.abs(v)
    candidates = np.flatnonzero((s != 0) & (sign[:-2] == s) & (sign[2:] == s)
                                & (mag[1:-1] < mag[:-2]) & (mag[1:-1] <= mag[2:])) + 1
    for i in candidates:
        # A parabola through the three samples: look closer only if it reaches the rounding level.
        t0, t1, t2 = t[i - 1], t[i], t[i + 1]
        y0, y1, y2 = sign[i] * v[i - 1], sign[i] * v[i], sign[i] * v[i + 1]
        denom = (t0 - t1) * (t0 - t2) * (t1 - t2)
        A = (t2 * (y1 - y0) + t1 * (y0 - y2) + t0 * (y2 - y1)) / denom
        if not A > 0:
            continue
        B = (t2 * t2 * (y0 - y1) + t1 * t1 * (y2 - y0) + t0 * t0 * (y1 - y2)) / denom
        vertex = -B / (2 * A)
        low = y1 - A * (t1 - vertex) ** 2 if t0 < vertex < t2 else y1
        if low > 4 * max(nz[i - 1], nz[i], nz[i + 1]):
            continue
        from scipy.optimize import brentq, minimize_scalar

        sgn = float(sign[i])
        res = minimize_scalar(lambda q, sgn=sgn: sgn * func(q), bounds=(float(t0), float(t2)), method="bounded",
                              options={"xatol": 1e-13 * max(1.0, abs(float(t1)))})
        tm, vm = float(res.x), float(sgn * func(float(res.x)))
        if vm < -noise_func(tm):
            for lo, hi in ((float(t0), tm), (tm, float(t2))):
                try:
                    root = float(brentq(func, lo, hi, xtol=1e-14, rtol=4 * EPS, maxiter=200))
                except (ValueError, RuntimeError):
                    continue
                out.append(Zero("crossing", root, root, slope=float("nan"), noise=float(noise_func(root))))
        elif vm <= noise_func(tm):
            out.append(Zero("tangency", tm, tm, noise=float(noise_func(tm))))
    return out


def _merged(zeros: list[Zero], t: np.ndarray) -> list[Zero]:
    """Drop repeats closer than a millionth of the grid step (one zero, reported once)."""
    if len(zeros) < 2:
        return zeros
    step = float(np.min(np.diff(t))) if len(t) > 1 else 1.0
    out = [zeros[0]]
    for z in zeros[1:]:
        last = out[-1]
        if z.time - last.end <= 1e-6 * step and z.kind == last.kind:
            continue
        out.append(z)
    return out


@dataclass(frozen=True)
class DenominatorTrajectory:
    """The denominator along the closed loop as a function of time, known before simulating.

    Attributes
    ----------
    parts : callable
        ``parts(t) -> (value, noise)`` for an array of times: the denominator and its
        rounding level there, computed together.
    t0, t1 : float
        Interval on which it is valid.
    """

    parts: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    t0: float
    t1: float

    def value(self, t: np.ndarray) -> np.ndarray:
        """The denominator at the times ``t``."""
        return self.parts(t)[0]

    def noise(self, t: np.ndarray) -> np.ndarray:
        """Its rounding level at the times ``t``."""
        return self.parts(t)[1]

    def zeros(self, points: int = SCAN_POINTS) -> list[Zero]:
        """Every zero on ``[t0, t1]`` (:func:`find_zeros` on a grid of ``points``)."""
        t = np.linspace(self.t0, self.t1, points)
        with np.errstate(all="ignore"):
            values, noise = self.parts(t)

        def scalar(s: float) -> float:
            with np.errstate(all="ignore"):
                return float(self.value(np.array([s]))[0])

        def scalar_noise(s: float) -> float:
            return float(self.noise(np.array([s]))[0])

        return find_zeros(t, values, noise, scalar, scalar_noise, vector_func=self.value)
