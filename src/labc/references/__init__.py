"""Reference trajectories with exact derivatives up to 4th order.

Public API
----------
T
    The real SymPy time symbol ``t`` used by every reference expression.
parse_expression, ExpressionError
    Safe (whitelist, no ``eval``) parsing of formula text into SymPy.
Reference
    Abstract base: ``derivatives(t, order=4)``, ``__call__(t)``, ``to_sympy()``
    and ``+ - *`` arithmetic.
Constant, Polynomial, Sinusoid, Exponential, Sum, Product, ExpressionReference
    Concrete references.
to_reference
    Number / formula text / Reference -> Reference.
admissible_xi3
    The xi3 reference consistent with xi3'' = xi2 * xi1''.
References
    The references of a task by chained output, evaluated together.
"""

from .base import (
    MAX_ORDER,
    Constant,
    Exponential,
    ExpressionReference,
    Polynomial,
    Product,
    Reference,
    Sinusoid,
    Sum,
    admissible_xi3,
    to_reference,
)
from .reference_set import REFERENCE_NAMES, References
from .expression import (
    MAX_EXPONENT,
    MAX_EXPRESSION_LENGTH,
    ExpressionError,
    check_real_expression,
    parse_expression,
)


def __getattr__(name: str):
    # T, ALLOWED_NAMES, ALLOWED_FUNCTIONS are SymPy objects: made (and SymPy imported) on first use.
    if name in ("T", "ALLOWED_NAMES", "ALLOWED_FUNCTIONS"):
        from . import expression

        return getattr(expression, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "T",
    "ExpressionError",
    "parse_expression",
    "check_real_expression",
    "ALLOWED_NAMES",
    "ALLOWED_FUNCTIONS",
    "MAX_EXPRESSION_LENGTH",
    "MAX_EXPONENT",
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
    "REFERENCE_NAMES",
    "References",
]
