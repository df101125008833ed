"""Safe parser turning user text such as ``"0.2*t + 12.8*sin(0.25*t)"`` into SymPy.

The text comes from scenario files and the command line, so it is never handed
to ``eval``, ``exec``, ``compile`` or ``sympy.sympify`` (``sympify`` evaluates
its input).  Instead it is parsed with :func:`ast.parse` and the resulting tree
is walked with an explicit whitelist; SymPy objects are built directly from the
accepted nodes, so nothing the user writes is ever executed.
"""

from __future__ import annotations

import ast
import math
import warnings
import functools
from collections.abc import Callable
from typing import Any

from labc import limits
from labc.errors import LabcError
from labc.references._lazy import sympy

__all__ = [
    "T",
    "ExpressionError",
    "parse_expression",
    "check_real_expression",
    "ALLOWED_NAMES",
    "ALLOWED_FUNCTIONS",
    "MAX_EXPRESSION_LENGTH",
    "MAX_EXPONENT",
]

#: The names :data:`T`, :data:`ALLOWED_NAMES` and :data:`ALLOWED_FUNCTIONS` are SymPy
#: objects, made on first use (module ``__getattr__``): importing this module does not
#: import SymPy.

#: Longest accepted expression text: the default of
#: :data:`labc.limits.MAX_EXPRESSION_LENGTH` (set that one to change the limit).
MAX_EXPRESSION_LENGTH = limits.MAX_EXPRESSION_LENGTH

#: Largest accepted absolute value of a constant exponent: the default of
#: :data:`labc.limits.MAX_EXPONENT` (set that one to change the limit).  Guards e.g.
#: ``10**10**10``, which would otherwise make SymPy build a huge integer.
MAX_EXPONENT = limits.MAX_EXPONENT

# Constant powers whose result would exceed 10**_MAX_POWER_DIGITS are rejected
# while building; this stops ``((10**100)**100)**100`` long before it hangs.
_MAX_POWER_DIGITS = 300

