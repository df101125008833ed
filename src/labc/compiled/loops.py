"""The closed loops the compiled engine integrates, as DOP853 right-hand sides and step checks.

Each loop is a pair of first-class Numba functions of the signatures the integrator takes
(:data:`labc.compiled.dop853.RHS_SIGNATURE`, :data:`~labc.compiled.dop853.CHECK_SIGNATURE`),
compiled once and cached on disk. The check returns 1 when a state or input is non-finite
or past the divergence bound, 2 when the controller's ratio passed its threshold (the
conditions :class:`labc.simulate.stops.StopRules` acts on), 0 otherwise.
"""

from __future__ import annotations

import numba

from labc.compiled.dop853 import CHECK_SIGNATURE, RHS_SIGNATURE
from labc.compiled.kernels import F_BOUND, F_GUARD, _labc_chained

_options = dict(cache=True, error_model="numpy")


@numba.njit(inline="always", **_options)
def chained_derivative(y, u1, u2, out):
    """The chained form (1)-(3) at state ``y`` and inputs (u1, u2): the same arithmetic as ``ChainedForm.rhs``."""
    out[0] = y[3]
    out[1] = y[4]
    out[2] = y[5]
    out[3] = u1
    out[4] = u2
    out[5] = y[1] * u1


def _labc_chained_rhs(t, y, fp, ip, out):
    """The chained form driven by the LABC law."""
    D, N, u1, u2 = _labc_chained(t, y, fp, ip)
    chained_derivative(y, u1, u2, out)


#: For DOP853 (a first-class function of the integrator's signature).
labc_chained_rhs = numba.njit(RHS_SIGNATURE, **_options)(_labc_chained_rhs)
#: The same function for kernels that call it directly (inlined into them).
labc_chained_rhs_direct = numba.njit(inline="always", **_options)(_labc_chained_rhs)


@numba.njit(CHECK_SIGNATURE, **_options)
def labc_chained_check(t, y, f, fp, ip):
    """1: a state or an input (f[3] = u1, f[4] = u2) runs away; 2: abs(N) >= guard abs(D); else 0."""
    bound = fp[F_BOUND]
    for i in range(6):
        if not abs(y[i]) <= bound:
            return 1
    if not (abs(f[3]) <= bound and abs(f[4]) <= bound):
        return 1
    guard = fp[F_GUARD]
    if guard > 0.0:
        D, N, u1, u2 = _labc_chained(t, y, fp, ip)
        if not abs(N) < guard * abs(D):
            return 2
    return 0
