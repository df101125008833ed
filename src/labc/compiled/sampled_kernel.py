"""The Numba kernel of the compiled sampled engine (:mod:`labc.compiled.sampled`).

Imported only when a sampled run is compiled: importing it compiles the kernel, or loads it
from Numba's disk cache. Every formula in it is a python engine's scalar-core function,
compiled: the LABC law (:func:`~labc.controllers.labc_core.labc_core`,
:func:`~labc.controllers.labc_core.second_input_core`), the backward differences
(:func:`~labc.controllers.labc_core.backward_differences_core`), the chained form's exact
hold (:func:`~labc.plants.chained_form.zero_order_hold_core`), a machine's maps, inverse and
forward dynamics (:mod:`labc.plants.planar_core`, through :mod:`labc.compiled.machines`), the
RK4 sub-step (:func:`~labc.plants.base.rk4_stage_core`, :func:`~labc.plants.base.rk4_update_core`)
and the rounding level of a denominator (:func:`~labc.simulate.record.rounding_core`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from labc.compiled.kernels import (F_EPS, F_K10, F_K11, F_K20, F_K21, F_K30, F_K31, F_REGULARISED, F_SCRATCH,
                                   F_U1_MAX, F_U2_MAX, beyond, labc_core_jit, refresh_references, second_input_jit)
from labc.compiled.machines import left_region, machine_derivative, machine_forces, model_chained
from labc.compiled.sampled import (DECIDE, DONE, I_BACKWARD, I_COUNT, I_EVALUATED, I_K, I_LAST_DEFINITE, I_MACHINE,
                                   I_N, I_NOISE, I_STOP_AT_ZEROS, I_SUBSTEPS, LEFT_REGION, S_BOUND, S_T0,
                                   S_Z1, S_Z2)
from labc.controllers.labc_core import backward_differences_core
from labc.plants.base import rk4_stage_core, rk4_update_core
from labc.plants.chained_form import zero_order_hold_core
from labc.simulate.record import rounding_core

_inline = numba.njit(cache=True, error_model="numpy", inline="always")
backward_jit = _inline(backward_differences_core)
hold_jit = _inline(zero_order_hold_core)
stage_jit = _inline(rk4_stage_core)
update_jit = _inline(rk4_update_core)
rounding_jit = _inline(rounding_core)


@_inline
def _measured(k, x, fp, si, sf, noise):
    """The chained state the law reads at sample ``k`` (:meth:`ClosedLoop.controller_state`): the model's map of
    a machine's state, or the chained state with the sample's noise added (:meth:`MeasurementNoise.evaluate`)."""
    if si[I_MACHINE] == 1:
        c0, c1, c2, c3, c4, c5 = model_chained(x, fp)
    else:
        c0, c1, c2, c3, c4, c5 = x[0], x[1], x[2], x[3], x[4], x[5]
    if si[I_NOISE] == 1:
        c0, c1, c2 = c0 + noise[k, 0], c1 + noise[k, 1], c2 + noise[k, 2]
        c3, c4, c5 = c3 + noise[k, 3], c4 + noise[k, 4], c5 + noise[k, 5]
    return c0, c1, c2, c3, c4, c5


@_inline
def _evaluate(k, t, X, U, S, fp, ip, si, sf, noise):
    """Sample ``k``: the law with its memory (:meth:`LabcController.evaluate`), the held input into ``U[k]`` and
    the signals (xi2_ez, D, N) into ``S[k]`` (:meth:`ClosedLoop.evaluate`). Returns D."""
    x = X[k]
    c0, c1, c2, c3, c4, c5 = _measured(k, x, fp, si, sf, noise)
    refresh_references(t[k], fp, ip)
    r = F_SCRATCH
    D, N, z, zd, zdd, u1 = labc_core_jit(c0, c1, c2, c3, c4, c5,
                                         fp[r], fp[r + 1], fp[r + 2], fp[r + 3], fp[r + 4],
                                         fp[r + 5], fp[r + 6], fp[r + 7], fp[r + 8], fp[r + 9],
                                         fp[r + 10], fp[r + 11], fp[r + 12],
                                         fp[F_K10], fp[F_K11], fp[F_K30], fp[F_K31],
                                         fp[F_REGULARISED] > 0.5, fp[F_EPS], fp[F_U1_MAX])
    if si[I_BACKWARD] == 1:
        zd, zdd = backward_jit(z, sf[S_Z1], sf[S_Z2], si[I_COUNT], sf[S_T0])
        si[I_COUNT] = min(si[I_COUNT] + 1, 2)
        sf[S_Z2] = sf[S_Z1]
        sf[S_Z1] = z
    u2 = second_input_jit(c1, c4, z, zd, zdd, fp[F_K20], fp[F_K21], fp[F_U2_MAX])
    if si[I_MACHINE] == 1:
        u1, u2 = machine_forces(x, fp, u1, u2)
    U[k, 0] = u1
    U[k, 1] = u2
    S[k, 0] = z
    S[k, 1] = D
    S[k, 2] = N
    return D


@_inline
def _hold(k, t, X, U, fp, si, work):
    """X[k + 1]: the state after the input U[k] is held from t[k] to t[k + 1] (:meth:`ClosedLoop.hold_step`).

    The chained form's exact flow, or a machine's ``hold_substeps`` classical RK4 steps of its
    equations of motion (:meth:`Plant.hold_step`); ``work`` is scratch space, shape (5, 6).
    """
    h = t[k + 1] - t[k]
    x = X[k]
    out = X[k + 1]
    u1, u2 = U[k, 0], U[k, 1]
    if si[I_MACHINE] == 0:
        out[0], out[1], out[2], out[3], out[4], out[5] = hold_jit(x[0], x[1], x[2], x[3], x[4], x[5], u1, u2, h)
        return
    y, k1, k2, k3, k4 = work[0], work[1], work[2], work[3], work[4]
    n = si[I_SUBSTEPS]
    dt = h / n
    for i in range(6):
        out[i] = x[i]
    for _ in range(n):
        machine_derivative(out, fp, u1, u2, k1)
        for i in range(6):
            y[i] = stage_jit(out[i], dt / 2, k1[i])
        machine_derivative(y, fp, u1, u2, k2)
        for i in range(6):
            y[i] = stage_jit(out[i], dt / 2, k2[i])
        machine_derivative(y, fp, u1, u2, k3)
        for i in range(6):
            y[i] = stage_jit(out[i], dt, k3[i])
        machine_derivative(y, fp, u1, u2, k4)
        for i in range(6):
            out[i] = update_jit(out[i], dt, k1[i], k2[i], k3[i], k4[i])


@numba.njit(cache=True, error_model="numpy")
def sampled_advance(fp, ip, si, sf, t, X, U, S, noise, end):
    """Run the samples ``si[I_K]`` up to ``end`` (exclusive); return DONE, DECIDE or LEFT_REGION.

    Each sample is evaluated (unless ``si[I_EVALUATED]``: it was, and Python decided it goes
    on), then held to the next. The kernel returns DECIDE, before the hold, at a sample where
    :meth:`labc.simulate.sampled.SampledRun.decide` could end the run: a non-finite input, a
    state or input past the bound ``sf[S_BOUND]``, or (when zeros stop the run) a definite
    denominator of the other sign than the last definite one. It returns LEFT_REGION when the
    hold from ``si[I_K]`` took a machine out of its map's region. ``si[I_K]`` is kept up to
    date: the samples before it are complete.
    """
    n = si[I_N]
    bound = sf[S_BOUND]
    work = np.empty((5, 6))
    k = si[I_K]
    while k < end:
        si[I_K] = k
        if si[I_EVALUATED] == 0:
            D = _evaluate(k, t, X, U, S, fp, ip, si, sf, noise)
            definite = math.isfinite(D) and abs(D) > rounding_jit(D)
            last = si[I_LAST_DEFINITE]
            decide = (si[I_STOP_AT_ZEROS] == 1 and definite and last >= 0 and (D > 0.0) != (S[last, 1] > 0.0))
            for i in range(X.shape[1]):
                decide = decide or beyond(X[k, i], bound)
            decide = decide or beyond(U[k, 0], bound) or beyond(U[k, 1], bound)
            if decide:
                si[I_EVALUATED] = 1
                return DECIDE
            if definite:
                si[I_LAST_DEFINITE] = k
        si[I_EVALUATED] = 0
        if k + 1 < n:
            _hold(k, t, X, U, fp, si, work)
            if si[I_MACHINE] == 1 and left_region(X[k + 1], fp):
                return LEFT_REGION
        k += 1
    si[I_K] = k
    return DONE
