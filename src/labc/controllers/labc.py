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


SACRIFICED_RULES: tuple[str, ...] = ("ratio", "damped", "planned")


@dataclass(frozen=True)
class LawOptions:
    """Which sacrificed variable, and limits on the inputs.

    Attributes
    ----------
    sacrificed : str
        ``"ratio"``: the paper's xi2_ez = N / D (13), the default.
        ``"damped"``: damped least squares, xi2_ez = N D / (D^2 + epsilon^2), bounded by
        abs(N) / (2 epsilon).
        ``"planned"``: xi2_ez = xi2_ref + M D / (D^2 + epsilon^2) with M = N - xi2_ref D,
        for admissible (planned) references: it equals N / D where abs(D) >> epsilon and
        xi2_ref where the tracking errors vanish.
    epsilon : float or ndarray
        Regularisation of ``"damped"`` and ``"planned"`` (must be 0 for ``"ratio"``); an
        array of batch shape gives each member of a batch its own.
    u1_max, u2_max : float or None
        Input limits: the applied inputs are clipped to [-u_max, u_max].
    """

    sacrificed: str = "ratio"
    epsilon: float | np.ndarray = 0.0
    u1_max: float | None = None
    u2_max: float | None = None

    def __post_init__(self) -> None:
        if self.sacrificed not in SACRIFICED_RULES:
            raise ValueError(f"sacrificed must be one of {SACRIFICED_RULES}, got {self.sacrificed!r}")
        eps = np.asarray(self.epsilon)
        if self.sacrificed == "ratio" and np.any(eps != 0.0):
            raise ValueError("epsilon must be 0 for the paper's ratio N/D")
        if self.sacrificed != "ratio" and not np.all(eps > 0.0):
            raise ValueError(f"the {self.sacrificed!r} sacrificed variable needs epsilon > 0")

    @property
    def paper(self) -> bool:
        """True for the paper's law exactly (ratio, no limits)."""
        return self.sacrificed == "ratio" and self.u1_max is None and self.u2_max is None


PAPER_LAW = LawOptions()


@dataclass(frozen=True)
class SacrificedVariable:
    """D, N, the sacrificed variable and its exact time derivatives, and the applied u1."""

    D: np.ndarray
    N: np.ndarray
    xi2_ez: np.ndarray
    xi2_ez_dot: np.ndarray
    xi2_ez_ddot: np.ndarray
    u1: np.ndarray


def _clip(u: np.ndarray, limit: float | None) -> tuple[np.ndarray, np.ndarray | bool]:
    """Clip to [-limit, limit]; also return where the input is free (not saturated)."""
    if limit is None:
        return u, True
    free = np.abs(u) < limit
    return np.clip(u, -limit, limit), free


