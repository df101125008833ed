"""The summary metrics' row rule (:mod:`labc.analysis.summary_core`), compiled.

:func:`summary_rows` is what :class:`labc.analysis.metrics.RunSummary` calls for every chunk
of rows, and :func:`~labc.analysis.summary_core.summary_row` (compiled into its kernel) what the
compiled batch engine calls after every step: the same rule either way.
"""

from __future__ import annotations

import numba

from labc.analysis.summary_core import summary_row

_jit = numba.njit(cache=True, error_model="numpy")


@_jit
def summary_rows(acc, t, rows, active, n_errors, n_targets, n_peaks, n_minima, fraction, floor, tolerance):
    """Fold rows ``rows[k, member, signal]`` at times ``t[k, member]`` into ``acc[member]``, active members only."""
    for b in range(acc.shape[0]):
        if active[b]:
            for k in range(t.shape[0]):
                summary_row(acc[b], t[k, b], rows[k, b], n_errors, n_targets, n_peaks, n_minima, fraction,
                                floor, tolerance)
