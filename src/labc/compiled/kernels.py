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
labc_core_jit = _jit(labc_core)
second_input_jit = _jit(second_input_core)


@_jit
def run_program(ops, consts, start, stop, t, stack):
    """Value of the program ``ops[start:stop]`` at time ``t`` (``stack`` is scratch space)."""
    sp = 0
    i = start
    while i < stop:
        op = ops[i]
        a = ops[i + 1]
        i += 2
        if op == P.CONST:
            stack[sp] = consts[a]
            sp += 1
        elif op == P.TIME:
            stack[sp] = t
            sp += 1
        elif op <= P.POW:  # binary operators
            y = stack[sp - 1]
            x = stack[sp - 2]
            sp -= 1
            if op == P.ADD:
                stack[sp - 1] = x + y
            elif op == P.SUB:
                stack[sp - 1] = x - y
            elif op == P.MUL:
                stack[sp - 1] = x * y
            elif op == P.DIV:
                stack[sp - 1] = x / y
            else:
                stack[sp - 1] = x ** y
        elif op == P.NEG:
            stack[sp - 1] = -stack[sp - 1]
        elif op == P.POLY:
            x = stack[sp - 1]
            m = int(consts[a])
            acc = consts[a + m]
            for j in range(m - 2, -1, -1):
                acc = acc * x + consts[a + 1 + j]
            stack[sp - 1] = acc
        elif op == P.TRUNC:
            if not t < consts[a]:
                stack[sp - 1] = 0.0
        else:
            x = stack[sp - 1]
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
            stack[sp - 1] = x
    return stack[0]


@_jit
def eval_programs(ops, bounds, consts, t, out, stack):
    """Every program at time ``t`` into ``out`` (one value per program)."""
    for p in range(bounds.shape[0] - 1):
        out[p] = run_program(ops, consts, bounds[p], bounds[p + 1], t, stack)


# -- the LABC law on the chained form ---------------------------------------------------------
# fparams: a header of law parameters, scratch space for the reference values and the
# interpreter's stack (no allocation per evaluation), then the constants of the programs.
F_K10, F_K11, F_K20, F_K21, F_K30, F_K31, F_REGULARISED, F_EPS, F_U1_MAX, F_U2_MAX, F_GUARD, F_BOUND = range(12)
F_SCRATCH = 16
# iparams: [number of programs P, P + 1 program bounds (indices into iparams), instructions ...].
# The 13 programs: xi1_ref and derivatives 1..4, xi3_ref and 1..4, xi2_ref and 1..2.
N_PROGRAMS = 13
REFERENCE_ORDERS = {"xi1": 4, "xi3": 4, "xi2": 2}
#: Where the stack starts, and the constants (after the reference values and the stack).
F_STACK = F_SCRATCH + N_PROGRAMS
F_HEADER = F_STACK + P.STACK


@_jit
def _labc_chained(t, y, fp, ip):
    """The LABC law at (t, y): (D, N, u1, u2), the references evaluated from their programs.

    ``ip[0]`` programs are run (10 when xi2_ref is not used: its values stay zero).
    """
    refs = fp[F_SCRATCH:F_STACK]
    stack = fp[F_STACK:F_HEADER]
    for p in range(ip[0]):
        refs[p] = run_program(ip, fp, ip[1 + p], ip[2 + p], t, stack)
    D, N, z, zd, zdd, u1 = labc_core_jit(y[0], y[1], y[2], y[3], y[4], y[5],
                                         refs[0], refs[1], refs[2], refs[3], refs[4],
                                         refs[5], refs[6], refs[7], refs[8], refs[9],
                                         refs[10], refs[11], refs[12],
                                         fp[F_K10], fp[F_K11], fp[F_K30], fp[F_K31],
                                         fp[F_REGULARISED] > 0.5, fp[F_EPS], fp[F_U1_MAX])
    u2 = second_input_jit(y[1], y[4], z, zd, zdd, fp[F_K20], fp[F_K21], fp[F_U2_MAX])
    return D, N, u1, u2
