"""Reference trajectories with exact time derivatives up to fourth order.

Controllers for the second-order chained form need the reference and its
derivatives (up to the fourth for flatness-based feed-forward), evaluated at
many time points during a simulation.  The primitive references below
therefore use hand-written numeric derivative formulas (no SymPy at evaluation
time); only :class:`ExpressionReference` uses SymPy, once at construction, to
differentiate and lambdify.
"""

from __future__ import annotations

import importlib
import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from numbers import Real
from typing import Any

import numpy as np
import numpy.polynomial.polynomial as npoly
from numpy.typing import ArrayLike

from labc import limits

from . import cache
from ._lazy import sympy
from .expression import ExpressionError, check_real_expression, parse_expression
from .expression import time_symbol as _t

__all__ = [
    "MAX_ORDER",
    "Reference",
    "Constant",
    "Polynomial",
    "Sinusoid",
    "Exponential",
    "Sum",
    "Product",
    "ExpressionReference",
    "to_reference",
    "admissible_xi3",
]

#: Highest derivative order any reference provides.
MAX_ORDER = 4


def _check_order(order: Any) -> int:
    # bool is an int subclass; order=True is almost certainly a mistake.
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)):
        raise ValueError(f"order must be an integer in 0..{MAX_ORDER}, got {order!r}")
    order = int(order)
    if not 0 <= order <= MAX_ORDER:
        raise ValueError(f"order must be in 0..{MAX_ORDER}, got {order}")
    return order


def _check_number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, Real):
        raise TypeError(f"{what} must be a real number, got {type(value).__name__}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{what} must be finite, got {number!r}")
    return number


def _sym_number(value: float) -> sympy.Expr:
    """Exact SymPy integer for integral floats (cleaner formulas), else a Float."""
    if value.is_integer() and abs(value) < 2**53:
        return sympy.Integer(int(value))
    return sympy.Float(value)


def _fmt(value: float) -> str:
    return repr(int(value)) if value.is_integer() and abs(value) < 1e15 else repr(value)


class Reference(ABC):
    """A scalar reference signal r(t) with exact derivatives up to 4th order.

    Subclasses are immutable.  Arithmetic with ``+``, ``-``, ``*`` (and unary
    ``-``) builds :class:`Sum` and :class:`Product` references; plain numbers
    are coerced to :class:`Constant`.
    """

    __slots__ = ()

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable")

    def _set(self, name: str, value: Any) -> None:
        # Only constructors use this, bypassing the immutability guard.
        object.__setattr__(self, name, value)

    @abstractmethod
    def _init_args(self) -> tuple[Any, ...]:
        """Constructor arguments that rebuild this reference."""

    def __reduce__(self) -> tuple[Any, ...]:
        # Rebuild through the constructor: the default slot-state protocol
        # would go through the blocked __setattr__ (and lambdified functions
        # do not pickle), so copy/pickle/multiprocessing need this.
        return (type(self), self._init_args())

    # -- evaluation ----------------------------------------------------------
    def derivatives(self, t: ArrayLike, order: int = MAX_ORDER) -> np.ndarray:
        """Value and time derivatives at ``t``.

        Parameters
        ----------
        t : float or array_like
            Time(s), any shape.
        order : int, default 4
            Highest derivative order, 0..4.

        Returns
        -------
        numpy.ndarray
            float64 array of shape ``(order + 1,) + numpy.shape(t)``; row ``k``
            is the ``k``-th time derivative.

        Raises
        ------
        ValueError
            If ``order`` is not an integer in 0..4.
        """
        order = _check_order(order)
        tt = np.asarray(t, dtype=np.float64)
        out = np.empty((order + 1,) + tt.shape, dtype=np.float64)
        self._fill(tt, order, out)
        return out

    @abstractmethod
    def _fill(self, t: np.ndarray, order: int, out: np.ndarray) -> None:
        """Write derivatives 0..order at float array ``t`` into ``out``."""

    def magnitudes(self, t: ArrayLike, order: int = MAX_ORDER, values: np.ndarray | None = None) -> np.ndarray:
        """Magnitude of the terms each derivative is summed from, same shape as :meth:`derivatives`.

        The rounding error of a computed derivative is about machine epsilon times this. It
        exceeds the magnitude of the value where terms cancel (a polynomial near a root):
        the crossing analysis uses it to tell a sign from rounding noise. The default is the
        magnitude of the value itself (``values``, the derivatives at ``t`` when the caller has
        them, saves computing them again).
        """
        return np.abs(self.derivatives(t, order) if values is None else values)

    def __call__(self, t: ArrayLike) -> np.ndarray | np.float64:
        """Value of the reference at ``t`` (same shape as ``t``).

        Parameters
        ----------
        t : float or array_like
            Time(s), any shape.

        Returns
        -------
        numpy.float64 or numpy.ndarray
            r(t); a scalar for scalar ``t``.
        """
        return self.derivatives(t, 0)[0]

    @abstractmethod
    def to_sympy(self) -> sympy.Expr:
        """Symbolic form of the reference in the time symbol :data:`T`.

        Returns
        -------
        sympy.Expr
            Expression in :data:`labc.references.T`.
        """

    # -- arithmetic ------------------------------------------------------
    def __add__(self, other: Any) -> Reference:
        other = _coerce_operand(other)
        if other is NotImplemented:
            return NotImplemented
        return Sum(self, other)

    def __radd__(self, other: Any) -> Reference:
        other = _coerce_operand(other)
        if other is NotImplemented:
            return NotImplemented
        return Sum(other, self)

    def __sub__(self, other: Any) -> Reference:
        other = _coerce_operand(other)
        if other is NotImplemented:
            return NotImplemented
        return Sum(self, -other)

    def __rsub__(self, other: Any) -> Reference:
        other = _coerce_operand(other)
        if other is NotImplemented:
            return NotImplemented
        return Sum(other, -self)

    def __mul__(self, other: Any) -> Reference:
        other = _coerce_operand(other)
        if other is NotImplemented:
            return NotImplemented
        return Product(self, other)

    def __rmul__(self, other: Any) -> Reference:
        other = _coerce_operand(other)
        if other is NotImplemented:
            return NotImplemented
        return Product(other, self)

    def __neg__(self) -> Reference:
        return Product(Constant(-1.0), self)

    def __pos__(self) -> Reference:
        return self


