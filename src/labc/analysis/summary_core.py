"""The summary metrics' arithmetic, one row at a time, written once for every engine.

:func:`summary_row` folds one output row of one run into that run's accumulator. It uses
plain arithmetic and comparisons on the elements of two 1-D float arrays, so Numba compiles
it as it stands (``register_jitable``: compiled into the kernels that call it, in
:mod:`labc.compiled.summary` and the compiled batch engine): :class:`labc.analysis.metrics.RunSummary`
(single runs, the python batch engine) and the compiled batch engine both call the
compiled function, and there is no second copy of a metric to drift.

Layout, for ``E`` errors, ``G`` targets, ``P`` peak signals and ``M`` minimum signals:

* a **row** is ``[errors (E), targets (G), peaks (P), minima (M)]``, the signals' values;
* an **accumulator** is ``[E x (peak, time, pending, final), (peak, time, pending) of the
  targets' settling, G finals, P peaks, M minima, t_end, samples]``
  (:func:`accumulator_size`, :func:`new_accumulator`).

The rules are those stated in :mod:`labc.analysis.metrics`: an error's settling band is
``max(fraction x running peak, floor)``; the targets' band is the tolerance; non-finite
values count as above every band and are left out of peaks and minima.
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

#: Accumulator slots per error: its peak, settling time, pending flag and final value.
PER_ERROR = 4
#: Slots of the targets' settling tracker: peak, time, pending.
TARGET_SETTLING = 3


def accumulator_size(n_errors: int, n_targets: int, n_peaks: int, n_minima: int) -> int:
    """Length of one run's accumulator."""
    return PER_ERROR * n_errors + TARGET_SETTLING + n_targets + n_peaks + n_minima + 2


def new_accumulator(shape: tuple[int, ...], n_errors: int, n_targets: int, n_peaks: int,
                    n_minima: int) -> np.ndarray:
    """Accumulators of runs that have seen no row yet, shape ``shape + (size,)``."""
    acc = np.zeros(tuple(shape) + (accumulator_size(n_errors, n_targets, n_peaks, n_minima),))
    for j in range(n_errors):
        acc[..., PER_ERROR * j + 1] = np.nan  # no settling time yet
        acc[..., PER_ERROR * j + 2] = 1.0  # pending: waiting for the row after the last one above
        acc[..., PER_ERROR * j + 3] = np.nan  # no final value yet
    s = PER_ERROR * n_errors
    acc[..., s + 1], acc[..., s + 2] = np.nan, 1.0
    acc[..., s + TARGET_SETTLING:s + TARGET_SETTLING + n_targets] = np.nan
    m0 = s + TARGET_SETTLING + n_targets + n_peaks
    acc[..., m0:m0 + n_minima] = np.inf
    acc[..., -2] = np.nan  # t_end
    return acc


@register_jitable
def _settle(acc, i, t, m, fraction, floor):
    """One row of a settling tracker at ``acc[i:i + 3]`` (peak, time, pending) with magnitude ``m``."""
    finite = math.isfinite(m)
    peak = acc[i]
    if finite and m > peak:
        peak = m
    band = fraction * peak
    if band < floor:
        band = floor
    above = (not finite) or m >= band
    if (not above) and acc[i + 2] > 0.5:
        acc[i + 1] = t
    acc[i + 2] = 1.0 if above else 0.0
    acc[i] = peak


@register_jitable
def summary_row(acc, t, row, n_errors, n_targets, n_peaks, n_minima, fraction, floor, tolerance):
    """Fold the row ``row`` at time ``t`` into the accumulator ``acc`` (both 1-D float arrays).

    Parameters
    ----------
    acc : ndarray
        The run's accumulator (see the module docstring), updated in place.
    t : float
        Time of the row.
    row : ndarray
        Signal values in the row layout.
    n_errors, n_targets, n_peaks, n_minima : int
        How many signals of each kind the row holds.
    fraction, floor : float
        An error's settling band: ``max(fraction x peak, floor)``.
    tolerance : float
        The targets' settling band.
    """
    for j in range(n_errors):
        v = row[j]
        _settle(acc, PER_ERROR * j, t, abs(v), fraction, floor)
        acc[PER_ERROR * j + 3] = v
    s = PER_ERROR * n_errors
    if n_targets > 0:
        worst = 0.0
        nan = False
        for j in range(n_targets):
            a = abs(row[n_errors + j])
            if a != a:
                nan = True
            elif a > worst:
                worst = a
            acc[s + TARGET_SETTLING + j] = row[n_errors + j]
        _settle(acc, s, t, math.nan if nan else worst, 0.0, tolerance)
    p0 = s + TARGET_SETTLING + n_targets
    r0 = n_errors + n_targets
    for j in range(n_peaks):
        a = abs(row[r0 + j])
        if math.isfinite(a) and a > acc[p0 + j]:
            acc[p0 + j] = a
    m0 = p0 + n_peaks
    for j in range(n_minima):
        a = abs(row[r0 + n_peaks + j])
        if math.isfinite(a) and a < acc[m0 + j]:
            acc[m0 + j] = a
    acc[m0 + n_minima] = t
    acc[m0 + n_minima + 1] += 1.0