_NAME_KEYS = ("t", "pi", "e")
_FUNCTION_KEYS = ("sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "sinh", "cosh", "atan", "asin", "acos")

_ALLOWED_HINT = (
    "allowed names: "
    + ", ".join(_NAME_KEYS)
    + ", and functions "
    + ", ".join(_FUNCTION_KEYS)
)


@functools.cache
def time_symbol() -> Any:
    """:data:`T`, the one time symbol of every reference expression (``real=True`` lets
    SymPy decide e.g. that ``sin(t)`` is real, which the realness check relies on)."""
    return sympy.Symbol("t", real=True)


@functools.cache
def _allowed_names() -> dict[str, Any]:
    """:data:`ALLOWED_NAMES`: names that may appear as bare identifiers."""
    return {"t": time_symbol(), "pi": sympy.pi, "e": sympy.E}


@functools.cache
def _allowed_functions() -> dict[str, Callable[[Any], Any]]:
    """:data:`ALLOWED_FUNCTIONS`: functions that may be called by bare name with one argument."""
    return {name: getattr(sympy, name) for name in _FUNCTION_KEYS}


_LAZY = {"T": time_symbol, "ALLOWED_NAMES": _allowed_names, "ALLOWED_FUNCTIONS": _allowed_functions}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = _LAZY[name]()
        globals()[name] = value  # once made, a plain attribute
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# Human-readable names for the node kinds that are rejected outright.
_NODE_KINDS: dict[type, str] = {
    ast.Attribute: "attribute access",
    ast.Subscript: "subscript",
    ast.Lambda: "lambda",
    ast.List: "list",
    ast.Tuple: "tuple",
    ast.Set: "set",
    ast.Dict: "dict",
    ast.ListComp: "list comprehension",
    ast.SetComp: "set comprehension",
    ast.DictComp: "dict comprehension",
    ast.GeneratorExp: "generator expression",
    ast.Compare: "comparison",
    ast.BoolOp: "boolean operation",
    ast.IfExp: "conditional expression",
    ast.JoinedStr: "f-string",
    ast.FormattedValue: "f-string",
    ast.NamedExpr: "assignment expression",
    ast.Starred: "starred expression",
    ast.Slice: "slice",
    ast.Await: "await expression",
    ast.Yield: "yield expression",
    ast.YieldFrom: "yield expression",
}

_BINOP_SYMBOLS: dict[type, str] = {
    ast.Add: "+",
    ast.Sub: "-",
    ast.Mult: "*",
    ast.Div: "/",
    ast.Pow: "**",
    ast.Mod: "%",
    ast.FloorDiv: "//",
    ast.MatMult: "@",
    ast.BitXor: "^",
    ast.BitAnd: "&",
    ast.BitOr: "|",
    ast.LShift: "<<",
    ast.RShift: ">>",
}


class ExpressionError(LabcError, ValueError):
    """A reference expression was rejected.

    The message is always a single line that names the offending piece of the
    expression and says how to fix it.
    """


def _shown(text: str, limit: int = 80) -> str:
    """Quote (and if needed shorten) user text for a one-line message."""
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return repr(text)  # repr escapes newlines, keeping the message one line


def _one_line(message: str) -> str:
    return " ".join(message.split())


class _Builder:
    """Walks a parsed expression tree and builds the SymPy expression."""

    def __init__(self, text: str) -> None:
        self.text = text

    # -- helpers ---------------------------------------------------------
    def fail(self, problem: str) -> ExpressionError:
        return ExpressionError(_one_line(f"expression {_shown(self.text)}: {problem}"))

    def piece(self, node: ast.AST) -> str:
        segment = ast.get_source_segment(self.text, node)
        if segment is None:  # pragma: no cover - only for synthetic nodes
            segment = type(node).__name__
        return _shown(segment, 60)

    # -- dispatch ----------------------------------------------------------
    def build(self, node: ast.AST) -> sympy.Expr:
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.BinOp):
            return self.binop(node)
        if isinstance(node, ast.UnaryOp):
            return self.unaryop(node)
        if isinstance(node, ast.Call):
            return self.call(node)
        kind = _NODE_KINDS.get(type(node), f"{type(node).__name__} node")
        raise self.fail(
            f"{kind} {self.piece(node)} is not allowed; use only numbers, t, pi, e, "
            "+ - * / **, parentheses and calls like sin(t)"
        )

    def constant(self, node: ast.Constant) -> sympy.Expr:
        value = node.value
        # bool is a subclass of int, so it must be checked first.
        if isinstance(value, bool):
            raise self.fail(f"boolean literal {self.piece(node)} is not allowed; use a number")
        if isinstance(value, int):
            if value.bit_length() > 1023:  # would not fit a float64 at evaluation
                raise self.fail(
                    f"integer literal {self.piece(node)} is too large; use a smaller number"
                )
            return sympy.Integer(value)
        if isinstance(value, float):
            if not math.isfinite(value):
                raise self.fail(
                    f"literal {self.piece(node)} is not finite; use a finite number"
                )
            return sympy.Float(value)
        if isinstance(value, complex):
            raise self.fail(
                f"complex literal {self.piece(node)} is not allowed; references must be real"
            )
        if isinstance(value, (str, bytes)):
            raise self.fail(
                f"string literal {self.piece(node)} is not allowed; write the formula "
                "without quotes"
            )
        raise self.fail(f"literal {self.piece(node)} is not allowed; use a number")

    def name(self, node: ast.Name) -> sympy.Expr:
        if node.id in _NAME_KEYS:
            return _allowed_names()[node.id]
        if node.id in _FUNCTION_KEYS:
            raise self.fail(
                f"function {node.id!r} must be called with one argument, e.g. {node.id}(t)"
            )
        raise self.fail(f"unknown name {node.id!r}; {_ALLOWED_HINT}")

    def binop(self, node: ast.BinOp) -> sympy.Expr:
        op = type(node.op)
        symbol = _BINOP_SYMBOLS.get(op, op.__name__)
        if op is ast.BitXor:
            raise self.fail(f"operator '^' in {self.piece(node)} is not allowed; use ** for powers")
        if op not in (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow):
            raise self.fail(
                f"operator {symbol!r} in {self.piece(node)} is not allowed; "
                "allowed operators: + - * / **"
            )
        if op is ast.Pow:
            # Check a literal exponent before building anything: building the
            # right operand of 10**10**10 is harmless, but the outer power is not.
            self.check_literal_exponent(node.right)
        left = self.build(node.left)
        right = self.build(node.right)
        if op is ast.Add:
            return left + right
        if op is ast.Sub:
            return left - right
        if op is ast.Mult:
            return left * right
        if op is ast.Div:
            return left / right
        self.check_power(node, left, right)
        return left**right

    def check_literal_exponent(self, node: ast.AST) -> None:
        # Unwrap unary signs so -1000 is caught as well.
        inner = node
        while isinstance(inner, ast.UnaryOp) and isinstance(inner.op, (ast.UAdd, ast.USub)):
            inner = inner.operand
        if (
            isinstance(inner, ast.Constant)
            and isinstance(inner.value, (int, float))
            and not isinstance(inner.value, bool)
            and abs(inner.value) > limits.MAX_EXPONENT
        ):
            raise self.fail(
                f"exponent {self.piece(node)} is too large (|exponent| > {limits.MAX_EXPONENT}); "
                "use a smaller exponent"
            )

    def check_power(self, node: ast.BinOp, base: sympy.Expr, exponent: sympy.Expr) -> None:
        """Reject constant exponents (and constant powers) that are too large."""
        if not exponent.is_number:
            return
        try:
            exp_value = abs(complex(exponent.evalf(15)))
        except (TypeError, ValueError, OverflowError):
            raise self.fail(
                f"exponent {self.piece(node.right)} in {self.piece(node)} is not a finite "
                "real number; "
                "use a real exponent"
            ) from None
        if not math.isfinite(exp_value) or exp_value > limits.MAX_EXPONENT:
            raise self.fail(
                f"exponent {self.piece(node.right)} in {self.piece(node)} is too large "
                f"(|exponent| > {limits.MAX_EXPONENT}); use a smaller exponent"
            )
        if base.is_number and base != 0 and exp_value > 0:
            # Estimate the number of decimal digits of the constant result so a
            # chain of allowed powers cannot build an astronomically large number.
            try:
                digits = float(sympy.log(sympy.Abs(base.evalf(15)), 10).evalf(15))
            except (TypeError, ValueError, OverflowError):
                return  # non-numeric oddities are caught by the final checks
            if math.isfinite(digits) and abs(digits) * exp_value > _MAX_POWER_DIGITS:
                raise self.fail(
                    f"constant power {self.piece(node)} is too large "
                    f"(more than 1e{_MAX_POWER_DIGITS}); use smaller numbers"
                )

    def unaryop(self, node: ast.UnaryOp) -> sympy.Expr:
        if isinstance(node.op, ast.USub):
            return -self.build(node.operand)
        if isinstance(node.op, ast.UAdd):
            return self.build(node.operand)
        kind = "'not'" if isinstance(node.op, ast.Not) else "'~'"
        raise self.fail(
            f"unary operator {kind} in {self.piece(node)} is not allowed; "
            "allowed unary operators: + -"
        )

    def call(self, node: ast.Call) -> sympy.Expr:
        func = node.func
        if not isinstance(func, ast.Name):
            kind = _NODE_KINDS.get(type(func))
            if kind is not None:
                raise self.fail(
                    f"{kind} {self.piece(func)} is not allowed; call only functions by bare "
                    f"name, {_ALLOWED_HINT}"
                )
            raise self.fail(
                f"call {self.piece(node)} is not allowed; call only functions by bare name, "
                f"{_ALLOWED_HINT}"
            )
        name = func.id
        if name not in _FUNCTION_KEYS:
            if name in _NAME_KEYS:
                raise self.fail(f"{name!r} in {self.piece(node)} is not a function; {_ALLOWED_HINT}")
            raise self.fail(f"unknown function {name!r} in {self.piece(node)}; {_ALLOWED_HINT}")
        if node.keywords:
            raise self.fail(
                f"keyword arguments in {self.piece(node)} are not allowed; write {name}(...) "
                "with one positional argument"
            )
        if any(isinstance(arg, ast.Starred) for arg in node.args):
            raise self.fail(
                f"starred arguments in {self.piece(node)} are not allowed; write {name}(...) "
                "with one positional argument"
            )
        if len(node.args) != 1:
            raise self.fail(
                f"function {name!r} takes exactly one argument, got {len(node.args)} in "
                f"{self.piece(node)}"
            )
        argument = self.build(node.args[0])
        value = _allowed_functions()[name](argument)
        if argument.is_number:
            # SymPy keeps e.g. asin(9) unevaluated, and it is complex: refuse it here.
            try:
                z = complex(value.evalf(15))
            except (TypeError, ValueError, OverflowError):
                return value
            if z.imag != 0 and abs(z.imag) > 1e-12 * max(1.0, abs(z.real)):
                raise self.fail(
                    f"{self.piece(node)} is not real (it is {z:.6g}); use an argument in the "
                    f"domain of {name}"
                )
        return value