def _coerce_operand(value: Any) -> Reference | Any:
    """Operand coercion for arithmetic: Reference stays, real numbers -> Constant."""
    if isinstance(value, Reference):
        return value
    if isinstance(value, Real) and not isinstance(value, bool):
        return Constant(value)
    return NotImplemented


class Constant(Reference):
    """Constant reference r(t) = value.

    Parameters
    ----------
    value : float
        The constant value.
    """

    __slots__ = ("value",)

    def __init__(self, value: float) -> None:
        self._set("value", _check_number(value, "Constant value"))

    def _fill(self, t: np.ndarray, order: int, out: np.ndarray) -> None:
        out[0] = self.value
        out[1:] = 0.0

    def to_sympy(self) -> sympy.Expr:
        return _sym_number(self.value)

    def _init_args(self) -> tuple[Any, ...]:
        return (self.value,)

    def __repr__(self) -> str:
        return f"Constant({_fmt(self.value)})"

    def __neg__(self) -> Constant:
        return Constant(-self.value)


class Polynomial(Reference):
    """Polynomial reference c0 + c1 t + c2 t**2 + ... (ascending coefficients).

    Parameters
    ----------
    coefficients : sequence of float
        Coefficients in ascending order of power; at least one.
    """

    __slots__ = ("coefficients", "_derivative_coefficients")

    def __init__(self, coefficients: ArrayLike) -> None:
        if isinstance(coefficients, (str, bytes)):
            raise TypeError("Polynomial coefficients must be a sequence of numbers, got str")
        coeffs = np.array(coefficients, dtype=np.float64)
        if coeffs.ndim != 1 or coeffs.size == 0:
            raise ValueError(
                "Polynomial coefficients must be a non-empty 1-D sequence, "
                f"got shape {coeffs.shape}"
            )
        if not np.all(np.isfinite(coeffs)):
            raise ValueError("Polynomial coefficients must be finite")
        coeffs.setflags(write=False)
        self._set("coefficients", coeffs)
        # Precompute derivative coefficient arrays once; polyder of a
        # constant gives [0.], which keeps polyval well defined.
        ders = [coeffs]
        for _ in range(MAX_ORDER):
            ders.append(npoly.polyder(ders[-1]))
        self._set("_derivative_coefficients", tuple(ders))

    def _fill(self, t: np.ndarray, order: int, out: np.ndarray) -> None:
        for k in range(order + 1):
            out[k] = npoly.polyval(t, self._derivative_coefficients[k])

    def magnitudes(self, t: ArrayLike, order: int = MAX_ORDER, values: np.ndarray | None = None) -> np.ndarray:
        order = _check_order(order)
        tt = np.abs(np.asarray(t, dtype=np.float64))
        return np.stack([npoly.polyval(tt, np.abs(self._derivative_coefficients[k])) for k in range(order + 1)])

    def to_sympy(self) -> sympy.Expr:
        return sympy.Add(*(_sym_number(float(c)) * _t()**k for k, c in enumerate(self.coefficients)))

    def _init_args(self) -> tuple[Any, ...]:
        return (self.coefficients.tolist(),)

    def __repr__(self) -> str:
        return f"Polynomial([{', '.join(_fmt(float(c)) for c in self.coefficients)}])"


