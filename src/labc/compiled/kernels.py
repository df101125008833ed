"""Numba kernels: the reference-program interpreter and the closed loops the compiled engine runs.

Every kernel is compiled once and cached on disk (``cache=True``); a scenario only brings
data (its reference programs and parameters), so a new scenario compiles nothing.

The laws inside these kernels are the python engines' own functions, compiled: LABC's
:func:`labc.controllers.labc_core.labc_core`, and the baselines' :func:`~labc.controllers.cascade.cascade_core`,
:func:`~labc.controllers.sigma.sigma_core` and :func:`~labc.controllers.flatness.flatness_core`;
the python engines call the same functions on NumPy arrays. Each law is written here on the
chained state as scalars (``labc_law``, ``cascade_law``, ``sigma_law``, ``flatness_law``), so
that the kernels of the chained form (:mod:`labc.compiled.loops`) and of the planar machines
(:mod:`labc.compiled.machines`, which map the machine's state to chained coordinates first)
call the same function.
"""

from __future__ import annotations

import math

import numba

from labc.compiled import programs as P
from labc.controllers.cascade import cascade_core
from labc.controllers.flatness import flatness_core
from labc.controllers.labc_core import labc_core, second_input_core
from labc.controllers.sigma import sigma_core
from labc.simulate.record import beyond_core

_jit = numba.njit(cache=True, error_model="numpy")
# The pieces of a right-hand side are inlined into their callers (Numba IR inlining): a call
# between separately compiled functions costs about 80 ns here, several times the law itself.
_inline = numba.njit(cache=True, error_model="numpy", inline="always")
labc_core_jit = _inline(labc_core)
second_input_jit = _inline(second_input_core)
cascade_core_jit = _inline(cascade_core)
sigma_core_jit = _inline(sigma_core)
flatness_core_jit = _inline(flatness_core)
beyond = _inline(beyond_core)


@_inline
def runs_away(y, u1, u2, bound):
    """True when a state of ``y`` or one of the two inputs is non-finite or past the bound: the divergence
    rule (:func:`labc.simulate.record.runaway`) that every kernel hands back to Python on."""
    for i in range(y.size):
        if beyond(y[i], bound):
            return True
    return beyond(u1, bound) or beyond(u2, bound)


@_inline
def run_program(ops, consts, start, stop, t, stack, base):
    """Value of the program ``ops[start:stop]`` at time ``t`` (``stack[base:]`` is scratch space).

    The stack is an offset into an array, not a slice of it: a slice would cost a
    reference count per call.
    """
    sp = 0
    i = start
    while i < stop:
        op = ops[i]
        a = ops[i + 1]
        i += 2
        if op == P.CONST:
            stack[base + sp] = consts[a]
            sp += 1
        elif op == P.TIME:
            stack[base + sp] = t
            sp += 1
        elif op <= P.POW:  # binary operators
            y = stack[base + sp - 1]
            x = stack[base + sp - 2]
            sp -= 1
            if op == P.ADD:
                stack[base + sp - 1] = x + y
            elif op == P.SUB:
                stack[base + sp - 1] = x - y
            elif op == P.MUL:
                stack[base + sp - 1] = x * y
            elif op == P.DIV:
                stack[base + sp - 1] = x / y
            else:
                stack[base + sp - 1] = x ** y
        elif op == P.NEG:
            stack[base + sp - 1] = -stack[base + sp - 1]
        elif op == P.POLY:
            x = stack[base + sp - 1]
            m = int(consts[a])
            acc = consts[a + m]
            for j in range(m - 2, -1, -1):
                acc = acc * x + consts[a + 1 + j]
            stack[base + sp - 1] = acc
        elif op == P.TRUNC:
            if not t < consts[a]:
                stack[base + sp - 1] = 0.0
        elif op == P.UNTIL:
            if not t < consts[a]:
                return 0.0
        else:
            x = stack[base + sp - 1]
            if op == P.SIN:
                x = math.sin(x)
            elif op == P.COS:
                x = math.cos(x)
            elif op == P.TAN:
                x = math.tan(x)
            elif op == P.EXP:
                x = math.exp(x)
            elif op == P.LOG:
                x = math.log(x) if x > 0 else (-math.inf if x == 0 else math.nan)
            elif op == P.SQRT:
                x = math.sqrt(x) if x >= 0 else math.nan
            elif op == P.TANH:
                x = math.tanh(x)
            elif op == P.SINH:
                x = math.sinh(x)
            elif op == P.COSH:
                x = math.cosh(x)
            elif op == P.ATAN:
                x = math.atan(x)
            elif op == P.ASIN:
                x = math.asin(x) if -1.0 <= x <= 1.0 else math.nan
            elif op == P.ACOS:
                x = math.acos(x) if -1.0 <= x <= 1.0 else math.nan
            elif op == P.ERF:
                x = math.erf(x)
            elif op == P.ABS:
                x = abs(x)
            elif op == P.ASINH:
                x = math.asinh(x)
            elif op == P.ACOSH:
                x = math.acosh(x) if x >= 1.0 else math.nan
            elif op == P.ATANH:
                x = math.atanh(x) if -1.0 < x < 1.0 else math.nan
            stack[base + sp - 1] = x
    return stack[base]


