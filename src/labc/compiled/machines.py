"""The closed loops of the planar machines (the PPR arm, the hovercraft) as DOP853 right-hand sides and checks.

The integrated state is the loop's: the machine's ``(x, y, theta, x_dot, y_dot, theta_dot)``,
then a dynamic controller's own (the flatness law's u1 and u1'). One right-hand side per law,
for every machine, does what :meth:`labc.simulate.loop.ClosedLoop.rhs` does:

1. the machine state to chained coordinates through the controller's model of the machine
   (:func:`labc.plants.planar_core.to_chained_core` with the model's lam);
2. the law on them (the kernels' ``labc_law``, ``cascade_law``, ``sigma_law``, ``flatness_law``);
3. (u1, u2) to the machine's forces through the model's input map (the accelerations that
   give them, then the model's inverse dynamics), clipped at the input limits;
4. the true machine's forward dynamics under those forces.

Every formula is the plant's own scalar-core function (:mod:`labc.plants.planar_core`),
compiled; the machine's kind and parameters, true and model, and the force limits are data in
the parameter header (:mod:`labc.compiled.kernels`, ``F_INPUT_MAX1`` to ``F_MODEL``).

The check returns 3 (``LEFT_REGION``) when the true machine's validity margin
theta_max - |theta| is not positive at the step end (the Python side locates the border on the step's dense output with
:meth:`labc.simulate.stops.StopRules.border_crossed`), else 1 when a state or a force is
non-finite or past the divergence bound, else 2 when the law's ratio passed its threshold,
else 0: the order in which :func:`labc.simulate.continuous.run_continuous` looks at them.
"""

from __future__ import annotations

import numba
import numpy as np

from labc.compiled.kernels import (B_KIND, B_LAM, B_P0, B_P1, B_P2, B_P3, F_BOUND, F_GUARD, F_INPUT_MAX1,
                                   F_INPUT_MAX2, F_MODEL, F_THETA_MAX, F_TRUE, LEFT_REGION, PLANT_PPR, cascade_law,
                                   flatness_law, labc_law, runs_away, sigma_law)
from labc.plants.planar_core import (accelerations_from_chained_core, hovercraft_accelerations_core,
                                     hovercraft_forces_core, ppr_accelerations_core, ppr_forces_core,
                                     to_chained_core, validity_margin_core)

_options = dict(cache=True, error_model="numpy")
_inline = numba.njit(inline="always", **_options)
to_chained_jit = _inline(to_chained_core)
accelerations_from_chained_jit = _inline(accelerations_from_chained_core)
validity_margin_jit = _inline(validity_margin_core)
ppr_accelerations_jit = _inline(ppr_accelerations_core)
ppr_forces_jit = _inline(ppr_forces_core)
hovercraft_accelerations_jit = _inline(hovercraft_accelerations_core)
hovercraft_forces_jit = _inline(hovercraft_forces_core)


@_inline
def model_chained(y, fp):
    """The chained state of the machine state ``y[:6]`` through the model's map: (xi1, ..., xi3')."""
    return to_chained_jit(y[0], y[1], y[2], y[3], y[4], y[5], fp[F_MODEL + B_LAM])


@_inline
def machine_forces(y, fp, u1, u2):
    """The machine's two inputs for the chained inputs (u1, u2): the model's input map, then the limits.

    ``np.clip`` at the limits (inf where none), as :meth:`ClosedLoop.evaluate` saturates them.
    """
    b = F_MODEL
    th, w = y[2], y[5]
    xdd, ydd, thdd = accelerations_from_chained_jit(th, w, u1, u2, fp[b + B_LAM])
    if fp[b + B_KIND] == PLANT_PPR:
        F1, F2 = ppr_forces_jit(th, w, xdd, ydd, thdd, fp[b + B_P0], fp[b + B_P1], fp[b + B_P2], fp[b + B_P3])
    else:
        F1, F2 = hovercraft_forces_jit(th, xdd, ydd, thdd, fp[b + B_P0], fp[b + B_P1], fp[b + B_P2])
    lim1, lim2 = fp[F_INPUT_MAX1], fp[F_INPUT_MAX2]
    return np.minimum(np.maximum(F1, -lim1), lim1), np.minimum(np.maximum(F2, -lim2), lim2)


@_inline
def machine_derivative(y, fp, F1, F2, out):
    """The true machine's equations of motion under its inputs (F1, F2) into ``out[:6]`` (``PlanarMachine.rhs``)."""
    b = F_TRUE
    th, w = y[2], y[5]
    if fp[b + B_KIND] == PLANT_PPR:
        xdd, ydd, thdd = ppr_accelerations_jit(th, w, F1, F2, fp[b + B_P0], fp[b + B_P1], fp[b + B_P2],
                                               fp[b + B_P3], fp[b + B_LAM])
    else:
        xdd, ydd, thdd = hovercraft_accelerations_jit(th, F1, F2, fp[b + B_P0], fp[b + B_P1], fp[b + B_P2])
    out[0] = y[3]
    out[1] = y[4]
    out[2] = y[5]
    out[3] = xdd
    out[4] = ydd
    out[5] = thdd


@_inline
def left_region(y, fp):
    """True when the true machine's margin theta_max - |theta| is not positive (NaN included)."""
    return not validity_margin_jit(y[2], fp[F_THETA_MAX]) > 0.0