class Sinusoid(Reference):
    """Sinusoidal reference A sin(omega t + phase).

    Parameters
    ----------
    amplitude : float
        Amplitude A.
    omega : float
        Angular frequency in rad per time unit.
    phase : float, default 0.0
        Phase in rad.
    """

    __slots__ = ("amplitude", "omega", "phase")

    def __init__(self, amplitude: float, omega: float, phase: float = 0.0) -> None:
        self._set("amplitude", _check_number(amplitude, "Sinusoid amplitude"))
        self._set("omega", _check_number(omega, "Sinusoid omega"))
        self._set("phase", _check_number(phase, "Sinusoid phase"))

    def _fill(self, t: np.ndarray, order: int, out: np.ndarray) -> None:
        theta = self.omega * t + self.phase
        sin_cos = (np.sin(theta), np.cos(theta) if order >= 1 else None)
        # d^k/dt^k sin(theta) = omega^k * (sin, cos, -sin, -cos)[k % 4].
        scale = self.amplitude
        for k in range(order + 1):
            sign = -1.0 if k % 4 >= 2 else 1.0
            out[k] = (sign * scale) * sin_cos[k % 2]
            scale *= self.omega

    def to_sympy(self) -> sympy.Expr:
        arg = _sym_number(self.omega) * _t() + _sym_number(self.phase)
        return _sym_number(self.amplitude) * sympy.sin(arg)

    def _init_args(self) -> tuple[Any, ...]:
        return (self.amplitude, self.omega, self.phase)

    def __repr__(self) -> str:
        return (
            f"Sinusoid(amplitude={_fmt(self.amplitude)}, omega={_fmt(self.omega)}, "
            f"phase={_fmt(self.phase)})"
        )


class Exponential(Reference):
    """Exponential reference A exp(rate t).

    Parameters
    ----------
    amplitude : float
        Amplitude A.
    rate : float
        Rate (negative for decay).
    """

    __slots__ = ("amplitude", "rate")

    def __init__(self, amplitude: float, rate: float) -> None:
        self._set("amplitude", _check_number(amplitude, "Exponential amplitude"))
        self._set("rate", _check_number(rate, "Exponential rate"))

    def _fill(self, t: np.ndarray, order: int, out: np.ndarray) -> None:
        value = np.exp(self.rate * t)
        scale = self.amplitude
        for k in range(order + 1):
            out[k] = scale * value
            scale *= self.rate

    def to_sympy(self) -> sympy.Expr:
        return _sym_number(self.amplitude) * sympy.exp(_sym_number(self.rate) * _t())

    def _init_args(self) -> tuple[Any, ...]:
        return (self.amplitude, self.rate)

    def __repr__(self) -> str:
        return f"Exponential(amplitude={_fmt(self.amplitude)}, rate={_fmt(self.rate)})"


class Sum(Reference):
    """Sum of references; the derivative of a sum is the sum of derivatives.

    Parameters
    ----------
    *terms : Reference, float or str
        Terms; numbers and strings are converted with :func:`to_reference`.
        Nested sums are flattened.  No terms gives the zero reference.
    """

    __slots__ = ("terms",)

    def __init__(self, *terms: Reference | float | str) -> None:
        flat: list[Reference] = []
        for term in terms:
            ref = to_reference(term)
            # Flatten so a + b + c is one Sum, which keeps repr readable.
            flat.extend(ref.terms if isinstance(ref, Sum) else (ref,))
        self._set("terms", tuple(flat))

    def _fill(self, t: np.ndarray, order: int, out: np.ndarray) -> None:
        out[...] = 0.0
        for term in self.terms:
            out += term.derivatives(t, order)

    def magnitudes(self, t: ArrayLike, order: int = MAX_ORDER, values: np.ndarray | None = None) -> np.ndarray:
        return sum(term.magnitudes(t, order) for term in self.terms)

    def to_sympy(self) -> sympy.Expr:
        return sympy.Add(*(term.to_sympy() for term in self.terms))

    def _init_args(self) -> tuple[Any, ...]:
        return self.terms

    def __repr__(self) -> str:
        return f"Sum({', '.join(repr(term) for term in self.terms)})"


class Product(Reference):
    """Product a(t) b(t), differentiated with the Leibniz rule.

    Parameters
    ----------
    a, b : Reference, float or str
        Factors; numbers and strings are converted with :func:`to_reference`.
    """

    __slots__ = ("a", "b")

    def __init__(self, a: Reference | float | str, b: Reference | float | str) -> None:
        self._set("a", to_reference(a))
        self._set("b", to_reference(b))

    def _fill(self, t: np.ndarray, order: int, out: np.ndarray) -> None:
        da = self.a.derivatives(t, order)
        db = self.b.derivatives(t, order)
        # (ab)^(n) = sum_k C(n, k) a^(k) b^(n-k)
        for n in range(order + 1):
            out[n] = sum(math.comb(n, k) * da[k] * db[n - k] for k in range(n + 1))

    def magnitudes(self, t: ArrayLike, order: int = MAX_ORDER, values: np.ndarray | None = None) -> np.ndarray:
        ma, mb = self.a.magnitudes(t, order), self.b.magnitudes(t, order)
        return np.stack([sum(math.comb(n, k) * ma[k] * mb[n - k] for k in range(n + 1)) for n in range(order + 1)])

    def to_sympy(self) -> sympy.Expr:
        return self.a.to_sympy() * self.b.to_sympy()

    def _init_args(self) -> tuple[Any, ...]:
        return (self.a, self.b)

    def __repr__(self) -> str:
        return f"Product({self.a!r}, {self.b!r})"


