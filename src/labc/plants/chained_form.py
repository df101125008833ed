"""The second-order chained form S_xi, eqs (1)-(3) of the paper.

State order, used everywhere in the package (last axis of every state array)::

    index  0     1     2     3         4         5
    name   xi1   xi2   xi3   xi1_dot   xi2_dot   xi3_dot

Arrays may carry any number of leading (batch) axes: one state is shape ``(6,)``,
``B`` states are ``(B, 6)``.
"""

from __future__ import annotations

import numpy as np

STATE_NAMES: tuple[str, ...] = ("xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot")
STATE_SIZE = 6


def chained_form_rhs(state: np.ndarray, u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """Time derivative of the state of the second-order chained form.

    xi1'' = u1 (1), xi2'' = u2 (2), xi3'' = xi2 u1 (3).

    Parameters
    ----------
    state : ndarray, shape (..., 6)
        ``(xi1, xi2, xi3, xi1_dot, xi2_dot, xi3_dot)``.
    u1, u2 : ndarray, shape (...)
        The two inputs.

    Returns
    -------
    ndarray, shape (..., 6)
        ``(xi1_dot, xi2_dot, xi3_dot, u1, u2, xi2 u1)``.
    """
    state = np.asarray(state, dtype=float)
    out = np.empty(np.broadcast_shapes(state.shape, np.shape(u1) + (6,), np.shape(u2) + (6,)))
    out[..., 0:3] = state[..., 3:6]
    out[..., 3] = u1
    out[..., 4] = u2
    out[..., 5] = state[..., 1] * u1
    return out


def zero_order_hold_step(state: np.ndarray, u1: np.ndarray, u2: np.ndarray, h: float) -> np.ndarray:
    """Advance the plant exactly over ``h`` seconds with ``u1``, ``u2`` held constant.

    With constant inputs xi1 and xi2 are quadratics in time and xi3'' = xi2(s) u1 is a
    quadratic, so the whole flow is a polynomial: this is the exact zero-order-hold
    discretisation, with no integration error at all.

    Parameters
    ----------
    state : ndarray, shape (..., 6)
        State at the start of the hold interval.
    u1, u2 : ndarray, shape (...)
        Held inputs.
    h : float
        Length of the interval, seconds (may be an array broadcastable to ``u1``).

    Returns
    -------
    ndarray, shape (..., 6)
        State at the end of the interval.
    """
    x = np.asarray(state, dtype=float)
    xi1, xi2, xi3, v1, v2, v3 = (x[..., i] for i in range(6))
    h2, h3, h4 = h * h, h**3, h**4
    out = np.empty(np.broadcast_shapes(x.shape, np.shape(u1) + (6,)))
    out[..., 0] = xi1 + v1 * h + u1 * h2 / 2
    out[..., 1] = xi2 + v2 * h + u2 * h2 / 2
    out[..., 2] = xi3 + v3 * h + u1 * (xi2 * h2 / 2 + v2 * h3 / 6 + u2 * h4 / 24)
    out[..., 3] = v1 + u1 * h
    out[..., 4] = v2 + u2 * h
    out[..., 5] = v3 + u1 * (xi2 * h + v2 * h2 / 2 + u2 * h3 / 6)
    return out
