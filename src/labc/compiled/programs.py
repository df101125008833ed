"""References as programs: their values and derivatives compiled once, evaluated by one kernel.

A reference's k-th derivative becomes a short postfix *program* (opcodes and constants in
two arrays) that :func:`run_program`, a single Numba kernel cached on disk, evaluates. So a
new scenario costs no compilation at all: only its programs are new, and they are data.

Each kind of reference emits the very arithmetic its NumPy evaluation performs, in the same
order (polynomials by Horner's rule, sums from zero, products by the Leibniz rule, planned
polynomials in the scaled time s = t / scale and zero from the horizon on), so compiled and
python engines agree to the last bits; expressions in t are compiled from the SymPy trees of
their exact symbolic derivatives (the python path evaluates the same trees through
``lambdify``, so there they agree to rounding). A reference that cannot be compiled (a special
function without a kernel, a batched plan) raises :class:`NotCompilable`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# Opcodes. Each instruction is a pair (opcode, argument) in the int64 program array.
CONST, TIME, ADD, SUB, MUL, DIV, POW, NEG, POLY, TRUNC, UNTIL = range(11)
SIN, COS, TAN, EXP, LOG, SQRT, TANH, SINH, COSH, ATAN, ASIN, ACOS, ERF, ABS, ASINH, ACOSH, ATANH = range(20, 37)

_UNARY = {"sin": SIN, "cos": COS, "tan": TAN, "exp": EXP, "log": LOG, "sqrt": SQRT, "tanh": TANH, "sinh": SINH,
          "cosh": COSH, "atan": ATAN, "asin": ASIN, "acos": ACOS, "erf": ERF, "Abs": ABS, "asinh": ASINH,
          "acosh": ACOSH, "atanh": ATANH}
#: Largest stack a program may need (programs are checked against it when built).
STACK = 64


class NotCompilable(Exception):
    """A reference has no compiled form (the message says which piece): use the python engine."""


@dataclass
class Program:
    """Instructions being assembled: (opcode, argument) pairs and the constants they use."""

    ops: list[int] = field(default_factory=list)
    consts: list[float] = field(default_factory=list)
    depth: int = 0
    peak: int = 0

    def emit(self, op: int, arg: int = 0, push: int = 0) -> None:
        self.ops += [op, arg]
        self.depth += push
        self.peak = max(self.peak, self.depth)

    def const(self, value: float) -> None:
        self.consts.append(float(value))
        self.emit(CONST, len(self.consts) - 1, +1)

    def time(self) -> None:
        self.emit(TIME, 0, +1)

    def binary(self, op: int) -> None:
        self.emit(op, 0, -1)

    def unary(self, op: int) -> None:
        self.emit(op, 0, 0)

    def poly(self, coefficients: np.ndarray) -> None:
        """Horner's rule on the value on top of the stack, ascending coefficients.

        Coefficients of shape ``(B, m)`` (one polynomial per batch member) become constants
        of one value per member: the program is the same for every member.
        """
        coefficients = np.asarray(coefficients, dtype=float)
        m = coefficients.shape[-1]
        self.consts.append(float(m))
        start = len(self.consts) - 1
        if coefficients.ndim == 1:
            self.consts += [float(c) for c in coefficients]
        else:
            self.consts += [coefficients[:, j].copy() for j in range(m)]
        self.emit(POLY, start, 0)

    def until(self, horizon: float) -> None:
        """End the program with the value 0 when t >= horizon (a whole program that is 0 past it)."""
        self.consts.append(float(horizon))
        self.emit(UNTIL, len(self.consts) - 1, 0)

    def replay(self, ops: list[int], consts: list[float], peak: int) -> None:
        """Append a program made on its own (one value pushed, ``peak`` its deepest stack)."""
        offset = len(self.consts)
        self.consts += [float(c) for c in consts]
        for op, arg in zip(ops[0::2], ops[1::2]):
            self.ops += [op, arg + offset if op in (CONST, POLY, TRUNC, UNTIL) else arg]
        self.peak = max(self.peak, self.depth + peak)
        self.depth += 1

    def trunc(self, horizon: float) -> None:
        """Replace the top of the stack by 0 when t >= horizon."""
        self.consts.append(float(horizon))
        self.emit(TRUNC, len(self.consts) - 1, 0)


def emit_reference(prog: Program, ref, order: int) -> None:
    """Append the program of derivative ``order`` of ``ref`` (a :class:`labc.references.Reference`)."""
    from labc.references import base
    from labc.references.planner import TruncatedPolynomial

    if isinstance(ref, base.Constant):
        prog.const(ref.value if order == 0 else 0.0)
    elif isinstance(ref, base.Polynomial):
        prog.time()
        prog.poly(ref._derivative_coefficients[order])
    elif isinstance(ref, TruncatedPolynomial):
        prog.time()
        prog.const(ref.scale)
        prog.binary(DIV)
        ders = ref._ders[order]
        prog.poly(ders if ders.ndim == 1 else ders.reshape(-1, ders.shape[-1]))  # a batch: one row per member
        prog.trunc(ref.horizon)
    elif isinstance(ref, base.Sinusoid):
        scale = ref.amplitude  # amplitude omega^k, multiplied as the NumPy evaluation does
        for _ in range(order):
            scale *= ref.omega
        sign = -1.0 if order % 4 >= 2 else 1.0
        prog.const(sign * scale)
        prog.const(ref.omega)
        prog.time()
        prog.binary(MUL)
        prog.const(ref.phase)
        prog.binary(ADD)
        prog.unary(SIN if order % 2 == 0 else COS)
        prog.binary(MUL)
    elif isinstance(ref, base.Exponential):
        scale = ref.amplitude
        for _ in range(order):
            scale *= ref.rate
        prog.const(scale)
        prog.const(ref.rate)
        prog.time()
        prog.binary(MUL)
        prog.unary(EXP)
        prog.binary(MUL)
    elif isinstance(ref, base.Sum):
        prog.const(0.0)
        for term in ref.terms:
            emit_reference(prog, term, order)
            prog.binary(ADD)
    elif isinstance(ref, base.Product):
        prog.const(0.0)
        for k in range(order + 1):
            prog.const(math.comb(order, k))
            emit_reference(prog, ref.a, k)
            prog.binary(MUL)
            emit_reference(prog, ref.b, order - k)
            prog.binary(MUL)
            prog.binary(ADD)
    elif isinstance(ref, base.ExpressionReference):
        kept = ref.cached_program(order)  # from the reference cache: no SymPy needed
        if isinstance(kept, str):
            raise NotCompilable(kept)
        if kept is not None:
            prog.replay(*kept)
        else:
            emit_sympy(prog, ref.symbolic_derivatives[order])
    else:
        raise NotCompilable(f"{type(ref).__name__} has no compiled form")


def emit_sympy(prog: Program, expr) -> None:
    """Append the program of a SymPy expression in the time symbol t (left to right, as written)."""
    import sympy

    from labc.references.expression import T

    if expr == T:
        prog.time()
    elif expr.is_Number or expr in (sympy.pi, sympy.E):
        value = complex(expr.evalf(17))
        if value.imag != 0 or not math.isfinite(value.real):
            raise NotCompilable(f"the constant {expr} is not a finite real number")
        prog.const(value.real)
    elif isinstance(expr, sympy.Add) or isinstance(expr, sympy.Mul):
        op = ADD if isinstance(expr, sympy.Add) else MUL
        args = expr.args
        emit_sympy(prog, args[0])
        for arg in args[1:]:
            emit_sympy(prog, arg)
            prog.binary(op)
    elif isinstance(expr, sympy.Pow):
        base_, exponent = expr.args
        if exponent == -1:
            prog.const(1.0)
            emit_sympy(prog, base_)
            prog.binary(DIV)
        elif exponent == sympy.Rational(1, 2):
            emit_sympy(prog, base_)
            prog.unary(SQRT)
        else:
            emit_sympy(prog, base_)
            emit_sympy(prog, exponent)
            prog.binary(POW)
    elif isinstance(expr, sympy.Function) and type(expr).__name__ in _UNARY and len(expr.args) == 1:
        emit_sympy(prog, expr.args[0])
        prog.unary(_UNARY[type(expr).__name__])
    elif isinstance(expr, sympy.Piecewise) and len(expr.args) == 2 and expr.args[1][1] == sympy.true:
        (a, cond), (b, _) = expr.args
        if not (isinstance(cond, sympy.StrictLessThan) and cond.lhs == T and cond.rhs.is_Number and b == 0):
            raise NotCompilable(f"the condition {cond} of a piecewise reference")
        emit_sympy(prog, a)
        prog.trunc(float(cond.rhs))
    else:
        raise NotCompilable(f"{type(expr).__name__} ({str(expr)[:40]}) has no compiled form")


@dataclass(frozen=True)
class ReferencePrograms:
    """The programs of a set of references, packed for a kernel.

    Attributes
    ----------
    ops : ndarray of int64
        All instructions, program after program.
    bounds : ndarray of int64, shape (P + 1,)
        Program p is ``ops[bounds[p]:bounds[p + 1]]``.
    consts : ndarray of float64, shape (C,) or (B, C)
        The constants every program indexes.
    layout : tuple of (str, int)
        (reference name, derivative order) of each program, in order.
    """

    ops: np.ndarray
    bounds: np.ndarray
    consts: np.ndarray
    layout: tuple[tuple[str, int], ...]


def reference_layout(orders: dict[str, int]) -> tuple[tuple[str, int], ...]:
    """The (reference, derivative) of each program :func:`compile_references` makes for ``orders``, in order."""
    return tuple((name, k) for name, order in orders.items() for k in range(order + 1))


def compile_references(references, orders: dict[str, int]) -> ReferencePrograms:
    """Programs for derivatives ``0..orders[name]`` of each reference a controller reads.

    A reference the task does not give (xi2 when only xi1 and xi3 are) compiles to zeros;
    :class:`NotCompilable` when one cannot be compiled.
    """
    from labc.references.planner import TruncatedPolynomial

    ops: list[int] = []
    consts: list[float] = []
    bounds = [0]
    for name, order in orders.items():
        ref = references.get(name)
        for k in range(order + 1):
            prog = Program(consts=consts)
            if ref is None:
                prog.const(0.0)
            elif isinstance(ref, TruncatedPolynomial):
                prog.until(ref.horizon)  # the plan is over: 0, without evaluating the polynomial
                emit_reference(prog, ref, k)
            else:
                emit_reference(prog, ref, k)
            if prog.peak > STACK:
                raise NotCompilable(f"reference {name}: derivative {k} needs a stack of {prog.peak} > {STACK}")
            ops += prog.ops
            consts = prog.consts
            bounds.append(len(ops))
    rows = {np.shape(c)[0] for c in consts if np.ndim(c)}
    if len(rows) > 1:
        raise NotCompilable(f"references batched with different sizes {sorted(rows)}")
    if rows:  # a batch: one row of constants per member
        size = rows.pop()
        table = np.column_stack([np.broadcast_to(np.asarray(c, dtype=np.float64), (size,)) for c in consts])
    else:
        table = np.array(consts if consts else [0.0], dtype=np.float64)
    return ReferencePrograms(ops=np.array(ops, dtype=np.int64), bounds=np.array(bounds, dtype=np.int64),
                             consts=table, layout=reference_layout(orders))