class ExpressionReference(Reference):
    """Reference given by a formula in ``t``, differentiated symbolically.

    The formula is differentiated up to 4th order once at construction and
    each derivative is lambdified for NumPy, so evaluation costs no SymPy.

    Parameters
    ----------
    expr : str or sympy.Expr
        Formula text (parsed safely by :func:`parse_expression`) or a SymPy
        expression in :data:`T`.  A free symbol named ``t`` without the
        ``real`` assumption is replaced by :data:`T`.

    Attributes
    ----------
    text : str
        Source text, or ``str(expr)`` for SymPy input.
    expr : sympy.Expr
        The expression in :data:`T`.

    Raises
    ------
    ExpressionError
        If the text is rejected or the expression is not a real expression in
        ``t`` alone.
    TypeError
        If ``expr`` is neither ``str`` nor a SymPy expression.
    """

    __slots__ = ("text", "_expr", "_source", "_symbolic", "_functions", "_programs", "_srepr", "_numpy_only")

    def __init__(self, expr: str | sympy.Expr) -> None:
        if isinstance(expr, str):
            entry = cache.load("expr", [expr])
            if entry is not None:  # made before: no SymPy (labc.references.cache)
                self._from_entry(expr, entry)
                return
        self._build(expr)
        if isinstance(expr, str) and self._numpy_only:
            entry = cache.entry_for(self._functions, self._symbolic)
            if entry is not None:
                cache.store("expr", [expr], entry)

    def _build(self, expr: str | sympy.Expr) -> None:
        """Parse or check, differentiate and lambdify (SymPy's part of the construction)."""
        if isinstance(expr, str):
            text = expr
            parsed = parse_expression(expr)
        elif isinstance(expr, sympy.Basic):
            if not isinstance(expr, sympy.Expr):
                raise ExpressionError(
                    f"expression {str(expr)[:60]!r}: {type(expr).__name__} is not a scalar "
                    "expression; give a SymPy expression in t"
                )
            text = _text_of(expr)
            nodes = limits.count_nodes(expr, limits.MAX_EXPRESSION_NODES)
            if nodes > limits.MAX_EXPRESSION_NODES:
                raise ExpressionError(
                    f"expression {text[:60]!r}: has more than {limits.MAX_EXPRESSION_NODES} nodes "
                    "(labc.limits.MAX_EXPRESSION_NODES, see docs/limits.md); simplify it"
                )
            # Accept sympy.Symbol("t") made without real=True: same intent.
            loose = {s for s in expr.free_symbols if s.name == "t" and s != _t()}
            parsed = expr.subs({s: _t() for s in loose}) if loose else expr
            if parsed.has(sympy.Integral):
                raise ExpressionError(
                    f"expression {text[:60]!r}: contains an unevaluated Integral; give a "
                    "closed-form expression"
                )
            check_real_expression(parsed, text)
        else:
            raise TypeError(
                f"ExpressionReference needs a str or sympy.Expr, got {type(expr).__name__}"
            )
        # SymPy's work on user text can take long on a short formula: it runs in a worker
        # process with a time limit (labc.limits.DIFFERENTIATION_TIMEOUT). Sums of simple
        # terms (most references) have small derivatives and are differentiated here.
        if _is_simple(parsed):
            symbolic = _symbolic_derivatives(parsed, text)
        else:
            try:
                symbolic = limits.bounded_call(_symbolic_derivatives, (parsed, text),
                                               limits.DIFFERENTIATION_TIMEOUT)
            except limits.BoundedCallError as exc:
                raise _sympy_failure(exc, f"expression {text[:60]!r}", "differentiating it",
                                     "DIFFERENTIATION_TIMEOUT", "simplify the formula") from None
        self._finish(expr, text, parsed, symbolic)

    @classmethod
    def _from_derivatives(cls, expr: sympy.Expr, symbolic: tuple[sympy.Expr, ...]) -> ExpressionReference:
        """The reference of a checked SymPy expression whose derivatives are already known."""
        ref = cls.__new__(cls)
        ref._finish(expr, _text_of(expr), expr, symbolic)
        return ref

    def _finish(self, source: str | sympy.Expr, text: str, parsed: sympy.Expr,
                symbolic: tuple[sympy.Expr, ...]) -> None:
        """Lambdify the derivatives (bounded in size by the worker), try them, set the attributes."""
        # cse=True shares common subexpressions between terms (faster calls).
        # SciPy before NumPy so special functions (erf, Si, ...) that
        # admissible_xi3 integrals produce map to scipy.special.
        try:
            modules = _lambdify_modules(symbolic)
            functions = tuple(sympy.lambdify(_t(), d, modules=modules, cse=True) for d in symbolic)
        except (RecursionError, MemoryError):
            raise ExpressionError(
                f"expression {text[:60]!r}: its derivatives are too large to evaluate; simplify it"
            ) from None
        except Exception as exc:  # noqa: BLE001 - SymPy's printers raise many kinds
            message = " ".join(str(exc).split())[:120]
            raise ExpressionError(
                f"expression {text[:60]!r}: cannot be turned into NumPy code "
                f"({type(exc).__name__}: {message}); rewrite it with the allowed functions"
            ) from None
        _smoke_test(functions, text)
        self._set("text", text)
        self._set("_expr", parsed)
        self._set("_source", source)
        self._set("_symbolic", tuple(symbolic))
        self._set("_functions", functions)
        self._set("_programs", None)
        self._set("_srepr", None)
        self._set("_numpy_only", modules != ["scipy", "numpy"])

    def _from_entry(self, source: str | None, entry: dict[str, Any]) -> None:
        """Set up from a cache entry: the NumPy code and programs; the SymPy forms when asked for."""
        self._set("text", entry.get("text", source))
        self._set("_expr", None)
        self._set("_source", source)
        self._set("_symbolic", None)
        self._set("_functions", cache.functions_from(entry["sources"]))
        self._set("_programs", tuple(entry["programs"]))
        self._set("_srepr", entry.get("srepr"))
        self._set("_numpy_only", True)

    def _symbols(self) -> tuple[sympy.Expr, tuple[sympy.Expr, ...]]:
        """The expression and its derivatives, made by SymPy now for a reference that came from the cache."""
        if self._symbolic is None:
            if isinstance(self._source, str):
                fresh = ExpressionReference.__new__(ExpressionReference)
                fresh._build(self._source)
                expr, symbolic = fresh._expr, fresh._symbolic
            else:  # an admissible xi3: SymPy's own exact form of it, built from its checked srepr (no eval)
                expr = expression_from_srepr(self._srepr)
                symbolic = _symbolic_derivatives(expr, self.text)
            self._set("_expr", expr)
            self._set("_symbolic", tuple(symbolic))
        return self._expr, self._symbolic

    @property
    def expr(self) -> sympy.Expr:
        """The expression in :data:`T`."""
        return self._symbols()[0]

    @property
    def symbolic_derivatives(self) -> tuple[sympy.Expr, ...]:
        """The expression and its symbolic derivatives of order 1..4."""
        return self._symbols()[1]

    def cached_program(self, order: int) -> Any:
        """The compiled-engine program of derivative ``order`` kept in the cache: ``[ops, consts, peak]``,
        a string (why there is none), or None (not kept: make it from :attr:`symbolic_derivatives`)."""
        return None if self._programs is None else self._programs[order]

    def _fill(self, t: np.ndarray, order: int, out: np.ndarray) -> None:
        for k in range(order + 1):
            out[k] = _as_real(self._functions[k](t), t.shape)

    def to_sympy(self) -> sympy.Expr:
        return self.expr

    def _init_args(self) -> tuple[Any, ...]:
        return (self._source if self._source is not None else self.expr,)

    def __repr__(self) -> str:
        return f"ExpressionReference({self.text!r})"