@_jit
def eval_programs(ops, bounds, consts, t, out, stack):
    """Every program at time ``t`` into ``out`` (one value per program)."""
    for p in range(bounds.shape[0] - 1):
        out[p] = run_program(ops, consts, bounds[p], bounds[p + 1], t, stack, 0)


# -- the parameters of a law and its plant ----------------------------------------------------
# fparams: a header (the fields every law's kernels read, the law's own parameters, then the
# plant block: the machine's kind, parameters and input limits), the reference values (constant programs are filled in once; the time-varying ones are rewritten
# at every evaluation), the interpreter's stack (no allocation per evaluation), then the
# constants of the programs. Which law a header belongs to is its F_LAW code; the engine
# builds it for the law of the loop (``labc.compiled.engine.compiled_parameters``).
(F_LAW, F_GUARD, F_BOUND, F_REFS_TIME, F_XI2_GIVEN) = range(5)
#: Where the law's own parameters start (at most F_PLANT_BLOCK - F_PARAMS of them).
F_PARAMS = 5
#: Where the plant block starts (below).
F_PLANT_BLOCK = 16
LAW_LABC, LAW_CASCADE, LAW_SIGMA, LAW_FLATNESS = range(4)
#: The law code of each compiled controller.
LAW_CODES = {"labc": LAW_LABC, "cascade": LAW_CASCADE, "sigma": LAW_SIGMA, "flatness": LAW_FLATNESS}
# LABC: the gains, the rule (1: c + M D / (D^2 + eps^2), 0: the ratio), epsilon and the limits.
(F_K10, F_K11, F_K20, F_K21, F_K30, F_K31, F_REGULARISED, F_EPS, F_U1_MAX, F_U2_MAX) = range(F_PARAMS, F_PARAMS + 10)
# cascade: k10, k11, q0..q3.
(F_CASCADE_K10, F_CASCADE_K11, F_CASCADE_Q0, F_CASCADE_Q1, F_CASCADE_Q2, F_CASCADE_Q3) = range(F_PARAMS, F_PARAMS + 6)
# sigma: lam, gam, g0..g3.
(F_SIGMA_LAM, F_SIGMA_GAM, F_SIGMA_G0, F_SIGMA_G1, F_SIGMA_G2, F_SIGMA_G3) = range(F_PARAMS, F_PARAMS + 6)
# flatness: a0..a3, b0..b3.
(F_FLAT_A0, F_FLAT_A1, F_FLAT_A2, F_FLAT_A3, F_FLAT_B0, F_FLAT_B1, F_FLAT_B2, F_FLAT_B3) = range(F_PARAMS, F_PARAMS + 8)
#: The plant block (read by the machines' kernels, :mod:`labc.compiled.machines`; zeros for the
#: chained form): the limits on the machine's two inputs (inf: none), the true machine's
#: theta_max, then two blocks of PLANT_FIELDS, the true machine's (integrated) and the
#: controller's model of it (its maps); each block: [kind code, lam, parameters...] (PPR: m1,
#: m2, m3, l; hovercraft: m, J, d).
(F_INPUT_MAX1, F_INPUT_MAX2, F_THETA_MAX) = range(F_PLANT_BLOCK, F_PLANT_BLOCK + 3)
PLANT_FIELDS = 6
F_TRUE = F_PLANT_BLOCK + 3
F_MODEL = F_TRUE + PLANT_FIELDS
#: Offsets in a plant block.
(B_KIND, B_LAM, B_P0, B_P1, B_P2, B_P3) = range(PLANT_FIELDS)
PLANT_CHAINED, PLANT_PPR, PLANT_HOVERCRAFT = range(3)
#: The plant code of each compiled plant kind.
PLANT_CODES = {"chained": PLANT_CHAINED, "ppr": PLANT_PPR, "hovercraft": PLANT_HOVERCRAFT}
F_SCRATCH = F_MODEL + PLANT_FIELDS
#: The code a machine's check returns when the machine left the region of its map (the chained
#: form's checks return 1, a runaway, and 2, the ratio past its threshold, as the machines' do).
LEFT_REGION = 3
#: At most this many programs (LABC's 13: xi1_ref and derivatives 1..4, xi3_ref and 1..4, xi2_ref and 1..2).
N_PROGRAMS = 13
#: The reference programs of each law, in this order (the k-th derivative of each name): the ones
#: it reads, then the ones only a batch's summary reads (its errors e1..e3 need xi1_ref, xi3_ref
#: and xi2_ref, given or xi3_ref'' / xi1_ref''); the engine runs those only when asked
#: (``labc.compiled.engine.compiled_parameters``).
REFERENCE_ORDERS = {"xi1": 4, "xi3": 4, "xi2": 2}
CASCADE_REFERENCE_ORDERS = {"xi1": 2, "xi3": 1, "xi2": 2}
SIGMA_REFERENCE_ORDERS = {"xi1": 2, "xi3": 2, "xi2": 0}
FLATNESS_REFERENCE_ORDERS = {"xi1": 4, "xi3": 4, "xi2": 0}
LAW_REFERENCE_ORDERS = {"labc": REFERENCE_ORDERS, "cascade": CASCADE_REFERENCE_ORDERS,
                        "sigma": SIGMA_REFERENCE_ORDERS, "flatness": FLATNESS_REFERENCE_ORDERS}
