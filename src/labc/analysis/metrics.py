"""Summary metrics of runs, reduced while stepping: one code path for single runs and batches.

:class:`RunSummary` takes the signals of a run in chunks of rows (all rows at once for a
single run, one row per step for a batch, whose members form the trailing axes) and keeps
only what the metrics need, so thousands of runs fit in memory and a batch's verdicts are
computed by exactly the code that computes a single run's.

Definitions (``docs/cli.md`` repeats them):

* **settling time of an error** ``e``: the first output time after which ``abs(e)`` stays
  below ``SETTLING_FRACTION`` (2 %) of its largest value over the run, the classical
  2 % band. An error that starts at 1e-3 and decays settles when it is below 2e-5, not at
  the first sample. Errors that never exceed ``SETTLING_FLOOR_FRACTION`` (a thousandth) of
  ``tolerance`` are settled from the start: below that they are integration noise.
* **settling time** (of the run): the first output time after which every target error
  (the tracking errors; for positioning, xi1, xi2, xi3: the distance to the origin) stays
  below ``tolerance`` (1e-3): the absolute criterion of the study.
* **converged**: the run completed and every target error is below ``tolerance`` at the end.

The peak tracking is exact: the last time ``abs(e)`` is at or above 2 % of the running
peak equals the last time it is at or above 2 % of the final peak, because the final peak
itself is such a time and the two criteria coincide after it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from labc.analysis import summary_core as core

#: Settling band of each error, relative to its peak over the run.
SETTLING_FRACTION = 0.02
#: Errors that never exceed this fraction of the tolerance are settled from the start (noise).
SETTLING_FLOOR_FRACTION = 1e-3
#: Absolute tolerance of convergence and of the run's settling time.
TOLERANCE = 1e-3


class RunSummary:
    """Reduce a run's (or a batch's) signals to its summary, chunk of rows by chunk.

    The rule for each row is :func:`labc.analysis.summary_core.summary_row`, compiled; the
    compiled batch engine folds its rows with the same function.

    Parameters
    ----------
    errors : sequence of str
        Error signals that get a final value and a settling time each.
    targets : sequence of str
        Signals whose magnitude is the distance to the target (convergence, settling time).
    peaks : sequence of str
        Signals whose largest absolute value is kept.
    minima : sequence of str
        Signals whose smallest absolute value is kept.
    shape : tuple of int
        Batch shape (``()`` for a single run).
    tolerance : float
        Convergence and settling tolerance of the targets.
    """

    def __init__(self, errors: Sequence[str], targets: Sequence[str], peaks: Sequence[str], minima: Sequence[str],
                 shape: tuple[int, ...] = (), tolerance: float = TOLERANCE) -> None:
        self.errors, self.targets = tuple(errors), tuple(targets)
        self.peaks, self.minima = tuple(peaks), tuple(minima)
        self.shape, self.tolerance = tuple(shape), float(tolerance)
        self.floor = SETTLING_FLOOR_FRACTION * self.tolerance
        self.counts = (len(self.errors), len(self.targets), len(self.peaks), len(self.minima))
        self.row_names = (*self.errors, *self.targets, *self.peaks, *self.minima)
        self.members = int(np.prod(self.shape, dtype=int))
        self.accumulator = core.new_accumulator((self.members,), *self.counts)

    @classmethod
    def for_loop(cls, loop: Any, shape: tuple[int, ...] = (), tolerance: float = TOLERANCE) -> "RunSummary":
        """The summary of a :class:`~labc.simulate.loop.ClosedLoop`'s runs (inputs, the controller's signals)."""
        c = loop.controller
        # A machine's forces, then the chained inputs they produce (the chained form's own inputs are u1, u2).
        chained = [n for n in ("u1", "u2") if n not in loop.plant.input_names] if loop.has_chained else []
        peaks = [*loop.plant.input_names, *chained, *[s for s, kind in c.summary_signals.items() if kind == "peak"]]
        minima = [s for s, kind in c.summary_signals.items() if kind == "min"]
        return cls(loop.error_names, loop.target_names, peaks, minima, shape, tolerance)

    def update(self, signals: Mapping[str, np.ndarray], active: np.ndarray | bool = True) -> None:
        """Take ``k`` more rows: each signal has shape ``(k,) + shape``; ``active`` masks members still running."""
        from labc.compiled.interrupts import deferred_interrupt
        from labc.compiled.summary import summary_rows

        t = np.asarray(signals["t"], dtype=float)
        k = t.shape[0]
        if k == 0:
            return
        # One time per row, or per row and member (a batch's members each at their own time: halved steps).
        t_rows = np.ascontiguousarray(np.broadcast_to(t.reshape(k, -1), (k, self.members)))
        rows = np.empty((k, self.members, len(self.row_names)))
        for j, name in enumerate(self.row_names):
            rows[:, :, j] = np.broadcast_to(np.asarray(signals[name], dtype=float), (k,) + self.shape).reshape(
                k, self.members)
        active = np.broadcast_to(np.asarray(active, dtype=bool), self.shape).reshape(self.members)
        # The kernel's first call in a process compiles or loads it: a Ctrl-C then waits for it to finish
        # (raised inside Numba's compiler, it would be swallowed and the run would go on).
        with deferred_interrupt() if not summary_rows.signatures else contextlib.nullcontext():
            summary_rows(self.accumulator, t_rows, rows, np.ascontiguousarray(active), *self.counts,
                         SETTLING_FRACTION, self.floor, self.tolerance)

    def result(self, completed: np.ndarray | bool) -> dict[str, Any]:
        """The metrics: floats (None where undefined) for a single run, arrays for a batch.

        Parameters
        ----------
        completed : bool or ndarray of bool
            Which runs reached the horizon; settling times and convergence are defined for those only.
        """
        return self.metrics(self.accumulator, completed)

    def metrics(self, accumulator: np.ndarray, completed: np.ndarray | bool) -> dict[str, Any]:
        """The metrics of accumulators of this summary's layout (``(members, size)``), as :meth:`result`.

        The compiled batch engine fills accumulators itself and reads them here.
        """
        acc = np.asarray(accumulator, dtype=float).reshape(self.shape + (-1,))
        completed = np.broadcast_to(np.asarray(completed, dtype=bool), self.shape)
        n_err, n_tgt, n_peak, n_min = self.counts

        def settled(i: int) -> np.ndarray:
            return np.where(completed & (acc[..., i + 2] < 0.5), acc[..., i + 1], np.nan)

        out: dict[str, Any] = {"t_end": acc[..., -2], "samples": acc[..., -1].astype(int)}
        for j, e in enumerate(self.errors):
            out[f"final_abs_{e}"] = np.abs(acc[..., core.PER_ERROR * j + 3])
            out[f"settling_time_{e}"] = settled(core.PER_ERROR * j)
        s = core.PER_ERROR * n_err
        if self.targets:
            finals = np.abs(np.moveaxis(acc[..., s + core.TARGET_SETTLING:s + core.TARGET_SETTLING + n_tgt], -1, 0))
            out["converged"] = completed & np.all(finals < self.tolerance, axis=0)
            out["settling_time"] = settled(s)
            out["final_target_error"] = np.max(finals, axis=0)
        p0 = s + core.TARGET_SETTLING + n_tgt
        for j, name in enumerate(self.peaks):
            out[f"peak_abs_{name}"] = acc[..., p0 + j]
        for j, name in enumerate(self.minima):
            m = acc[..., p0 + n_peak + j]
            out[f"min_abs_{name}"] = np.where(np.isfinite(m), m, np.nan)
        if self.shape == ():
            return {k: _scalar(v) for k, v in out.items()}
        return out


def _scalar(value: np.ndarray) -> Any:
    v = np.asarray(value)
    if v.dtype == bool:
        return bool(v)
    if np.issubdtype(v.dtype, np.integer):
        return int(v)
    f = float(v)
    return f if np.isfinite(f) else None


def settling_time(t: np.ndarray, error: np.ndarray, tolerance: float = TOLERANCE) -> float | None:
    """First time after which ``abs(error)`` stays below the absolute ``tolerance`` (None if it does not).

    The same reducer as the run summaries, with a fixed band.
    """
    summary = RunSummary((), ("error",), (), (), (), float(tolerance))
    summary.update({"t": np.asarray(t, dtype=float), "error": np.asarray(error, dtype=float)})
    return summary.result(True)["settling_time"]


def summary_metrics(loop: Any, signals: Mapping[str, np.ndarray], completed: bool,
                    tolerance: float = TOLERANCE) -> dict[str, Any]:
    """The summary of one run from its full time series (one chunk through :class:`RunSummary`)."""
    summary = RunSummary.for_loop(loop, (), tolerance)
    summary.update(signals)
    out = summary.result(completed)
    out["settling_fraction"] = SETTLING_FRACTION
    out["tolerance"] = tolerance
    return out


def integral_metrics(signals: Mapping[str, np.ndarray], errors: Sequence[str] = ("e1", "e2", "e3"),
                     inputs: Sequence[str] = ("u1", "u2")) -> dict[str, float | None]:
    """Integral measures of one run over its rows (trapezoidal rule on the output times).

    ``iae_E = int |E| dt``, ``ise_E = int E^2 dt`` and ``itae_E = int t |E| dt`` for each error
    E, ``rms_U = sqrt(int U^2 dt / T)`` for each input U (T the simulated time) and
    ``energy = int sum_U U^2 dt``. A run with fewer than two rows, or whose signals are not
    finite, has None for each.

    Parameters
    ----------
    signals : dict of str to ndarray
        The run's columns (``"t"`` and the names below), one value per row.
    errors, inputs : sequence of str
        The error and input columns.
    """
    t = np.asarray(signals["t"], dtype=float)
    span = float(t[-1] - t[0]) if len(t) else 0.0

    def integral(values: np.ndarray) -> float | None:
        if len(t) < 2 or not np.all(np.isfinite(values)):
            return None
        return float(np.sum(0.5 * (values[1:] + values[:-1]) * np.diff(t)))

    out: dict[str, float | None] = {}
    for name in errors:
        e = np.asarray(signals[name], dtype=float)
        out[f"iae_{name}"] = integral(np.abs(e))
        out[f"ise_{name}"] = integral(e * e)
        out[f"itae_{name}"] = integral(t * np.abs(e))
    energy = 0.0
    for name in inputs:
        u = np.asarray(signals[name], dtype=float)
        squared = integral(u * u)
        out[f"rms_{name}"] = None if squared is None or span <= 0 else float(np.sqrt(squared / span))
        energy = None if squared is None or energy is None else energy + squared
    out["energy"] = energy
    return out