def _lambdify_modules(symbolic: tuple[sympy.Expr, ...]) -> list[Any]:
    """``["scipy", "numpy"]`` when SciPy's printer writes SciPy names for some derivative, else ``[numpy]``.

    Without a SciPy name the code printed is the same either way, and so are the values;
    leaving SciPy out spares importing scipy.special, and the NumPy module object (not the
    name) spares ``from numpy import *``, which loads every NumPy submodule.
    """
    from sympy.printing.numpy import SciPyPrinter

    printer = SciPyPrinter()  # strict: a function it does not know raises (lambdify finds it in scipy.special)
    try:
        needs_scipy = any("scipy" in printer.doprint(d) for d in symbolic)
    except Exception:  # noqa: BLE001 - any printing trouble: the full module list, as before
        needs_scipy = True
    return ["scipy", "numpy"] if needs_scipy else [np]


def expression_from_srepr(text: str) -> sympy.Expr:
    """The expression of an ``srepr`` that :func:`labc.references.cache.is_sympy_repr` accepts.

    Built by calling the named SymPy classes on the numbers of the syntax tree, never by
    evaluating the text (a cache file is data): ``sympy.sympify`` would run any Python in it.

    Raises
    ------
    ExpressionError
        When the text is not such an ``srepr``.
    """
    import ast

    if not cache.is_sympy_repr(text):
        raise ExpressionError("the cached form of an admissible xi3 is not one labc writes; delete the cache "
                              "folder (labc.references.cache.cache_dir()) and run again")
    calls = {name: getattr(sympy, name) for name in cache.SREPR_CALLS}
    names = {name: getattr(sympy, name) for name in cache.SREPR_NAMES}

    def value(node: ast.AST) -> Any:
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, ast.UnaryOp):  # a negative integer
            return -value(node.operand)
        if isinstance(node, ast.Name):
            return names[node.id]
        if node.func.id == "Symbol":
            return _t()
        return calls[node.func.id](*(value(a) for a in node.args), **{k.arg: value(k.value) for k in node.keywords})

    return value(ast.parse(text, mode="eval").body)


