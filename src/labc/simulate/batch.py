"""Many closed loops at once: one state per row, the law evaluated on the whole batch.

A fixed-step classical Runge-Kutta (RK4) integrates all members together, using the same
vectorised law as every other simulator (:class:`labc.simulate.common.ClosedLoop`). Only
summary metrics are kept per member (no time series), so thousands of runs fit in memory.
A member whose sacrificed variable passes ``max_xi2_ez`` (or becomes non-finite), or, with
the paper's ratio N/D, whose D changes sign within a step while N does not, is frozen and
reported singular at that time, as the continuous simulator would stop it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from labc.plants import chained_form_rhs
from labc.simulate.common import ClosedLoop

#: Default RK4 step of the batch simulator, seconds.
DEFAULT_BATCH_STEP = 0.01


@dataclass
class BatchMetrics:
    """Per-member outcome of :func:`simulate_batch` (arrays of length B).

    Attributes
    ----------
    singular_at : ndarray
        Time at which the member was stopped as singular (NaN if it was not).
    converged : ndarray of bool
        All of abs(e1), abs(e2), abs(e3) below ``tolerance`` at the end, and not singular.
    settling_time : ndarray
        Earliest time after which all errors stay below ``tolerance`` (NaN if never).
    peak_u1, peak_u2 : ndarray
        Largest abs(u1), abs(u2) seen.
    final_error : ndarray, shape (B, 3)
        abs(e1), abs(e2), abs(e3) at the end (e_i = xi_i,ref - xi_i, eq. (4)), or abs(xi_i)
        when measured against the origin.
    final_state : ndarray, shape (B, 6)
        State at the end (at the stop, for a singular member).
    """

    singular_at: np.ndarray
    converged: np.ndarray
    settling_time: np.ndarray
    peak_u1: np.ndarray
    peak_u2: np.ndarray
    final_error: np.ndarray
    final_state: np.ndarray


def simulate_batch(
    loop: ClosedLoop,
    initial_states: np.ndarray,
    duration: float,
    *,
    step: float = DEFAULT_BATCH_STEP,
    max_xi2_ez: float = 1e4,
    tolerance: float = 1e-3,
    against_origin: bool = False,
    progress: Callable[[int], None] | None = None,
) -> BatchMetrics:
    """Integrate B closed loops with fixed-step RK4 and return their metrics.

    Parameters
    ----------
    loop : ClosedLoop
        References (shared, or batched with a leading axis of length B), gains, law.
    initial_states : ndarray, shape (B, 6)
        One initial state per member.
    duration : float
        Horizon, seconds.
    step : float
        RK4 step, seconds.
    max_xi2_ez : float
        A member stops as singular when abs(xi2_ez) passes this.
    tolerance : float
        Error threshold of convergence and settling.
    against_origin : bool
        Measure the errors against the origin (positioning: the target) instead of the
        references (which, for planned positioning, are the plan).
    progress : callable, optional
        Called with the number of steps done since the last call.

    Returns
    -------
    BatchMetrics
    """
    x = np.array(initial_states, dtype=float)
    B = x.shape[0]
    n_steps = int(np.ceil(duration / step - 1e-9))
    h = duration / n_steps
    alive = np.ones(B, dtype=bool)
    singular_at = np.full(B, np.nan)
    peak_u1, peak_u2 = np.zeros(B), np.zeros(B)
    last_bad = np.zeros(B)  # last time any error was above the tolerance

    ratio = loop.law.sacrificed == "ratio"

    def rhs(t: float, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        out = loop.control(t, y)
        bad = ~np.isfinite(out.xi2_ez) | (np.abs(out.xi2_ez) > max_xi2_ez) | ~np.isfinite(out.u2)
        u1 = np.where(bad, 0.0, out.u1)
        u2 = np.where(bad, 0.0, out.u2)
        return chained_form_rhs(y, u1, u2), bad, np.stack([u1, u2]), np.stack([out.D, out.N])

    def crossed(*dn: np.ndarray) -> np.ndarray:
        # A fixed step can jump over the pole of N/D: a sign change of D between stages
        # while N keeps its sign is the singular crossing (as in the sampled simulator).
        D = np.stack([v[0] for v in dn])
        N = np.stack([v[1] for v in dn])
        d_change = np.any(np.sign(D[1:]) != np.sign(D[:1]), axis=0)
        n_same = np.all(np.sign(N[1:]) == np.sign(N[:1]), axis=0) & (N[0] != 0)
        return d_change & n_same

    def errors(t: float, y: np.ndarray) -> np.ndarray:
        if against_origin:
            return np.abs(y[:, :3])
        r1 = loop.ref1.derivatives(t, 0)[0]
        r3 = loop.ref3.derivatives(t, 0)[0]
        r2 = loop.ref2.derivatives(t, 0)[0] if loop.ref2 is not None else 0.0
        return np.abs(np.stack([r1 - y[:, 0], r2 - y[:, 1], r3 - y[:, 2]], axis=1))

    chunk = max(1, n_steps // 200)
    reported = 0
    for k in range(n_steps):
        t = k * h
        k1, bad1, u, dn1 = rhs(t, x)
        k2, bad2, _, dn2 = rhs(t + h / 2, x + h / 2 * k1)
        k3, bad3, _, dn3 = rhs(t + h / 2, x + h / 2 * k2)
        k4, bad4, _, dn4 = rhs(t + h, x + h * k3)
        bad = bad1 | bad2 | bad3 | bad4
        if ratio:
            bad |= crossed(dn1, dn2, dn3, dn4)
        peak_u1 = np.where(alive & ~bad, np.maximum(peak_u1, np.abs(u[0])), peak_u1)
        peak_u2 = np.where(alive & ~bad, np.maximum(peak_u2, np.abs(u[1])), peak_u2)
        stop = alive & bad
        singular_at[stop] = t
        alive &= ~stop
        x = np.where(alive[:, None], x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), x)
        above = np.any(errors(t + h, x) >= tolerance, axis=1)
        last_bad = np.where(alive & above, t + h, last_bad)
        if progress is not None and (k + 1) % chunk == 0:
            progress(chunk)
            reported += chunk
        if not alive.any():  # every member stopped: nothing left to integrate
            break
    if progress is not None and reported < n_steps:
        progress(n_steps - reported)
    final = errors(duration, x)
    converged = alive & np.all(final < tolerance, axis=1)
    settling = np.where(converged, last_bad, np.nan)
    return BatchMetrics(singular_at=singular_at, converged=converged, settling_time=settling, peak_u1=peak_u1,
                        peak_u2=peak_u2, final_error=final, final_state=x)
