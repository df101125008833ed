"""Finding the zero crossing of D = xi1'' that makes xi2_ez = N / D unbounded.

The xi1 loop is closed by u1 = D alone (eqs (17)-(19)): (xi1, xi1') evolve independently of
xi2 and xi3. So once a simulator sees |xi2_ez| blow up, the exact crossing time of D can be
found by integrating that linear two-state subsystem on its own, which stays smooth through
the crossing while the full closed loop does not.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from labc.simulate.common import ClosedLoop


def denominator(loop: ClosedLoop, t: float, xi1: float, xi1_dot: float) -> float:
    """D = xi1_ref'' + k11 e1' + k10 e1 at one time and xi1 state."""
    r1 = loop.ref1.derivatives(t, 2)
    g = loop.gains
    return float(r1[2] + g.k11 * (r1[1] - xi1_dot) + g.k10 * (r1[0] - xi1))


def locate_d_crossing(loop: ClosedLoop, t0: float, xi1: float, xi1_dot: float, t_end: float) -> float | None:
    """First time >= t0 at which D crosses zero, integrating the xi1 subsystem from (xi1, xi1').

    Parameters
    ----------
    loop : ClosedLoop
        References and gains.
    t0 : float
        Start time, seconds.
    xi1, xi1_dot : float
        xi1 and xi1' at ``t0``.
    t_end : float
        Give up after this time.

    Returns
    -------
    float or None
        The crossing time, or None when D does not cross zero on ``[t0, t_end]``.
    """
    if denominator(loop, t0, xi1, xi1_dot) == 0.0:
        return t0

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        return np.array([y[1], denominator(loop, t, y[0], y[1])])  # xi1'' = u1 = D

    def d_event(t: float, y: np.ndarray) -> float:
        return denominator(loop, t, y[0], y[1])

    d_event.terminal = True  # type: ignore[attr-defined]
    if t_end <= t0:
        return None
    sol = solve_ivp(rhs, (t0, t_end), [xi1, xi1_dot], method="DOP853", rtol=1e-12, atol=1e-14,
                    events=d_event)
    hits = sol.t_events[0]
    return float(hits[0]) if len(hits) else None