def _text_of(expr: sympy.Basic) -> str:
    """``str(expr)``, or a placeholder when SymPy cannot print it (too deep)."""
    try:
        return str(expr)
    except RecursionError:
        return f"<{type(expr).__name__} too deep to print>"


def _is_simple(expr: sympy.Expr) -> bool:
    """True for a sum of at most 20 terms, each a number times t**k (integer k) times at most one
    allowed function of a linear argument a*t + b (a and b numbers).

    The 4th derivative of such a sum has a few terms per term, so SymPy computes it in
    milliseconds: it needs no worker process.
    """
    terms = sympy.Add.make_args(expr)
    if len(terms) > 20:
        return False
    for term in terms:
        functions = 0
        for factor in sympy.Mul.make_args(term):
            if factor.is_Number or factor == _t():
                continue
            if factor.is_Pow and factor.base == _t() and factor.exp.is_Integer:
                continue
            if isinstance(factor, sympy.Function) and len(factor.args) == 1 and factor.func in _simple_functions():
                a, b = sympy.Wild("a", exclude=[_t()]), sympy.Wild("b", exclude=[_t()])
                match = factor.args[0].match(a * _t() + b)
                if match is None or not all(v.is_Number for v in match.values()):
                    return False
                functions += 1
                continue
            return False
        if functions > 1:
            return False
    return True


def _simple_functions() -> tuple[Any, ...]:
    """The functions whose derivatives stay small (SymPy objects, so made when SymPy is loaded)."""
    return (sympy.sin, sympy.cos, sympy.exp, sympy.sinh, sympy.cosh)


def _symbolic_derivatives(parsed: sympy.Expr, text: str) -> tuple[sympy.Expr, ...]:
    """The expression and its derivatives of order 1..4, each at most MAX_EXPRESSION_NODES nodes.

    Runs in the worker of :func:`labc.limits.bounded_call`. A derivative predicted (from
    the growth of the orders before it) to be more than twice the limit is refused before
    SymPy computes it.
    """
    limit = limits.MAX_EXPRESSION_NODES
    symbolic = [parsed]
    sizes = [limits.count_nodes(parsed, limit)]
    if sizes[0] > limit:
        raise _too_large(text, 0)
    for order in range(1, MAX_ORDER + 1):
        if len(sizes) >= 2 and sizes[-2] > 0:
            predicted = sizes[-1] * sizes[-1] / sizes[-2]
            if predicted > 2 * limit:
                raise _too_large(text, order, f"would have about {predicted:.2g} nodes (predicted from the "
                                              f"{sizes[-1]} of order {order - 1}),")
        symbolic.append(sympy.diff(symbolic[-1], _t()))
        sizes.append(limits.count_nodes(symbolic[-1], limit))
        if sizes[-1] > limit:
            raise _too_large(text, order)
    if any(d.has(sympy.DiracDelta) for d in symbolic):
        # e.g. abs(t) = sqrt(t**2): its derivatives are not functions.
        raise ExpressionError(
            f"expression {text[:60]!r}: is not {MAX_ORDER} times differentiable (its "
            "derivatives contain DiracDelta, e.g. from sqrt(t**2)); use a smooth formula"
        )
    return tuple(symbolic)


def _too_large(text: str, order: int, size: str = "has") -> ExpressionError:
    what = "it" if order == 0 else f"its derivative of order {order}"
    return ExpressionError(
        f"expression {text[:60]!r}: {what} {size} more than the limit of {limits.MAX_EXPRESSION_NODES} "
        "nodes (labc.limits.MAX_EXPRESSION_NODES, see docs/limits.md); simplify the formula (fewer "
        "nested calls or factors)"
    )


def _sympy_failure(exc: limits.BoundedCallError, what: str, doing: str, constant: str,
                   fix: str) -> ExpressionError:
    """One-line ExpressionError for SymPy work that ran out of time or memory, or failed."""
    if exc.kind == "timeout":
        problem = f"SymPy did not finish {doing} within {exc.detail} (labc.limits.{constant}, see docs/limits.md)"
    elif exc.kind == "memory":
        problem = f"SymPy ran out of memory {doing} ({exc.detail}; labc.limits.WORKER_MEMORY)"
    elif exc.kind == "crashed":
        problem = f"the worker {doing} stopped unexpectedly ({exc.detail})"
    else:
        problem = f"SymPy failed {doing} ({exc.detail})"
    return ExpressionError(" ".join(f"{what}: {problem}; {fix}".split()))


