"""Numba kernels: the reference-program interpreter and the closed loops the compiled engine runs.

Every kernel is compiled once and cached on disk (``cache=True``); a scenario only brings
data (its reference programs and parameters), so a new scenario compiles nothing.

The LABC law inside these kernels is :func:`labc.controllers.labc_core.labc_core` itself,
compiled: the python engines call the same function on NumPy arrays.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from labc.compiled import programs as P
from labc.controllers.labc_core import labc_core, second_input_core

_jit = numba.njit(cache=True, error_model="numpy")
# The pieces of a right-hand side are inlined into their callers (Numba IR inlining): a call
# between separately compiled functions costs about 80 ns here, several times the law itself.
_inline = numba.njit(cache=True, error_model="numpy", inline="always")
labc_core_jit = _inline(labc_core)
second_input_jit = _inline(second_input_core)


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


# -- the LABC law on the chained form ---------------------------------------------------------
# fparams: a header of law parameters, the reference values (constant programs are filled in
# once; the time-varying ones are rewritten at every evaluation), the interpreter's stack (no
# allocation per evaluation), then the constants of the programs.
(F_K10, F_K11, F_K20, F_K21, F_K30, F_K31, F_REGULARISED, F_EPS, F_U1_MAX, F_U2_MAX, F_GUARD, F_BOUND,
 F_XI2_GIVEN, F_REFS_TIME) = range(14)
F_SCRATCH = 16
# The 13 programs: xi1_ref and derivatives 1..4, xi3_ref and 1..4, xi2_ref and 1..2.
N_PROGRAMS = 13
REFERENCE_ORDERS = {"xi1": 4, "xi3": 4, "xi2": 2}
#: Where the stack starts, and the constants (after the reference values and the stack).
F_STACK = F_SCRATCH + N_PROGRAMS
F_HEADER = F_STACK + P.STACK
# iparams: [V, the V programs that depend on time (padded to N_PROGRAMS), the N_PROGRAMS + 1
# program bounds (indices into iparams), instructions ...].
I_VARYING = 1
I_BOUNDS = I_VARYING + N_PROGRAMS
I_HEADER = I_BOUNDS + N_PROGRAMS + 1
#: The program of xi2_ref (its value is read by the summaries even when the law does not use it).
XI2_PROGRAM = 10


@_inline
def reference_value(ip, fp, p, t):
    """Program ``p`` (the k-th derivative of a reference, in the order above) at time ``t``."""
    return run_program(ip, fp, ip[I_BOUNDS + p], ip[I_BOUNDS + p + 1], t, fp, F_STACK)


@_inline
def labc_chained_signals(t, y, fp, ip):
    """The LABC law at (t, y): (D, N, xi2_ez, u1, u2), the references evaluated from their programs.

    The reference values live in ``fp[F_SCRATCH:F_STACK]``: only the programs that depend
    on time are run (xi2_ref's stay zero unless the planned rule uses them), and only when
    ``t`` differs from the time they were last run at (``fp[F_REFS_TIME]``).
    """
    if t != fp[F_REFS_TIME]:  # the references depend on t only: RK4's two stages at t + h/2 share them
        for j in range(ip[0]):
            p = ip[I_VARYING + j]
            fp[F_SCRATCH + p] = reference_value(ip, fp, p, t)
        fp[F_REFS_TIME] = t
    r = F_SCRATCH
    D, N, z, zd, zdd, u1 = labc_core_jit(y[0], y[1], y[2], y[3], y[4], y[5],
                                         fp[r], fp[r + 1], fp[r + 2], fp[r + 3], fp[r + 4],
                                         fp[r + 5], fp[r + 6], fp[r + 7], fp[r + 8], fp[r + 9],
                                         fp[r + 10], fp[r + 11], fp[r + 12],
                                         fp[F_K10], fp[F_K11], fp[F_K30], fp[F_K31],
                                         fp[F_REGULARISED] > 0.5, fp[F_EPS], fp[F_U1_MAX])
    u2 = second_input_jit(y[1], y[4], z, zd, zdd, fp[F_K20], fp[F_K21], fp[F_U2_MAX])
    return D, N, z, u1, u2


@_inline
def _labc_chained(t, y, fp, ip):
    """The LABC law at (t, y): (D, N, u1, u2)."""
    D, N, z, u1, u2 = labc_chained_signals(t, y, fp, ip)
    return D, N, u1, u2