@_inline
def runaway(y, F1, F2, fp):
    """True when a loop state or a force is non-finite or past the bound (``StopRules.runaway``)."""
    return runs_away(y, F1, F2, fp[F_BOUND])


# -- LABC --------------------------------------------------------------------------------------
@_inline
def _labc(t, y, fp, ip):
    x0, x1, x2, x3, x4, x5 = model_chained(y, fp)
    D, N, z, u1, u2 = labc_law(t, x0, x1, x2, x3, x4, x5, fp, ip)
    F1, F2 = machine_forces(y, fp, u1, u2)
    return D, N, F1, F2


def _labc_machine_rhs(t, y, fp, ip, out):
    """A planar machine driven by the LABC law."""
    D, N, F1, F2 = _labc(t, y, fp, ip)
    machine_derivative(y, fp, F1, F2, out)


def _labc_machine_check(t, y, f, fp, ip):
    """3: the machine left its map's region; 1: a state or a force runs away; 2: abs(N) >= guard abs(D); else 0."""
    if left_region(y, fp):
        return LEFT_REGION
    D, N, F1, F2 = _labc(t, y, fp, ip)
    if runaway(y, F1, F2, fp):
        return 1
    guard = fp[F_GUARD]
    if guard > 0.0 and not abs(N) < guard * abs(D):
        return 2
    return 0


# -- cascade -----------------------------------------------------------------------------------
@_inline
def _cascade(t, y, fp, ip):
    x0, x1, x2, x3, x4, x5 = model_chained(y, fp)
    u1, u2 = cascade_law(t, x0, x1, x2, x3, x4, x5, fp, ip)
    return machine_forces(y, fp, u1, u2)


def _cascade_machine_rhs(t, y, fp, ip, out):
    """A planar machine driven by the cascade law."""
    F1, F2 = _cascade(t, y, fp, ip)
    machine_derivative(y, fp, F1, F2, out)


def _cascade_machine_check(t, y, f, fp, ip):
    """3: the machine left its map's region; 1: a state or a force runs away; else 0."""
    if left_region(y, fp):
        return LEFT_REGION
    F1, F2 = _cascade(t, y, fp, ip)
    return 1 if runaway(y, F1, F2, fp) else 0


# -- sigma (denominator: the model's xi1, numerator: its xi3) ------------------------------------
@_inline
def _sigma(t, y, fp, ip):
    x0, x1, x2, x3, x4, x5 = model_chained(y, fp)
    u1, u2 = sigma_law(t, x0, x1, x2, x3, x4, x5, fp, ip)
    F1, F2 = machine_forces(y, fp, u1, u2)
    return x0, x2, F1, F2


def _sigma_machine_rhs(t, y, fp, ip, out):
    """A planar machine driven by the sigma-process law."""
    x0, x2, F1, F2 = _sigma(t, y, fp, ip)
    machine_derivative(y, fp, F1, F2, out)


def _sigma_machine_check(t, y, f, fp, ip):
    """3: the machine left its map's region; 1: a state or a force runs away; 2: abs(xi3) >= guard abs(xi1); else 0."""
    if left_region(y, fp):
        return LEFT_REGION
    x0, x2, F1, F2 = _sigma(t, y, fp, ip)
    if runaway(y, F1, F2, fp):
        return 1
    guard = fp[F_GUARD]
    if guard > 0.0 and not abs(x2) < guard * abs(x0):
        return 2
    return 0


def _model_xi1(y, fp, ip, scan):
    """The scanned value of the sigma law on a machine: its denominator, xi1 of the model's map."""
    return model_chained(y, fp)[0]


# -- flatness (its states u1, u1' after the machine's six) -------------------------------------
@_inline
def _flatness(t, y, fp, ip):
    x0, x1, x2, x3, x4, x5 = model_chained(y, fp)
    u1, u2, N, w = flatness_law(t, x0, x1, x2, x3, x4, x5, y[6], y[7], fp, ip)
    F1, F2 = machine_forces(y, fp, u1, u2)
    return u1, N, w, F1, F2


def _flatness_machine_rhs(t, y, fp, ip, out):
    """A planar machine driven by the flatness law, then the rate of the law's states: (u1', w)."""
    u1, N, w, F1, F2 = _flatness(t, y, fp, ip)
    machine_derivative(y, fp, F1, F2, out)
    out[6] = y[7]
    out[7] = w


def _flatness_machine_check(t, y, f, fp, ip):
    """3: the machine left its map's region; 1: a state or a force runs away; 2: abs(N) >= guard abs(u1); else 0."""
    if left_region(y, fp):
        return LEFT_REGION
    u1, N, w, F1, F2 = _flatness(t, y, fp, ip)
    if runaway(y, F1, F2, fp):
        return 1
    guard = fp[F_GUARD]
    if guard > 0.0 and not abs(N) < guard * abs(u1):
        return 2
    return 0


#: The (rhs, check) functions of each law on a machine, compiled by :func:`labc.compiled.loops.law_kernels`.
LAWS = {"labc": (_labc_machine_rhs, _labc_machine_check),
        "cascade": (_cascade_machine_rhs, _cascade_machine_check),
        "sigma": (_sigma_machine_rhs, _sigma_machine_check),
        "flatness": (_flatness_machine_rhs, _flatness_machine_check)}
#: The scanned-value functions (``labc.compiled.dop853.SCAN_SIGNATURE``) of the laws whose zeros are scanned.
SCANNED = {"sigma": _model_xi1}
