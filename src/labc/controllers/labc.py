"""The LABC law of the paper, for trajectory tracking and for positioning.

One implementation serves every use: the adaptive and the sampled simulators, batch runs
over many states (any leading axes) and the diagnostics. Positioning, eqs (29)-(31), is
the tracking law (13), (14), (16) with every reference identically zero (the paper's
Remark 5), so it is not written twice.

Notation (paper's eqs (4), (13), (14), (16))::

    e_i  = xi_i,ref - xi_i
    D    = xi1_ref'' + k11 e1' + k10 e1         denominator of (13)
    N    = xi3_ref'' + k31 e3' + k30 e3         numerator of (13)
    xi2_ez = N / D                              the sacrificed variable (13)
    u1   = (D + xi2_ez N) / (1 + xi2_ez^2)      least squares (14); equals D, (17)-(18)
    u2   = xi2_ez'' + k21 (xi2_ez' - xi2') + k20 (xi2_ez - xi2)     (16)

The exact xi2_ez' and xi2_ez'' differentiate N / D along the closed loop, using only the
identities u1 = D, xi3'' = xi2 u1 and xi3''' = xi2' u1 + xi2 u1' (so u2 is never needed):

    e1'' = xi1_ref'' - D                 D'  = xi1_ref''' + k11 e1'' + k10 e1'
    e1''' = xi1_ref''' - D'              D'' = xi1_ref'''' + k11 e1''' + k10 e1''
    e3'' = xi3_ref'' - xi2 D             N'  = xi3_ref''' + k31 e3'' + k30 e3'
    e3''' = xi3_ref''' - xi2' D - xi2 D' N'' = xi3_ref'''' + k31 e3''' + k30 e3''
    xi2_ez'  = (N' - xi2_ez D') / D
    xi2_ez'' = (N'' - 2 xi2_ez' D' - xi2_ez D'') / D
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

GAIN_NAMES: tuple[str, ...] = ("k10", "k11", "k20", "k21", "k30", "k31")


@dataclass(frozen=True)
class Gains:
    """The six LABC gains: ``k_i0`` (position) and ``k_i1`` (velocity) of error equation i.

    Error equation i is ``e_i'' + k_i1 e_i' + k_i0 e_i = 0``; it is stable (Hurwitz) when
    both gains are positive.
    """

    k10: float
    k11: float
    k20: float
    k21: float
    k30: float
    k31: float

    def as_dict(self) -> dict[str, float]:
        """Return the gains as ``{"k10": ..., ...}``."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    def poles(self, equation: int) -> np.ndarray:
        """Roots of ``s^2 + k_i1 s + k_i0`` for error equation ``equation`` (1, 2 or 3)."""
        if equation not in (1, 2, 3):
            raise ValueError(f"equation must be 1, 2 or 3, got {equation!r}")
        k0 = getattr(self, f"k{equation}0")
        k1 = getattr(self, f"k{equation}1")
        return np.roots([1.0, k1, k0])


@dataclass(frozen=True)
class LabcOutput:
    """Controls and diagnostics of one evaluation of the LABC law (arrays of batch shape)."""

    u1: np.ndarray
    u2: np.ndarray
    D: np.ndarray
    N: np.ndarray
    xi2_ez: np.ndarray
    xi2_ez_dot: np.ndarray
    xi2_ez_ddot: np.ndarray


@dataclass(frozen=True)
class SacrificedVariable:
    """Terms of eq (13) and their exact time derivatives along the closed loop."""

    D: np.ndarray
    N: np.ndarray
    xi2_ez: np.ndarray
    xi2_ez_dot: np.ndarray
    xi2_ez_ddot: np.ndarray
    u1: np.ndarray


