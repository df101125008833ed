"""The second-order chained form S_xi, eqs (1)-(3) of the paper.

State order, used everywhere in the package (last axis of every state array)::

    index  0     1     2     3         4         5
    name   xi1   xi2   xi3   xi1_dot   xi2_dot   xi3_dot

Arrays may carry any number of leading (batch) axes: one state is shape ``(6,)``,
``B`` states are ``(B, 6)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from labc.plants.base import CHAINED_INPUT_NAMES, CHAINED_STATE_NAMES, Plant, register_plant

STATE_NAMES: tuple[str, ...] = CHAINED_STATE_NAMES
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
    out = np.empty(np.broadcast_shapes(x.shape, np.shape(u1) + (6,)))
    flow = zero_order_hold_core(*(x[..., i] for i in range(6)), u1, u2, h)
    for i in range(6):
        out[..., i] = flow[i]
    return out


def zero_order_hold_core(xi1, xi2, xi3, v1, v2, v3, u1, u2, h):
    """The exact zero-order-hold flow of :func:`zero_order_hold_step` on the state's six components.

    Arithmetic only, so NumPy applies it to arrays and Numba compiles it for scalars (the
    compiled sampled engine, :mod:`labc.compiled.sampled`): one implementation of the flow.
    The powers of ``h`` are products, not ``**``: NumPy and Numba round ``h**3`` differently.

    Returns
    -------
    tuple
        The six components at the end of the interval.
    """
    h2 = h * h
    h3 = h2 * h
    h4 = h2 * h2
    return (xi1 + v1 * h + u1 * h2 / 2,
            xi2 + v2 * h + u2 * h2 / 2,
            xi3 + v3 * h + u1 * (xi2 * h2 / 2 + v2 * h3 / 6 + u2 * h4 / 24),
            v1 + u1 * h,
            v2 + u2 * h,
            v3 + u1 * (xi2 * h + v2 * h2 / 2 + u2 * h3 / 6))


@register_plant
class ChainedForm(Plant):
    """The second-order chained form as a :class:`~labc.plants.base.Plant` (``kind = "chained"``).

    States ``(xi1, xi2, xi3, xi1_dot, xi2_dot, xi3_dot)``, inputs ``(u1, u2)``; the maps to
    chained coordinates are identities and the zero-order-hold step is the exact flow.

    Its flatness maps (flat outputs xi1 and xi3) live here too: :meth:`admissible_xi3`
    (the xi3 reference of given xi1, xi2 references), :meth:`xi2_from_flat`
    (xi2 = xi3'' / xi1'') and :meth:`plan_rest_to_rest` (an admissible plan to the origin).
    """

    kind = "chained"
    state_names = CHAINED_STATE_NAMES
    input_names = CHAINED_INPUT_NAMES

    def rhs(self, t: Any, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Eqs (1)-(3); ``u[..., 0] = u1``, ``u[..., 1] = u2``."""
        u = np.asarray(u, dtype=float)
        return chained_form_rhs(x, u[..., 0], u[..., 1])

    def hold_step(self, t: float, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
        """The exact zero-order-hold flow (:func:`zero_order_hold_step`)."""
        u = np.asarray(u, dtype=float)
        return zero_order_hold_step(x, u[..., 0], u[..., 1], h)

    @property
    def is_chained(self) -> bool:
        return True

    def to_chained(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=float)

    def from_chained(self, xi: np.ndarray) -> np.ndarray:
        return np.asarray(xi, dtype=float)

    def inputs_from_chained(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.asarray(v, dtype=float)

    def inputs_to_chained(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.asarray(u, dtype=float)

    # -- flatness ----------------------------------------------------------------------
    @staticmethod
    def xi2_from_flat(xi1_ddot: np.ndarray, xi3_ddot: np.ndarray) -> np.ndarray:
        """xi2 = xi3'' / xi1'' (NaN where xi1'' = 0), the reverse map of the flat outputs."""
        xi1_ddot = np.asarray(xi1_ddot, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.asarray(xi3_ddot, dtype=float) / xi1_ddot
        return np.where(xi1_ddot != 0, ratio, np.nan)

    @staticmethod
    def admissible_xi3(xi1_ref: Any, xi2_ref: Any, xi3_0: float = 0.0, xi3_dot_0: float = 0.0):
        """The xi3 reference with xi3'' = xi2 xi1'': see :func:`labc.references.admissible_xi3`."""
        from labc.references import admissible_xi3

        return admissible_xi3(xi1_ref, xi2_ref, xi3_0, xi3_dot_0)

    @staticmethod
    def plan_rest_to_rest(xi0: Any, xi_dot0: Any, horizon: float, excursion: float | None = None):
        """An admissible plan to the origin at rest: see :func:`labc.references.planner.plan_rest_to_rest`."""
        from labc.references.planner import plan_rest_to_rest

        return plan_rest_to_rest(xi0, xi_dot0, horizon, excursion)