def sacrificed_variable(
    state: np.ndarray,
    ref1: np.ndarray,
    ref3: np.ndarray,
    gains: Gains,
    options: LawOptions = PAPER_LAW,
    ref2: np.ndarray | None = None,
) -> SacrificedVariable:
    """Evaluate D, N, the sacrificed variable, u1 and the exact xi2_ez', xi2_ez''.

    Every rule is one formula, xi2_ez = c + (N - c D) g(D) with g(D) = D / (D^2 + eps^2):
    the paper's ratio is c = 0, eps = 0 (g = 1/D, so xi2_ez = N/D); damped least squares is
    c = 0, eps > 0; planned is c = xi2_ref, eps > 0. u1 = D (eq. (18), which (14) reduces
    to), clipped to the input limit when there is one.

    Parameters
    ----------
    state : ndarray, shape (..., 6)
        Plant state ``(xi1, xi2, xi3, xi1_dot, xi2_dot, xi3_dot)``.
    ref1, ref3 : ndarray, shape (5, ...)
        ``xi1_ref`` and ``xi3_ref`` and their derivatives of order 0 to 4 (row k is the
        k-th derivative), broadcastable to the batch shape of ``state``.
    gains : Gains
        Controller gains.
    options : LawOptions
        Sacrificed-variable rule and input limits (default: the paper's law).
    ref2 : ndarray, shape (3, ...), optional
        ``xi2_ref`` and its first two derivatives: required by the ``"planned"`` rule.

    Returns
    -------
    SacrificedVariable
        With the paper's rule, where D = 0 the ratio is infinite or NaN; no warning is
        raised (the simulators detect and report the singularity).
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
    u1, u1_free = _clip(D, options.u1_max)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # Closed-loop identities: xi1'' = u1 (= D unless clipped), xi3'' = xi2 u1.
        e1dd = r1[2] - u1
        Dd = r1[3] + g.k11 * e1dd + g.k10 * e1d
        u1d = Dd if u1_free is True else np.where(u1_free, Dd, 0.0)
        e1ddd = r1[3] - u1d
        Ddd = r1[4] + g.k11 * e1ddd + g.k10 * e1dd
        e3dd = r3[2] - xi2 * u1
        e3ddd = r3[3] - (v2 * u1 + xi2 * u1d)
        Nd = r3[3] + g.k31 * e3dd + g.k30 * e3d
        Ndd = r3[4] + g.k31 * e3ddd + g.k30 * e3dd
        if options.sacrificed == "planned":
            if ref2 is None:
                raise ValueError("the 'planned' sacrificed variable needs ref2 (xi2_ref and two derivatives)")
            c = np.asarray(ref2, dtype=float)
        else:
            c = np.zeros(3)
        # M = N - c D and its derivatives; xi2_ez = c + M g(D).
        M = N - c[0] * D
        Md = Nd - c[1] * D - c[0] * Dd
        Mdd = Ndd - c[2] * D - 2.0 * c[1] * Dd - c[0] * Ddd
        if options.sacrificed == "ratio":
            dev = M / D
            dev_d = (Md - dev * Dd) / D
            dev_dd = (Mdd - 2.0 * dev_d * Dd - dev * Ddd) / D
        else:
            eps2 = options.epsilon**2
            q = D * D + eps2
            g0 = D / q
            g1 = (eps2 - D * D) / (q * q)
            g2 = 2.0 * D * (D * D - 3.0 * eps2) / (q * q * q)
            dev = M * g0
            dev_d = Md * g0 + M * g1 * Dd
            dev_dd = Mdd * g0 + 2.0 * Md * g1 * Dd + M * (g2 * Dd * Dd + g1 * Ddd)
        z, zd, zdd = c[0] + dev, c[1] + dev_d, c[2] + dev_dd
    return SacrificedVariable(D=D, N=N, xi2_ez=z, xi2_ez_dot=zd, xi2_ez_ddot=zdd, u1=u1)


def second_input(
    state: np.ndarray,
    xi2_ez: np.ndarray,
    xi2_ez_dot: np.ndarray,
    xi2_ez_ddot: np.ndarray,
    gains: Gains,
    u2_max: float | None = None,
) -> np.ndarray:
    """u2 of eq (16): ``xi2_ez'' + k21 (xi2_ez' - xi2') + k20 (xi2_ez - xi2)``, clipped if asked.

    Parameters
    ----------
    state : ndarray, shape (..., 6)
        Plant state.
    xi2_ez, xi2_ez_dot, xi2_ez_ddot : ndarray, shape (...)
        The sacrificed variable and the two derivatives to use (exact, or estimated by a
        digital controller).
    gains : Gains
        Controller gains (only ``k20``, ``k21`` are used).
    u2_max : float, optional
        Input limit: the result is clipped to [-u2_max, u2_max].

    Returns
    -------
    ndarray, shape (...)
    """
    x = np.asarray(state, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        u2 = xi2_ez_ddot + gains.k21 * (xi2_ez_dot - x[..., 4]) + gains.k20 * (xi2_ez - x[..., 1])
    return _clip(u2, u2_max)[0]


def labc_control(
    state: np.ndarray,
    ref1: np.ndarray,
    ref3: np.ndarray,
    gains: Gains,
    options: LawOptions = PAPER_LAW,
    ref2: np.ndarray | None = None,
) -> LabcOutput:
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
    options : LawOptions
        Sacrificed-variable rule and input limits (default: the paper's law).
    ref2 : ndarray, shape (3, ...), optional
        ``xi2_ref`` and two derivatives (the ``"planned"`` rule needs them).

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
    sv = sacrificed_variable(state, ref1, ref3, gains, options, ref2)
    u2 = second_input(state, sv.xi2_ez, sv.xi2_ez_dot, sv.xi2_ez_ddot, gains, options.u2_max)
    return LabcOutput(
        u1=sv.u1, u2=u2, D=sv.D, N=sv.N, xi2_ez=sv.xi2_ez, xi2_ez_dot=sv.xi2_ez_dot, xi2_ez_ddot=sv.xi2_ez_ddot
    )