def sacrificed_variable(
    state: np.ndarray, ref1: np.ndarray, ref3: np.ndarray, gains: Gains
) -> SacrificedVariable:
    """Evaluate D, N, xi2_ez = N/D (13), u1 (14) and the exact xi2_ez', xi2_ez''.

    Parameters
    ----------
    state : ndarray, shape (..., 6)
        Plant state ``(xi1, xi2, xi3, xi1_dot, xi2_dot, xi3_dot)``.
    ref1, ref3 : ndarray, shape (5, ...)
        ``xi1_ref`` and ``xi3_ref`` and their derivatives of order 0 to 4 (row k is the
        k-th derivative), broadcastable to the batch shape of ``state``.
    gains : Gains
        Controller gains.

    Returns
    -------
    SacrificedVariable
        Where D = 0 the ratio is infinite or NaN; no warning is raised (the simulators
        detect and report the singularity).
    """
    x = np.asarray(state, dtype=float)
    r1 = np.asarray(ref1, dtype=float)
    r3 = np.asarray(ref3, dtype=float)
    g = gains
    xi2, v2 = x[..., 1], x[..., 4]
    e1, e1d = r1[0] - x[..., 0], r1[1] - x[..., 3]
    e3, e3d = r3[0] - x[..., 2], r3[1] - x[..., 5]
    D = r1[2] + g.k11 * e1d + g.k10 * e1
    N = r3[2] + g.k31 * e3d + g.k30 * e3
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        z = N / D
        u1 = (D + z * N) / (1.0 + z * z)
        # Closed-loop identities: u1 = D, so e1 obeys (19) and xi3'' = xi2 D.
        e1dd = r1[2] - D
        Dd = r1[3] + g.k11 * e1dd + g.k10 * e1d
        e1ddd = r1[3] - Dd
        Ddd = r1[4] + g.k11 * e1ddd + g.k10 * e1dd
        e3dd = r3[2] - xi2 * D
        e3ddd = r3[3] - (v2 * D + xi2 * Dd)
        Nd = r3[3] + g.k31 * e3dd + g.k30 * e3d
        Ndd = r3[4] + g.k31 * e3ddd + g.k30 * e3dd
        zd = (Nd - z * Dd) / D
        zdd = (Ndd - 2.0 * zd * Dd - z * Ddd) / D
    return SacrificedVariable(D=D, N=N, xi2_ez=z, xi2_ez_dot=zd, xi2_ez_ddot=zdd, u1=u1)


def second_input(
    state: np.ndarray, xi2_ez: np.ndarray, xi2_ez_dot: np.ndarray, xi2_ez_ddot: np.ndarray, gains: Gains
) -> np.ndarray:
    """u2 of eq (16): ``xi2_ez'' + k21 (xi2_ez' - xi2') + k20 (xi2_ez - xi2)``.

    Parameters
    ----------
    state : ndarray, shape (..., 6)
        Plant state.
    xi2_ez, xi2_ez_dot, xi2_ez_ddot : ndarray, shape (...)
        The sacrificed variable and the two derivatives to use (exact, or estimated by a
        digital controller).
    gains : Gains
        Controller gains (only ``k20``, ``k21`` are used).

    Returns
    -------
    ndarray, shape (...)
    """
    x = np.asarray(state, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        return xi2_ez_ddot + gains.k21 * (xi2_ez_dot - x[..., 4]) + gains.k20 * (xi2_ez - x[..., 1])


def labc_control(state: np.ndarray, ref1: np.ndarray, ref3: np.ndarray, gains: Gains) -> LabcOutput:
    """The LABC law with exact sacrificed-variable derivatives: eqs (13), (14), (16).

    Positioning (29)-(31) is this law with ``ref1 = ref3 = 0``.

    Parameters
    ----------
    state : ndarray, shape (..., 6)
        Plant state.
    ref1, ref3 : ndarray, shape (5, ...)
        References and their derivatives of order 0 to 4.
    gains : Gains
        Controller gains.

    Returns
    -------
    LabcOutput
        ``u1``, ``u2`` and the diagnostics ``D``, ``N``, ``xi2_ez`` and its derivatives.

    Examples
    --------
    >>> import numpy as np
    >>> g = Gains(0.15, 0.15, 0.45, 0.45, 0.95, 0.95)
    >>> zero = np.zeros(5)
    >>> out = labc_control(np.array([1.0, 0, 1e-3, 0, 0, 0]), zero, zero, g)
    >>> round(float(out.u1), 6), round(float(out.xi2_ez), 6)
    (-0.15, 0.006333)
    """
    sv = sacrificed_variable(state, ref1, ref3, gains)
    u2 = second_input(state, sv.xi2_ez, sv.xi2_ez_dot, sv.xi2_ez_ddot, gains)
    return LabcOutput(
        u1=sv.u1, u2=u2, D=sv.D, N=sv.N, xi2_ez=sv.xi2_ez, xi2_ez_dot=sv.xi2_ez_dot, xi2_ez_ddot=sv.xi2_ez_ddot
    )