def check_real_expression(expr: sympy.Expr, text: str) -> None:
    """Raise :class:`ExpressionError` unless *expr* is a finite real expression in ``t``.

    Parameters
    ----------
    expr : sympy.Expr
        Expression to check.
    text : str
        Source text used in the error message.

    Raises
    ------
    ExpressionError
        If *expr* contains infinities, NaN, the imaginary unit, symbols other
        than :data:`T`, is provably non-real for real ``t``, or has numeric
        constants outside the float64 range.
    """

    def fail(problem: str) -> ExpressionError:
        return ExpressionError(_one_line(f"expression {_shown(text)}: {problem}"))

    if not isinstance(expr, sympy.Expr):
        raise fail(f"result {type(expr).__name__} is not a scalar expression; write a formula in t")
    if expr.has(sympy.zoo, sympy.nan, sympy.oo, -sympy.oo) or expr.atoms(sympy.AccumBounds):
        raise fail(
            f"result {_shown(str(expr), 60)} is infinite or undefined (e.g. division by zero "
            "or log(0)); use a finite formula"
        )
    others = expr.free_symbols - {time_symbol()}
    if others:
        names = ", ".join(sorted(str(s) for s in others))
        raise fail(f"unknown symbol(s) {names}; {_ALLOWED_HINT}")
    if expr.has(sympy.I) or expr.is_real is False:
        raise fail(
            f"result {_shown(str(expr), 60)} is not real for real t (e.g. log or sqrt of "
            "a negative constant); use a real-valued formula"
        )
    for number in expr.atoms(sympy.Number):
        try:
            finite = math.isfinite(float(number))
        except (OverflowError, TypeError, ValueError):
            finite = False
        if not finite:
            raise fail(
                f"constant {_shown(str(number), 40)} is outside the float64 range; use smaller numbers"
            )


