"""The closed loops the compiled engine integrates, as DOP853 right-hand sides and step checks.

Each law has its own pair of first-class Numba functions of the signatures the integrator
takes (:data:`labc.compiled.dop853.RHS_SIGNATURE`, :data:`~labc.compiled.dop853.CHECK_SIGNATURE`),
compiled on the first run of that law (:func:`law_kernels`) and cached on disk: a run of one
law compiles nothing of the others. The check returns 1 when a state or input is non-finite
or past the divergence bound, 2 when the controller's ratio passed its threshold (the
conditions :class:`labc.simulate.stops.StopRules` acts on), 0 otherwise.

The state is the loop's (:attr:`labc.simulate.loop.ClosedLoop.n_states` values): the chained
form's six, then a dynamic controller's own (the flatness law's u1 and u1'). The kernels of the
planar machines, which integrate the machine's own state, are in :mod:`labc.compiled.machines`
(:func:`law_kernels` with ``plant="machine"``).
"""

from __future__ import annotations

import functools
from typing import Any

import numba

from labc.compiled.dop853 import CHECK_SIGNATURE, RHS_SIGNATURE, SCAN_SIGNATURE
from labc.compiled.kernels import (F_BOUND, F_GUARD, LAW_CASCADE, LAW_SIGMA, _labc_chained, runs_away,
                                   cascade_chained, flatness_chained, sigma_chained)

_options = dict(cache=True, error_model="numpy")
_inline = numba.njit(inline="always", **_options)


@_inline
def chained_derivative(y, u1, u2, out):
    """The chained form (1)-(3) at state ``y`` and inputs (u1, u2): the same arithmetic as ``ChainedForm.rhs``."""
    out[0] = y[3]
    out[1] = y[4]
    out[2] = y[5]
    out[3] = u1
    out[4] = u2
    out[5] = y[1] * u1


@_inline
def runaway(y, f, fp):
    """True when a state (the loop's, a controller's own included) or an input (f[3] = u1,
    f[4] = u2) is non-finite or past the bound."""
    return runs_away(y, f[3], f[4], fp[F_BOUND])


# -- LABC --------------------------------------------------------------------------------------
def _labc_chained_rhs(t, y, fp, ip, out):
    """The chained form driven by the LABC law."""
    D, N, u1, u2 = _labc_chained(t, y, fp, ip)
    chained_derivative(y, u1, u2, out)


def _labc_chained_check(t, y, f, fp, ip):
    """1: a state or an input runs away; 2: abs(N) >= guard abs(D); else 0."""
    if runaway(y, f, fp):
        return 1
    guard = fp[F_GUARD]
    if guard > 0.0:
        D, N, u1, u2 = _labc_chained(t, y, fp, ip)
        if not abs(N) < guard * abs(D):
            return 2
    return 0


# -- cascade (no singularity) ------------------------------------------------------------------
def _cascade_chained_rhs(t, y, fp, ip, out):
    """The chained form driven by the cascade law."""
    u1, u2 = cascade_chained(t, y, fp, ip)
    chained_derivative(y, u1, u2, out)


def _cascade_chained_check(t, y, f, fp, ip):
    """1: a state or an input runs away; else 0 (the law divides by nothing)."""
    return 1 if runaway(y, f, fp) else 0


# -- sigma (denominator xi1, numerator xi3) ----------------------------------------------------
def _sigma_chained_rhs(t, y, fp, ip, out):
    """The chained form driven by the sigma-process law."""
    u1, u2 = sigma_chained(t, y, fp, ip)
    chained_derivative(y, u1, u2, out)


def _sigma_chained_check(t, y, f, fp, ip):
    """1: a state or an input runs away; 2: abs(xi3) >= guard abs(xi1); else 0."""
    if runaway(y, f, fp):
        return 1
    guard = fp[F_GUARD]
    if guard > 0.0 and not abs(y[2]) < guard * abs(y[0]):
        return 2
    return 0


# -- flatness (a dynamic controller: states u1, u1'; denominator u1, numerator N) --------------
def _flatness_chained_rhs(t, y, fp, ip, out):
    """The chained form driven by the flatness law, then the rate of its states: (u1', w)."""
    u1, u2, N, w = flatness_chained(t, y, fp, ip)
    chained_derivative(y, u1, u2, out)
    out[6] = y[7]
    out[7] = w


def _flatness_chained_check(t, y, f, fp, ip):
    """1: a state or an input runs away; 2: abs(N) >= guard abs(D), D = u1 = y[6]; else 0."""
    if runaway(y, f, fp):
        return 1
    guard = fp[F_GUARD]
    if guard > 0.0:
        u1, u2, N, w = flatness_chained(t, y, fp, ip)
        if not abs(N) < guard * abs(u1):
            return 2
    return 0


# The right-hand sides for kernels that call them directly (inlined into them: the batch kernel).
labc_chained_rhs_direct = _inline(_labc_chained_rhs)
_cascade_rhs_direct = _inline(_cascade_chained_rhs)
_sigma_rhs_direct = _inline(_sigma_chained_rhs)
_flatness_rhs_direct = _inline(_flatness_chained_rhs)


@_inline
def baseline_rhs_direct(law, t, y, fp, ip, out):
    """The chained form driven by the baseline of code ``law`` (``labc.compiled.kernels.LAW_CODES``), inlined."""
    if law == LAW_CASCADE:
        _cascade_rhs_direct(t, y, fp, ip, out)
    elif law == LAW_SIGMA:
        _sigma_rhs_direct(t, y, fp, ip, out)
    else:
        _flatness_rhs_direct(t, y, fp, ip, out)


_LAWS = {"labc": (_labc_chained_rhs, _labc_chained_check),
         "cascade": (_cascade_chained_rhs, _cascade_chained_check),
         "sigma": (_sigma_chained_rhs, _sigma_chained_check),
         "flatness": (_flatness_chained_rhs, _flatness_chained_check)}


@functools.cache
def law_kernels(law: str, plant: str = "chained") -> tuple[Any, Any]:
    """The (rhs, check) pair of a law (``"labc"``, ``"cascade"``, ``"sigma"``, ``"flatness"``) for DOP853.

    ``plant``: ``"chained"`` (the chained form itself) or ``"machine"`` (a planar machine through
    its map, :mod:`labc.compiled.machines`). Compiled (or loaded from the disk cache) when
    first asked for.
    """
    if plant == "machine":
        from labc.compiled.machines import LAWS as machine_laws

        rhs, check = machine_laws[law]
    else:
        rhs, check = _LAWS[law]
    return numba.njit(RHS_SIGNATURE, **_options)(rhs), numba.njit(CHECK_SIGNATURE, **_options)(check)


@functools.cache
def scanned_kernel(law: str, plant: str = "chained") -> Any:
    """The value the step scan of a law looks at (``labc.compiled.dop853.advance``'s ``scanned``).

    The chained form's denominators are states (:func:`labc.compiled.dop853.component`); on a
    machine the sigma law's xi1 comes through the model's map.
    """
    from labc.compiled import dop853

    if plant == "machine":
        from labc.compiled.machines import SCANNED

        if law in SCANNED:
            return numba.njit(SCAN_SIGNATURE, **_options)(SCANNED[law])
    return dop853.component


def __getattr__(name: str) -> Any:
    # The names of the first interface: LABC's pair.
    if name == "labc_chained_rhs":
        return law_kernels("labc", "chained")[0]
    if name == "labc_chained_check":
        return law_kernels("labc", "chained")[1]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