#: Where the stack starts, and the constants (after the reference values and the stack).
F_STACK = F_SCRATCH + N_PROGRAMS
F_HEADER = F_STACK + P.STACK
# iparams: [V, the V programs that depend on time (padded to N_PROGRAMS), the N_PROGRAMS + 1
# program bounds (indices into iparams; a law with fewer programs repeats the last bound),
# instructions ...].
I_VARYING = 1
I_BOUNDS = I_VARYING + N_PROGRAMS
I_HEADER = I_BOUNDS + N_PROGRAMS + 1
#: LABC's program of xi2_ref (its value is read by the summaries even when the law does not use it).
XI2_PROGRAM = 10


@_inline
def _program_value(ip, fp, p, t):
    """Program ``p`` at time ``t``: its instructions in ``ip``, its constants and stack in ``fp``."""
    return run_program(ip, fp, ip[I_BOUNDS + p], ip[I_BOUNDS + p + 1], t, fp, F_STACK)


@_jit
def reference_value(ip, fp, p, t):
    """Program ``p`` (the k-th derivative of a reference, in the law's order) at time ``t``."""
    return _program_value(ip, fp, p, t)


@_jit
def _run_varying(t, fp, ip):
    """The programs that depend on time, at ``t``, into ``fp[F_SCRATCH:F_STACK]``.

    Compiled once and called: the interpreter inlined into every law evaluation of every
    kernel made Numba's compilation of the batch kernels take minutes (each inlined copy is
    expanded and typed again), for a call that costs a few nanoseconds per evaluation.
    """
    for j in range(ip[0]):
        p = ip[I_VARYING + j]
        fp[F_SCRATCH + p] = _program_value(ip, fp, p, t)
    fp[F_REFS_TIME] = t


@_inline
def refresh_references(t, fp, ip):
    """The reference values at ``t`` in ``fp[F_SCRATCH:F_STACK]``.

    Only the programs that depend on time are run, and only when ``t`` differs from the time
    they were last run at (``fp[F_REFS_TIME]``): RK4's two stages at t + h/2 share them.
    """
    if t != fp[F_REFS_TIME]:
        if ip[0] > 0:  # constant references (positioning): no call at all
            _run_varying(t, fp, ip)
        else:
            fp[F_REFS_TIME] = t


# -- the LABC law on the chained form ---------------------------------------------------------
@_inline
def labc_law(t, x0, x1, x2, x3, x4, x5, fp, ip):
    """The LABC law at time ``t`` and chained state ``(x0, ..., x5)``: (D, N, xi2_ez, u1, u2).

    The references are evaluated from their programs; xi2_ref's values stay zero unless the
    planned rule uses them.
    """
    refresh_references(t, fp, ip)
    r = F_SCRATCH
    D, N, z, zd, zdd, u1 = labc_core_jit(x0, x1, x2, x3, x4, x5,
                                         fp[r], fp[r + 1], fp[r + 2], fp[r + 3], fp[r + 4],
                                         fp[r + 5], fp[r + 6], fp[r + 7], fp[r + 8], fp[r + 9],
                                         fp[r + 10], fp[r + 11], fp[r + 12],
                                         fp[F_K10], fp[F_K11], fp[F_K30], fp[F_K31],
                                         fp[F_REGULARISED] > 0.5, fp[F_EPS], fp[F_U1_MAX])
    u2 = second_input_jit(x1, x4, z, zd, zdd, fp[F_K20], fp[F_K21], fp[F_U2_MAX])
    return D, N, z, u1, u2