def _syntax_location(text: str, exc: SyntaxError) -> str:
    """Describe where a syntax error is, in words that fit on one line."""
    lines = text.splitlines() or [""]
    lineno = exc.lineno or 1
    offset = exc.offset or 0
    if offset <= 0 or lineno > len(lines) or offset > len(lines[lineno - 1]):
        return "at the end of the text"
    line = lines[lineno - 1]
    where = f"at column {offset}" + (f" of line {lineno}" if len(lines) > 1 else "")
    return f"{where} (near {line[offset - 1:offset + 9]!r})"


def parse_expression(text: str) -> sympy.Expr:
    """Parse a reference formula in ``t`` without executing it.

    Parameters
    ----------
    text : str
        Formula such as ``"40 + 5e-5*t**2"``.  Allowed: int/float literals, the
        name ``t``, the constants ``pi`` and ``e``, binary ``+ - * / **``, unary
        ``+ -``, parentheses and one-argument calls of ``sin, cos, tan, exp,
        log, sqrt, tanh, sinh, cosh, atan, asin, acos``.

    Returns
    -------
    sympy.Expr
        The expression in the real symbol :data:`T`.

    Raises
    ------
    ExpressionError
        With a one-line message naming the offending piece and the fix, for
        any input outside the whitelist, syntax errors, empty text, text past
        the limits of :mod:`labc.limits` (length, nesting depth, number of
        calls), constant exponents with magnitude above
        :data:`labc.limits.MAX_EXPONENT` (as written or once SymPy combines
        powers), and results that are not finite and real (``asin(9)``).

    Examples
    --------
    >>> parse_expression("0.5*t**2 + sin(pi*t)")
    0.5*t**2 + sin(pi*t)
    """
    if not isinstance(text, str):
        raise ExpressionError(
            f"expression must be a string, got {type(text).__name__}; write the formula as text, "
            "e.g. '0.5*t**2'"
        )
    # Length, nesting and calls are checked on the text, without recursion, before the
    # parser (which recurses per level) sees it.
    problem = limits.expression_text_problem(text)
    if problem is not None:
        raise ExpressionError(_one_line(f"expression {_shown(text, 40)}: {problem}"))
    stripped = text.strip()  # leading blanks would be an IndentationError otherwise
    if not stripped:
        raise ExpressionError(
            f"expression {_shown(text)}: empty expression; write a formula in t, e.g. '0.5*t**2'"
        )
    builder = _Builder(stripped)
    try:
        with warnings.catch_warnings():
            # e.g. "1if t" or "\d": a SyntaxWarning would be printed; make it a syntax error.
            warnings.simplefilter("error", SyntaxWarning)
            warnings.simplefilter("error", DeprecationWarning)
            tree = ast.parse(stripped, mode="eval")
    except SyntaxError as exc:
        raise builder.fail(
            f"syntax error {_syntax_location(stripped, exc)}: {exc.msg}; check the formula"
        ) from None
    except (ValueError, RecursionError, MemoryError) as exc:
        raise builder.fail(f"cannot be parsed ({type(exc).__name__}); simplify the formula") from None
    try:
        expr = builder.build(tree.body)
        check_real_expression(expr, stripped)
        _check_combined_powers(expr, stripped)
    except ExpressionError:
        raise
    except RecursionError:
        raise builder.fail("the formula is nested too deeply; simplify it") from None
    except Exception as exc:  # noqa: BLE001 - e.g. ZeroDivisionError from SymPy for 0.0/0.0
        message = " ".join(str(exc).split())[:100]
        raise builder.fail(
            f"SymPy cannot build it ({type(exc).__name__}{': ' + message if message else ''}); "
            "check divisions by zero and simplify the formula"
        ) from None
    return expr


def _check_combined_powers(expr: sympy.Expr, text: str) -> None:
    """Refuse powers whose constant exponent passes the limit once SymPy combined them.

    ``(t**50)**3`` is written with small exponents but is ``t**150``: its integrals and
    derivatives are as costly as those of a written ``t**150``.
    """
    for power in expr.atoms(sympy.Pow):
        exponent = power.exp
        if not exponent.is_number:
            continue
        try:
            size = abs(complex(exponent.evalf(15)))
        except (TypeError, ValueError, OverflowError):
            size = math.inf
        if not size <= limits.MAX_EXPONENT:
            raise ExpressionError(_one_line(
                f"expression {_shown(text)}: the power {_shown(str(power), 40)} has an exponent above "
                f"{limits.MAX_EXPONENT} once SymPy combines the powers (labc.limits.MAX_EXPONENT, see "
                "docs/limits.md); use smaller exponents"))