def _as_real(value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """Float64 array of ``shape`` from a lambdified function's return value."""
    arr = np.asarray(value)
    if np.iscomplexobj(arr):
        # Some special functions return complex dtype for real input; keep
        # the real part where the imaginary part is round-off, else NaN.
        real = arr.real
        arr = np.where(np.abs(arr.imag) <= 1e-12 * np.maximum(1.0, np.abs(real)), real, np.nan)
    # A lambdified constant returns a Python scalar: broadcast it.
    return np.broadcast_to(arr.astype(np.float64, copy=False), shape)


def _smoke_test(functions: tuple[Callable[[Any], Any], ...], text: str) -> None:
    """Evaluate once so unsupported functions fail at construction, not mid-simulation."""
    probe = np.array([0.0, 0.5, 1.0])
    for function in functions:
        try:
            with np.errstate(all="ignore"):
                _as_real(function(probe), probe.shape)
        except (NameError, TypeError, AttributeError, ValueError) as exc:
            message = " ".join(str(exc).split())
            raise ExpressionError(
                f"expression {text[:60]!r}: cannot be evaluated with NumPy/SciPy ({message}); "
                "rewrite it with the allowed functions"
            ) from None


def to_reference(value: Reference | float | str) -> Reference:
    """Convert a number, formula text or reference into a :class:`Reference`.

    Parameters
    ----------
    value : Reference, int, float, str or sympy.Expr
        Numbers give :class:`Constant`, strings and SymPy expressions give
        :class:`ExpressionReference`, references are returned unchanged.

    Returns
    -------
    Reference

    Raises
    ------
    TypeError
        For any other type (including ``bool``).
    ExpressionError
        If a string is not an acceptable formula.
    """
    if isinstance(value, Reference):
        return value
    if isinstance(value, bool):
        raise TypeError("cannot make a reference from bool; give a number or a formula in t")
    if isinstance(value, Real):
        return Constant(value)
    if isinstance(value, str) or isinstance(value, sympy.Expr):  # text first: it needs no SymPy when cached
        return ExpressionReference(value)
    raise TypeError(
        f"cannot make a reference from {type(value).__name__}; give a number, a formula "
        "string in t, or a Reference"
    )




def _integrate_from_zero(expr: sympy.Expr, var: sympy.Symbol, what: str) -> sympy.Expr:
    """Closed-form integral of ``expr`` over [0, var], or ExpressionError."""
    antiderivative = sympy.integrate(expr, var)
    if antiderivative.has(sympy.Integral):
        raise ExpressionError(
            f"{what} {_short(expr.subs(var, _t()))} cannot be integrated in closed form; give "
            "[reference] xi3 explicitly"
        )
    at_zero = antiderivative.subs(var, 0)
    bad = (sympy.nan, sympy.zoo, sympy.oo, -sympy.oo)
    if at_zero.has(*bad):
        # e.g. t*log(t): the antiderivative is only defined as a limit at 0.
        at_zero = sympy.limit(antiderivative, var, 0, "+")
        if at_zero.has(*bad, sympy.Limit):
            raise ExpressionError(
                f"{what} {_short(expr.subs(var, _t()))} has no finite integral from t = 0; give "
                "[reference] xi3 explicitly"
            )
    return antiderivative - at_zero


def _short(expr: sympy.Expr) -> str:
    text = " ".join(str(expr).split())
    return repr(text if len(text) <= 80 else text[:77] + "...")


def _verify_xi3(
    xi3: Reference, xi1: Reference, xi2: Reference, c0: float, c1: float
) -> str | None:
    """Numerically check the closed form; return a problem description or None.

    SymPy antiderivatives can pick branches (Abs, log of negatives) that are
    wrong or NaN on part of the real line, so the result is checked at a few
    times before it is handed to a controller.
    """
    probe = np.array([0.0, 0.3, 1.0, 2.5, 7.0])
    with np.errstate(all="ignore"):
        d3 = xi3.derivatives(probe, 2)
        want = xi2(probe) * xi1.derivatives(probe, 2)[2]
    if not (np.isfinite(d3[0, 0]) and np.isfinite(d3[1, 0])):
        return "is not finite at t = 0"
    if abs(d3[0, 0] - c0) > 1e-9 * max(1.0, abs(c0)) or abs(d3[1, 0] - c1) > 1e-9 * max(
        1.0, abs(c1)
    ):
        return "does not match the initial conditions"
    finite = np.isfinite(want)
    if not np.allclose(d3[2][finite], want[finite], rtol=1e-7, atol=1e-9):
        return "does not satisfy xi3'' = xi2*xi1'' numerically"
    return None


def admissible_xi3(
    xi1_ref: Reference | float | str,
    xi2_ref: Reference | float | str,
    xi3_0: float = 0.0,
    xi3_dot_0: float = 0.0,
) -> ExpressionReference:
    """The xi3 reference consistent with the plant xi3'' = xi2 * xi1''.

    Computes ``xi3_0 + xi3_dot_0 t + int_0^t int_0^s xi2(r) xi1''(r) dr ds``
    symbolically, so that (xi1_ref, xi2_ref, result) is a trajectory of the
    second-order chained form.  The closed form is checked numerically at a
    few times before it is returned.

    Parameters
    ----------
    xi1_ref, xi2_ref : Reference, float or str
        References for xi1 and xi2 (converted with :func:`to_reference`).
    xi3_0 : float, default 0.0
        Value of the result at t = 0.
    xi3_dot_0 : float, default 0.0
        First derivative of the result at t = 0.

    Returns
    -------
    ExpressionReference
        The xi3 reference.

    Raises
    ------
    ExpressionError
        If SymPy cannot integrate in closed form (or its closed form cannot
        be evaluated); the message says to give ``[reference] xi3`` explicitly.

    Examples
    --------
    >>> xi3 = admissible_xi3("t**2", "t")    # xi3'' = 2 t
    >>> float(xi3(3.0))                      # t**3 / 3
    9.0
    """
    r1 = to_reference(xi1_ref)
    r2 = to_reference(xi2_ref)
    c0 = _check_number(xi3_0, "xi3_0")
    c1 = _check_number(xi3_dot_0, "xi3_dot_0")
    texts = [r._source for r in (r1, r2) if isinstance(r, ExpressionReference) and isinstance(r._source, str)]
    parts = [*texts, repr(c0), repr(c1)] if len(texts) == 2 else None
    if parts is not None:
        entry = cache.load("xi3", parts)
        if entry is not None and entry.get("srepr"):  # integrated before: no SymPy
            ref = ExpressionReference.__new__(ExpressionReference)
            ref._from_entry(None, entry)
            return ref
    d2 = r1.symbolic_derivatives[2] if isinstance(r1, ExpressionReference) else sympy.diff(r1.to_sympy(), _t(), 2)
    integrand = r2.to_sympy() * d2
    if integrand == 0:
        return ExpressionReference(_sym_number(c0) + _sym_number(c1) * _t())
    # SymPy's integrator can take hours (and gigabytes) on a short integrand such as
    # (1+t)**100*sin(t): the work runs in a worker process with a time limit. Its
    # modules are imported here once, not by every (forked) worker.
    for module in ("heurisch", "manualintegrate", "risch"):
        importlib.import_module(f"sympy.integrals.{module}")
    # First integrate in a symbol without assumptions: with real=True SymPy
    # tends to produce Abs(t) terms (e.g. asinh(Abs(t))/Abs(t), NaN at t = 0).
    # The real symbol is the fallback if that fails.
    # A failure to integrate at all is raised at once (retrying would only
    # double the time SymPy spends); an unusable closed form gets one retry.
    error: ExpressionError | None = None
    for real in (False, True):
        try:
            candidate = limits.bounded_call(_admissible_candidate, (integrand, c0, c1, real),
                                            limits.INTEGRATION_TIMEOUT)
        except limits.BoundedCallError as exc:
            raise _sympy_failure(exc, f"xi3'' = xi2*xi1'' = {_short(integrand)}", "integrating it twice",
                                 "INTEGRATION_TIMEOUT",
                                 "give [reference] xi3 explicitly, or simplify xi1 and xi2") from None
        try:
            if isinstance(candidate, ExpressionError):
                raise candidate
            xi3 = ExpressionReference._from_derivatives(*candidate)
        except ExpressionError as exc:
            error = ExpressionError(
                f"the closed-form xi3 from SymPy is unusable ({exc}); give "
                "[reference] xi3 explicitly"
            )
            continue
        problem = _verify_xi3(xi3, r1, r2, c0, c1)
        if problem is None:
            entry = cache.entry_for(xi3._functions, xi3._symbolic) if parts and xi3._numpy_only else None
            if entry is not None:
                cache.store("xi3", parts, {**entry, "text": xi3.text, "srepr": sympy.srepr(xi3.expr)})
            return xi3
        error = ExpressionError(
            f"the closed-form xi3 {_short(xi3.expr)} from SymPy {problem}; give "
            "[reference] xi3 explicitly"
        )
    assert error is not None
    raise error


def _admissible_candidate(
    integrand: sympy.Expr, c0: float, c1: float, real: bool
) -> tuple[sympy.Expr, tuple[sympy.Expr, ...]] | ExpressionError:
    """xi3 = c0 + c1 t + the double integral from 0, and its derivatives (runs in the worker).

    Integrates in a symbol without assumptions, or (``real``) in the real :data:`T`.
    Returns the ExpressionError (not raised) when the closed form is unusable, so the
    caller can try the other symbol; raises when SymPy cannot integrate at all.
    """
    var = _t() if real else sympy.Dummy("t")
    f = integrand.subs(_t(), var)
    inner = _integrate_from_zero(f, var, "xi3'' = xi2*xi1'' =")
    outer = _integrate_from_zero(inner, var, "xi3' - xi3'(0) =")
    result = (_sym_number(c0) + _sym_number(c1) * var + outer).subs(var, _t())
    text = _text_of(result)
    try:
        check_real_expression(result, text)
        return result, _symbolic_derivatives(result, text)
    except ExpressionError as exc:
        return exc
