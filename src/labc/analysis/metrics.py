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

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

#: Settling band of each error, relative to its peak over the run.
SETTLING_FRACTION = 0.02
#: Errors that never exceed this fraction of the tolerance are settled from the start (noise).
SETTLING_FLOOR_FRACTION = 1e-3
#: Absolute tolerance of convergence and of the run's settling time.
TOLERANCE = 1e-3


class _Settling:
    """Exact settling time into ``max(fraction * running peak, floor)``, row chunk by chunk."""

    def __init__(self, shape: tuple[int, ...], fraction: float, floor: float) -> None:
        self.fraction, self.floor = fraction, floor
        self.peak = np.zeros(shape)
        self.time = np.full(shape, np.nan)
        self.pending = np.ones(shape, dtype=bool)  # waiting for the sample after the last one above

    def update(self, t: np.ndarray, mag: np.ndarray, active: np.ndarray) -> None:
        # mag: (k,) + shape; non-finite magnitudes count as above every band.
        k = mag.shape[0]
        if k == 1:  # one row (a batch step): the same rule without the chunk bookkeeping
            m = mag[0]
            finite = np.isfinite(m)
            peak = np.maximum(self.peak, np.where(finite, m, 0.0))
            above = ~finite | (m >= np.maximum(self.fraction * peak, self.floor))
            t0 = float(t[0])
            self.time = np.where(active & ~above & self.pending, t0, self.time)
            self.pending = np.where(active, above, self.pending)
            self.peak = np.where(active, peak, self.peak)
            return
        finite = np.isfinite(mag)
        peaks = np.maximum.accumulate(np.concatenate([self.peak[None], np.where(finite, mag, 0.0)]), axis=0)[1:]
        band = np.maximum(self.fraction * peaks, self.floor)
        above = ~finite | (mag >= band)
        any_above = above.any(axis=0)
        last = k - 1 - np.argmax(above[::-1], axis=0)  # index of the last row above (if any)
        times = np.broadcast_to(t.reshape((k,) + (1,) * (mag.ndim - 1)), mag.shape)
        next_time = np.take_along_axis(times, np.minimum(last + 1, k - 1)[None], axis=0)[0]
        settled_inside = any_above & (last < k - 1)
        new_time = np.where(settled_inside, next_time, np.where(~any_above & self.pending, times[0], self.time))
        new_pending = np.where(any_above, last == k - 1, self.pending & False)
        self.time = np.where(active, new_time, self.time)
        self.pending = np.where(active, new_pending, self.pending)
        self.peak = np.where(active, peaks[-1], self.peak)

    def result(self) -> np.ndarray:
        return np.where(self.pending, np.nan, self.time)


class RunSummary:
    """Reduce a run's (or a batch's) signals to its summary, chunk of rows by chunk.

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
        floor = SETTLING_FLOOR_FRACTION * self.tolerance
        self._settle = {e: _Settling(self.shape, SETTLING_FRACTION, floor) for e in self.errors}
        self._settle_all = _Settling(self.shape, 0.0, self.tolerance)
        self._peak = {s: np.zeros(self.shape) for s in self.peaks}
        self._min = {s: np.full(self.shape, np.inf) for s in self.minima}
        self._final = {s: np.full(self.shape, np.nan) for s in (*self.errors, *self.targets)}
        self.t_end = np.full(self.shape, np.nan)
        self.samples = np.zeros(self.shape, dtype=int)

    @classmethod
    def for_loop(cls, loop: Any, shape: tuple[int, ...] = (), tolerance: float = TOLERANCE) -> "RunSummary":
        """The summary of a :class:`~labc.simulate.loop.ClosedLoop`'s runs (inputs, the controller's signals)."""
        c = loop.controller
        peaks = [*loop.plant.input_names, *[s for s, kind in c.summary_signals.items() if kind == "peak"]]
        minima = [s for s, kind in c.summary_signals.items() if kind == "min"]
        return cls(loop.error_names, loop.target_names, peaks, minima, shape, tolerance)

    def update(self, signals: Mapping[str, np.ndarray], active: np.ndarray | bool = True) -> None:
        """Take ``k`` more rows: each signal has shape ``(k,) + shape``; ``active`` masks members still running."""
        t = np.asarray(signals["t"], dtype=float)
        k = t.shape[0]
        if k == 0:
            return
        active = np.broadcast_to(np.asarray(active, dtype=bool), self.shape)
        t_rows = t if t.ndim == 1 else t.reshape(k, -1)[:, 0]
        for e in self.errors:
            self._settle[e].update(t_rows, np.abs(np.asarray(signals[e], dtype=float)), active)
        if self.targets:
            worst = np.max(np.stack([np.abs(np.asarray(signals[s], dtype=float)) for s in self.targets]), axis=0)
            self._settle_all.update(t_rows, worst, active)
        for s in self.peaks:
            a = np.abs(np.asarray(signals[s], dtype=float))
            self._peak[s] = np.where(active, np.fmax(self._peak[s], np.max(np.where(np.isfinite(a), a, 0.0), 0)),
                                     self._peak[s])
        for s in self.minima:
            a = np.abs(np.asarray(signals[s], dtype=float))
            self._min[s] = np.where(active, np.fmin(self._min[s], np.min(np.where(np.isfinite(a), a, np.inf), 0)),
                                    self._min[s])
        for s in self._final:
            self._final[s] = np.where(active, np.asarray(signals[s], dtype=float)[-1], self._final[s])
        self.t_end = np.where(active, t_rows[-1], self.t_end)
        self.samples = np.where(active, self.samples + k, self.samples)

    def result(self, completed: np.ndarray | bool) -> dict[str, Any]:
        """The metrics: floats (None where undefined) for a single run, arrays for a batch.

        Parameters
        ----------
        completed : bool or ndarray of bool
            Which runs reached the horizon; settling times and convergence are defined for those only.
        """
        completed = np.broadcast_to(np.asarray(completed, dtype=bool), self.shape)
        out: dict[str, Any] = {"t_end": self.t_end, "samples": self.samples}
        for e in self.errors:
            out[f"final_abs_{e}"] = np.abs(self._final[e])
            out[f"settling_time_{e}"] = np.where(completed, self._settle[e].result(), np.nan)
        if self.targets:
            finals = np.stack([np.abs(self._final[s]) for s in self.targets])
            out["converged"] = completed & np.all(finals < self.tolerance, axis=0)
            out["settling_time"] = np.where(completed, self._settle_all.result(), np.nan)
            out["final_target_error"] = np.max(finals, axis=0)
        for s in self.peaks:
            out[f"peak_abs_{s}"] = self._peak[s]
        for s in self.minima:
            out[f"min_abs_{s}"] = np.where(np.isfinite(self._min[s]), self._min[s], np.nan)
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
    tracker = _Settling((), 0.0, float(tolerance))
    tracker.update(np.asarray(t, dtype=float), np.abs(np.asarray(error, dtype=float)), np.asarray(True))
    return _scalar(tracker.result())


def summary_metrics(loop: Any, signals: Mapping[str, np.ndarray], completed: bool,
                    tolerance: float = TOLERANCE) -> dict[str, Any]:
    """The summary of one run from its full time series (one chunk through :class:`RunSummary`)."""
    summary = RunSummary.for_loop(loop, (), tolerance)
    summary.update(signals)
    out = summary.result(completed)
    out["settling_fraction"] = SETTLING_FRACTION
    out["tolerance"] = tolerance
    return out