@_inline
def labc_chained_signals(t, y, fp, ip):
    """The LABC law at (t, y), ``y`` the chained state: (D, N, xi2_ez, u1, u2) (:func:`labc_law`)."""
    return labc_law(t, y[0], y[1], y[2], y[3], y[4], y[5], fp, ip)


@_inline
def _labc_chained(t, y, fp, ip):
    """The LABC law at (t, y): (D, N, u1, u2)."""
    D, N, z, u1, u2 = labc_chained_signals(t, y, fp, ip)
    return D, N, u1, u2


# -- the baselines on the chained form (continuous runs) ----------------------------------------
@_inline
def cascade_law(t, x0, x1, x2, x3, x4, x5, fp, ip):
    """The cascade law (:func:`labc.controllers.cascade.cascade_core`) at chained state ``(x0, ..., x5)``: (u1, u2).

    The programs, in :data:`CASCADE_REFERENCE_ORDERS`: xi1_ref 0..2, xi3_ref 0..1, xi2_ref 0..2.
    """
    refresh_references(t, fp, ip)
    r = F_SCRATCH
    return cascade_core_jit(x0, x1, x2, x3, x4, x5,
                            fp[r], fp[r + 1], fp[r + 2], fp[r + 3], fp[r + 4], fp[r + 5], fp[r + 6], fp[r + 7],
                            fp[F_CASCADE_K10], fp[F_CASCADE_K11],
                            fp[F_CASCADE_Q0], fp[F_CASCADE_Q1], fp[F_CASCADE_Q2], fp[F_CASCADE_Q3])


@_inline
def cascade_chained(t, y, fp, ip):
    """The cascade law at (t, y), ``y`` the chained state: (u1, u2)."""
    return cascade_law(t, y[0], y[1], y[2], y[3], y[4], y[5], fp, ip)


@_inline
def sigma_law(t, x0, x1, x2, x3, x4, x5, fp, ip):
    """The sigma-process law (:func:`labc.controllers.sigma.sigma_core`) at chained state ``(x0, ..., x5)``: (u1, u2).

    Its denominator and numerator are the states xi1 = x0 and xi3 = x2.
    """
    u1, u2, z, zd = sigma_core_jit(x0, x1, x2, x3, x4, x5,
                                   fp[F_SIGMA_LAM], fp[F_SIGMA_GAM],
                                   fp[F_SIGMA_G0], fp[F_SIGMA_G1], fp[F_SIGMA_G2], fp[F_SIGMA_G3])
    return u1, u2


@_inline
def sigma_chained(t, y, fp, ip):
    """The sigma-process law at (t, y), ``y`` the chained state: (u1, u2)."""
    return sigma_law(t, y[0], y[1], y[2], y[3], y[4], y[5], fp, ip)


@_inline
def flatness_law(t, x0, x1, x2, x3, x4, x5, x6, x7, fp, ip):
    """The flatness law (:func:`labc.controllers.flatness.flatness_core`): (u1, u2, N, w).

    ``(x0, ..., x5)`` is the chained state, ``x6, x7`` the controller's u1 and u1'; its
    denominator is u1 = x6. The programs, in :data:`FLATNESS_REFERENCE_ORDERS`: xi1_ref
    0..4, xi3_ref 0..4.
    """
    refresh_references(t, fp, ip)
    r = F_SCRATCH
    return flatness_core_jit(x0, x1, x2, x3, x4, x5, x6, x7,
                             fp[r], fp[r + 1], fp[r + 2], fp[r + 3], fp[r + 4],
                             fp[r + 5], fp[r + 6], fp[r + 7], fp[r + 8], fp[r + 9],
                             fp[F_FLAT_A0], fp[F_FLAT_A1], fp[F_FLAT_A2], fp[F_FLAT_A3],
                             fp[F_FLAT_B0], fp[F_FLAT_B1], fp[F_FLAT_B2], fp[F_FLAT_B3])


@_inline
def flatness_chained(t, y, fp, ip):
    """The flatness law at (t, y): ``y`` the loop state, the chained state then u1 and u1' (y[6], y[7])."""
    return flatness_law(t, y[0], y[1], y[2], y[3], y[4], y[5], y[6], y[7], fp, ip)
