"""Tests for labc.references.

Truth comes from hand-written closed-form derivatives and from mpmath's
high-precision numerical differentiation of hand-written mpmath formulas,
never from the code under test.
"""

from __future__ import annotations

import copy
import math
import pickle

import mpmath
import numpy as np
import pytest
import sympy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from labc.references import (
    T,
    Constant,
    Exponential,
    ExpressionError,
    ExpressionReference,
    Polynomial,
    Product,
    Reference,
    Sinusoid,
    Sum,
    admissible_xi3,
    parse_expression,
    to_reference,
)

TT = np.linspace(-2.0, 3.0, 11)
T_SAMPLES = [-1.3, 0.0, 0.4, 2.7]


def _exp_cos_derivs(t: np.ndarray) -> list[np.ndarray]:
    # exp(-t) cos(2t) = Re(exp(z t)), z = -1 + 2i, so the k-th derivative is Re(z^k exp(z t)).
    z = complex(-1.0, 2.0)
    return [np.real(z**k * np.exp(z * t)) for k in range(5)]


def _sqrt_derivs(t: np.ndarray) -> list[np.ndarray]:
    s = np.sqrt(1.0 + t**2)
    return [s, t / s, 1.0 / s**3, -3.0 * t / s**5, (12.0 * t**2 - 3.0) / s**7]


# text, hand-written derivatives 0..4 (or None), mpmath formula
CASES = [
    (
        "40 + 5e-5*t**2",
        lambda t: [40 + 5e-5 * t**2, 1e-4 * t, 1e-4 + 0 * t, 0 * t, 0 * t],
        lambda x: 40 + mpmath.mpf("5e-5") * x**2,
    ),
    (
        "0.2*t + 12.8*sin(0.25*t)",
        lambda t: [
            0.2 * t + 12.8 * np.sin(0.25 * t),
            0.2 + 3.2 * np.cos(0.25 * t),
            -0.8 * np.sin(0.25 * t),
            -0.2 * np.cos(0.25 * t),
            0.05 * np.sin(0.25 * t),
        ],
        lambda x: mpmath.mpf("0.2") * x + mpmath.mpf("12.8") * mpmath.sin(mpmath.mpf("0.25") * x),
    ),
    ("exp(-t)*cos(2*t)", _exp_cos_derivs, lambda x: mpmath.exp(-x) * mpmath.cos(2 * x)),
    ("sqrt(1+t**2)", _sqrt_derivs, lambda x: mpmath.sqrt(1 + x**2)),
    ("tanh(t)/(1+t**2)", None, lambda x: mpmath.tanh(x) / (1 + x**2)),
    (
        "t**3 - 2*t",
        lambda t: [t**3 - 2 * t, 3 * t**2 - 2, 6 * t, 6 + 0 * t, 0 * t],
        lambda x: x**3 - 2 * x,
    ),
    (
        "atan(t) + log(2 + cos(t)) - pi*e**(0.1*t)",
        None,
        lambda x: mpmath.atan(x) + mpmath.log(2 + mpmath.cos(x)) - mpmath.pi * mpmath.e ** (x / 10),
    ),
]


def _mp_derivs(f, x: float) -> list[float]:
    with mpmath.workdps(40):
        return [float(mpmath.diff(f, mpmath.mpf(x), k)) for k in range(5)]


# ---------------------------------------------------------------------------
# parser: accepted input
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("t", T),
        ("  t  ", T),
        ("1/2*t", T / 2),
        ("-t**2", -(T**2)),
        ("+t - -1", T + 1),
        ("e**t", sympy.exp(T)),
        ("pi*t", sympy.pi * T),
        ("sin(cos(tan(t)))", sympy.sin(sympy.cos(sympy.tan(T)))),
        ("asin(t/2) + acos(t/2)", sympy.asin(T / 2) + sympy.acos(T / 2)),
        ("sinh(t)*cosh(t)", sympy.sinh(T) * sympy.cosh(T)),
        ("(t +\n 2)", T + 2),
        ("t**100", T**100),
        ("3", sympy.Integer(3)),
    ],
)
def test_parse_accepts(text: str, expected: sympy.Expr) -> None:
    assert sympy.simplify(parse_expression(text) - expected) == 0


def test_parse_float_literal_value() -> None:
    expr = parse_expression("5e-5*t")
    assert float(expr.subs(T, 2)) == pytest.approx(1e-4, rel=1e-15)


# ---------------------------------------------------------------------------
# parser: rejections
# ---------------------------------------------------------------------------

REJECTED = [
    ("__import__('os').system('ls')", "__import__"),
    ("t.real", "t.real"),
    ("lambda: 1", "lambda"),
    ("x", "'x'"),
    ("t^2", "**"),
    ("[t]", "[t]"),
    ('"a"', "string"),
    ("1 if t else 2", "1 if t else 2"),
    ("10**10**10", "10**10"),
    ("open('f')", "open"),
    ("sin(t, 2)", "sin"),
    ("sin(x=t)", "sin(x=t)"),
    ("", "empty"),
    ("t" * 2000, "2000"),
    ("True", "True"),
    ("1j*t", "1j"),
    ("t % 2", "%"),
    ("t // 2", "//"),
    ("t < 1", "comparison"),
    ("t and 1", "boolean"),
    ("[t for t in (1, 2)]", "comprehension"),
    ("t[0]", "t[0]"),
    ("sin", "sin"),
    ("t(2)", "t(2)"),
    ("t +", "syntax error"),
    ("sin(t", "syntax error"),
    ("log(-1)", "not real"),
    ("1/0", "zoo"),
    ("sqrt(-1)*t", "not real"),
    ("t**1000", "1000"),
    ("t**-101", "101"),
    ("((10**100)**100)**100", "(10**100)**100"),
    ("1e999", "1e999"),
    ("(t:=1)", "t:=1"),
    ("sin(*t)", "sin(*t)"),
    ("f'{t}'", "f-string"),
    ("-" * 990 + "t", "nested"),
    ("exp", "exp"),
    ("0.0/0.0", "ZeroDivisionError"),  # SymPy raises it; found by tests/test_fuzz.py
    ("atan((0)**-1)", "AccumBounds"),  # an interval, not a number
    ("asin(2)*t", "not real"),
]


@pytest.mark.parametrize(("text", "piece"), REJECTED)
def test_parse_rejects(text: str, piece: str) -> None:
    with pytest.raises(ExpressionError) as info:
        parse_expression(text)
    message = str(info.value)
    assert "\n" not in message
    assert piece in message


@pytest.mark.parametrize("bad", [True, 1.5, None, b"t", ["t"]])
def test_parse_rejects_non_string(bad: object) -> None:
    with pytest.raises(ExpressionError) as info:
        parse_expression(bad)  # type: ignore[arg-type]
    assert type(bad).__name__ in str(info.value)
    assert "\n" not in str(info.value)


def test_expression_error_is_value_error() -> None:
    assert issubclass(ExpressionError, ValueError)


def test_unknown_name_lists_allowed() -> None:
    with pytest.raises(ExpressionError, match=r"allowed names: t, pi, e, and functions sin, cos"):
        parse_expression("0.5*t**2 + x")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(alphabet="t0123456789.+-*/^()%,_ eaxsincoplqr[]'\"", max_size=30))
def test_parse_fuzz_only_expression_error(text: str) -> None:
    # Any text either parses to a real expression in t or raises a one-line ExpressionError.
    try:
        expr = parse_expression(text)
    except ExpressionError as exc:
        assert "\n" not in str(exc)
    else:
        assert expr.free_symbols <= {T}


# ---------------------------------------------------------------------------
# ExpressionReference derivatives
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(("text", "closed", "mp_f"), CASES, ids=[c[0] for c in CASES])
def test_expression_derivatives_closed_form(text, closed, mp_f) -> None:
    ref = ExpressionReference(text)
    d = ref.derivatives(TT)
    assert d.shape == (5,) + TT.shape
    assert d.dtype == np.float64
    if closed is not None:
        expected = np.array(closed(TT), dtype=float)
        np.testing.assert_allclose(d, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ref(TT), d[0], rtol=0, atol=0)


@pytest.mark.parametrize(("text", "closed", "mp_f"), CASES, ids=[c[0] for c in CASES])
def test_expression_derivatives_mpmath(text, closed, mp_f) -> None:
    ref = ExpressionReference(text)
    for x in T_SAMPLES:
        got = ref.derivatives(x)
        want = _mp_derivs(mp_f, x)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_expression_text_and_sympy() -> None:
    ref = ExpressionReference("t**3 - 2*t")
    assert ref.text == "t**3 - 2*t"
    assert ref.to_sympy() == T**3 - 2 * T
    assert "t**3 - 2*t" in repr(ref)
    sym = ExpressionReference(T**2)
    assert sym.text == "t**2"
    np.testing.assert_allclose(sym.derivatives(3.0), [9.0, 6.0, 2.0, 0.0, 0.0])


def test_expression_from_sympy_plain_t_symbol() -> None:
    plain_t = sympy.Symbol("t")  # no real=True: still means time
    ref = ExpressionReference(sympy.sin(plain_t))
    assert ref.to_sympy() == sympy.sin(T)


@pytest.mark.parametrize(
    "bad", [sympy.Symbol("x") * T, sympy.I * T, sympy.zoo + T, sympy.Integral(T, T)]
)
def test_expression_from_sympy_rejects(bad) -> None:
    with pytest.raises(ExpressionError):
        ExpressionReference(bad)


def test_expression_constant_broadcasts() -> None:
    ref = ExpressionReference("3")
    grid = np.zeros((2, 3))
    d = ref.derivatives(grid)
    assert d.shape == (5, 2, 3)
    np.testing.assert_array_equal(d[0], 3.0)
    np.testing.assert_array_equal(d[1:], 0.0)
    # a linear function has constant derivatives, which must broadcast too
    d = ExpressionReference("2*t").derivatives(grid, 2)
    np.testing.assert_array_equal(d[1], 2.0)


# ---------------------------------------------------------------------------
# primitives
# ---------------------------------------------------------------------------


def test_constant() -> None:
    d = Constant(2.5).derivatives(TT)
    np.testing.assert_array_equal(d[0], 2.5)
    np.testing.assert_array_equal(d[1:], 0.0)
    assert Constant(2.5).to_sympy() == sympy.Float(2.5)
    assert Constant(3).to_sympy() == 3
    assert repr(Constant(2.5)) == "Constant(2.5)"


def test_polynomial() -> None:
    p = Polynomial([1.0, -2.0, 0.5, 3.0])  # 1 - 2t + 0.5t^2 + 3t^3
    t = TT
    expected = [
        1 - 2 * t + 0.5 * t**2 + 3 * t**3,
        -2 + t + 9 * t**2,
        1 + 18 * t,
        18 + 0 * t,
        0 * t,
    ]
    np.testing.assert_allclose(p.derivatives(t), expected, rtol=1e-13, atol=1e-12)
    assert sympy.expand(p.to_sympy() - (1 - 2 * T + T**2 / 2 + 3 * T**3)) == 0
    assert Polynomial([7.0]).derivatives(1.0, 4).tolist() == [7.0, 0.0, 0.0, 0.0, 0.0]


def test_sinusoid() -> None:
    a, w, p = 1.5, 0.7, 0.3
    s = np.sin(w * TT + p)
    c = np.cos(w * TT + p)
    expected = [a * s, a * w * c, -a * w**2 * s, -a * w**3 * c, a * w**4 * s]
    np.testing.assert_allclose(Sinusoid(a, w, p).derivatives(TT), expected, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(Sinusoid(a, w).derivatives(0.0)[0], 0.0)


def test_exponential() -> None:
    a, r = -2.0, 0.4
    e = np.exp(r * TT)
    expected = [a * r**k * e for k in range(5)]
    np.testing.assert_allclose(Exponential(a, r).derivatives(TT), expected, rtol=1e-14)


@pytest.mark.parametrize(
    "ref",
    [
        Constant(1.25),
        Polynomial([0.5, 0.0, -1.0, 0.25]),
        Sinusoid(2.0, 1.3, -0.4),
        Exponential(0.7, -0.9),
        Sum(Sinusoid(1.0, 2.0), Polynomial([1.0, 1.0]), 3.0),
        Product(Sinusoid(1.0, 2.0, 0.1), Exponential(1.0, -0.5)),
        Product(Polynomial([0.0, 0.0, 1.0]), Product(Sinusoid(1.0, 1.0), Sinusoid(1.0, 3.0))),
        Sinusoid(1.0, 0.5) * Exponential(2.0, 0.3) - 2 * Polynomial([1.0, 2.0]) + 4,
        -Sinusoid(1.0, 1.0),
        3.0 - Exponential(1.0, 1.0) * 2.0,
    ],
    ids=repr,
)
def test_composites_match_expression_reference(ref: Reference) -> None:
    # Same formula differentiated by SymPy vs by hand / Leibniz rule.
    symbolic = ExpressionReference(ref.to_sympy())
    np.testing.assert_allclose(ref.derivatives(TT), symbolic.derivatives(TT), rtol=1e-11, atol=1e-11)


def test_product_matches_parsed_text() -> None:
    ref = Product(Sinusoid(1.0, 2.0), Exponential(1.0, -1.0))
    text = ExpressionReference("sin(2*t)*exp(-t)")
    np.testing.assert_allclose(ref.derivatives(TT), text.derivatives(TT), rtol=1e-12, atol=1e-13)
    total = Sum(Polynomial([0.0, 0.2]), Sinusoid(12.8, 0.25))
    text = ExpressionReference("0.2*t + 12.8*sin(0.25*t)")
    np.testing.assert_allclose(total.derivatives(TT), text.derivatives(TT), rtol=1e-12, atol=1e-13)


@st.composite
def _primitive(draw) -> Reference:
    num = st.floats(-2.0, 2.0, allow_nan=False)
    kind = draw(st.sampled_from(["const", "poly", "sin", "exp"]))
    if kind == "const":
        return Constant(draw(num))
    if kind == "poly":
        return Polynomial(draw(st.lists(num, min_size=1, max_size=5)))
    if kind == "sin":
        return Sinusoid(draw(num), draw(num), draw(num))
    return Exponential(draw(num), draw(num))


@settings(max_examples=25, deadline=None)
@given(_primitive(), _primitive(), _primitive())
def test_arithmetic_property(a: Reference, b: Reference, c: Reference) -> None:
    ref = a * b + c - 2.0 * a
    t = np.linspace(-1.0, 1.0, 5)
    manual = (
        np.array([sum(math.comb(n, k) * a.derivatives(t)[k] * b.derivatives(t)[n - k] for k in range(n + 1)) for n in range(5)])
        + c.derivatives(t)
        - 2.0 * a.derivatives(t)
    )
    np.testing.assert_allclose(ref.derivatives(t), manual, rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------------
# shapes, orders, API details
# ---------------------------------------------------------------------------

SHAPE_REFS = [
    Constant(1.0),
    Polynomial([1.0, 2.0]),
    Sinusoid(1.0, 1.0),
    Exponential(1.0, 1.0),
    Sum(Constant(1.0), Sinusoid(1.0, 1.0)),
    Product(Constant(2.0), Polynomial([0.0, 1.0])),
    ExpressionReference("sin(t)"),
    ExpressionReference("4"),
]


@pytest.mark.parametrize("ref", SHAPE_REFS, ids=repr)
@pytest.mark.parametrize("t", [0.5, np.float64(0.5), np.array(0.5), np.linspace(0, 1, 4), np.ones((2, 3)), [0.0, 1.0]])
@pytest.mark.parametrize("order", [0, 2, 4])
def test_shapes(ref: Reference, t, order: int) -> None:
    d = ref.derivatives(t, order)
    assert d.shape == (order + 1,) + np.shape(t)
    assert d.dtype == np.float64
    value = ref(t)
    assert np.shape(value) == np.shape(t)


def test_scalar_call_is_float() -> None:
    assert isinstance(Sinusoid(1.0, 1.0)(0.3), float)
    assert Sinusoid(1.0, 1.0)(0.3) == pytest.approx(math.sin(0.3))


@pytest.mark.parametrize("order", [-1, 5, 1.0, True, "2"])
def test_bad_order(order) -> None:
    with pytest.raises(ValueError):
        Constant(1.0).derivatives(0.0, order)


def test_immutable() -> None:
    ref = Sinusoid(1.0, 2.0)
    with pytest.raises(AttributeError):
        ref.amplitude = 3.0  # type: ignore[misc]
    p = Polynomial([1.0, 2.0])
    with pytest.raises(ValueError):
        p.coefficients[0] = 5.0


@pytest.mark.parametrize(
    "ref",
    [Sinusoid(1.0, 2.0, 0.5), Sum(Constant(1.0), Polynomial([1.0, 2.0])), ExpressionReference("tanh(t)")],
    ids=repr,
)
def test_pickle_and_copy(ref: Reference) -> None:
    for clone in (pickle.loads(pickle.dumps(ref)), copy.deepcopy(ref)):
        np.testing.assert_array_equal(clone.derivatives(TT), ref.derivatives(TT))
        assert repr(clone) == repr(ref)


def test_reprs_readable() -> None:
    ref = Sinusoid(1.0, 2.0) + 3
    assert repr(ref) == "Sum(Sinusoid(amplitude=1, omega=2, phase=0), Constant(3))"
    assert repr(Product(Exponential(2.0, -0.5), "t")) == (
        "Product(Exponential(amplitude=2, rate=-0.5), ExpressionReference('t'))"
    )


def test_to_reference() -> None:
    assert isinstance(to_reference(3), Constant)
    assert isinstance(to_reference(2.5), Constant)
    assert isinstance(to_reference("sin(t)"), ExpressionReference)
    ref = Sinusoid(1.0, 1.0)
    assert to_reference(ref) is ref
    for bad in (True, None, [1.0], object()):
        with pytest.raises((TypeError, ExpressionError), match=type(bad).__name__):
            to_reference(bad)
    with pytest.raises(ExpressionError):
        to_reference("x + 1")


def test_arithmetic_with_unsupported_type() -> None:
    with pytest.raises(TypeError):
        Constant(1.0) + "t"  # type: ignore[operator]
    with pytest.raises(TypeError):
        Constant(1.0) * None  # type: ignore[operator]


@pytest.mark.parametrize(
    "make", [lambda: Constant(float("nan")), lambda: Sinusoid(1.0, float("inf")), lambda: Polynomial([]), lambda: Constant("1")]
)
def test_bad_parameters(make) -> None:
    with pytest.raises((TypeError, ValueError)):
        make()


# ---------------------------------------------------------------------------
# admissible_xi3
# ---------------------------------------------------------------------------

GRID = np.linspace(0.0, 20.0, 41)


def _check_admissible(xi1, xi2, xi3, xi3_0: float, xi3_dot_0: float) -> None:
    x1 = to_reference(xi1).derivatives(GRID, 4)
    x2 = to_reference(xi2).derivatives(GRID, 4)
    x3 = xi3.derivatives(GRID, 4)
    # plant constraint xi3'' = xi2 * xi1''
    np.testing.assert_allclose(x3[2], x2[0] * x1[2], rtol=1e-12, atol=1e-12)
    # and its derivatives: xi3''' = xi2' xi1'' + xi2 xi1'''
    np.testing.assert_allclose(x3[3], x2[1] * x1[2] + x2[0] * x1[3], rtol=1e-10, atol=1e-12)
    d0 = xi3.derivatives(0.0, 1)
    assert d0[0] == pytest.approx(xi3_0, abs=1e-12)
    assert d0[1] == pytest.approx(xi3_dot_0, abs=1e-12)


def test_admissible_xi3_paper_case() -> None:
    xi1, xi2 = "40 + 5e-5*t**2", "0.2*t + 12.8*sin(0.25*t)"
    xi3 = admissible_xi3(xi1, xi2, 1.5, -0.25)
    assert isinstance(xi3, ExpressionReference)
    _check_admissible(xi1, xi2, xi3, 1.5, -0.25)
    # closed form by hand: 1e-4 * (0.2 t^3/6 - 204.8 sin(0.25t) + 51.2 t) + 1.5 - 0.25 t
    t = GRID
    expected = 1e-4 * (0.2 * t**3 / 6 + 51.2 * t - 204.8 * np.sin(0.25 * t)) + 1.5 - 0.25 * t
    np.testing.assert_allclose(xi3(t), expected, rtol=1e-12, atol=1e-12)


def test_admissible_xi3_defaults() -> None:
    xi3 = admissible_xi3("t**2", "t")  # xi3'' = 2t -> xi3 = t^3/3
    np.testing.assert_allclose(xi3(GRID), GRID**3 / 3, rtol=1e-13)


def test_admissible_xi3_primitive_inputs() -> None:
    xi1 = Polynomial([40.0, 0.0, 5e-5])
    xi2 = Polynomial([0.0, 0.2]) + Sinusoid(12.8, 0.25)
    xi3 = admissible_xi3(xi1, xi2, 0.0, 0.0)
    _check_admissible(xi1, xi2, xi3, 0.0, 0.0)
    xi1 = Sinusoid(2.0, 0.3, 0.1) + Polynomial([0.0, 1.0])
    xi2 = Exponential(1.0, -0.2)
    xi3 = admissible_xi3(xi1, xi2, 3.0, 1.0)
    _check_admissible(xi1, xi2, xi3, 3.0, 1.0)


def test_admissible_xi3_constant_xi1() -> None:
    xi3 = admissible_xi3(5.0, "sin(t)", 2.0, 0.5)
    np.testing.assert_allclose(xi3.derivatives(GRID, 2), [2.0 + 0.5 * GRID, 0.5 + 0 * GRID, 0 * GRID])


def test_admissible_xi3_not_integrable() -> None:
    with pytest.raises(ExpressionError, match="cannot be integrated in closed form") as info:
        admissible_xi3("t**2", "tan(sin(t))")
    assert "\n" not in str(info.value)
    assert "xi3" in str(info.value)


def test_admissible_xi3_special_function_result() -> None:
    # xi3'' = t * 2(1 + 2t^2) exp(t^2); SymPy's closed form needs erfi (SciPy).
    xi3 = admissible_xi3("exp(t**2)", "t", 0.5, 0.0)
    t = np.linspace(0.0, 2.0, 9)
    np.testing.assert_allclose(
        xi3.derivatives(t, 2)[2], t * 2 * (1 + 2 * t**2) * np.exp(t**2), rtol=1e-10
    )
    assert xi3(0.0) == pytest.approx(0.5)


def test_admissible_xi3_singular_at_zero() -> None:
    with pytest.raises(ExpressionError, match=r"xi3 explicitly") as info:
        admissible_xi3("t**2", "1/t")
    assert "2/t" in str(info.value)
    assert "_t" not in str(info.value)


def test_admissible_xi3_rejects_bad_initial_values() -> None:
    with pytest.raises(ValueError):
        admissible_xi3("t**2", "t", float("nan"))


def test_non_smooth_expression_rejected() -> None:
    with pytest.raises(ExpressionError, match="DiracDelta"):
        ExpressionReference("sqrt(t**2)")


def test_unsupported_function_rejected_at_construction() -> None:
    with pytest.raises(ExpressionError, match="NumPy/SciPy"):
        ExpressionReference(sympy.polylog(2, T / 4))


def _expressions():
    from labc.references.expression import T

    return ["0.2*t + 12.8*sin(0.25*t)", "40 + 5e-5*t**2", "pi*t + sqrt(1 + t**2)*exp(-t/3)",
            "atan(t) + log(2 + t) + tanh(t)/cosh(t)", sympy.exp(-T) * sympy.erf(T),
            sympy.asinh(T) * sympy.acosh(2 + T), sympy.erfi(T) + T]


@pytest.mark.parametrize("expr", _expressions(), ids=str)
def test_lambdified_derivatives_are_those_of_scipy_and_numpy(expr, monkeypatch):
    # The module list is chosen per expression (labc.references.base._lambdify_modules) to
    # import less; the code and the values must be those of lambdify(..., ["scipy", "numpy"]).
    import inspect

    from labc.references.expression import T

    monkeypatch.setenv("LABC_CACHE_DIR", "")  # lambdify's own functions, not the cache's
    ref = to_reference(expr)
    t = np.linspace(0.0, 9.0, 101)
    for k, d in enumerate(ref.symbolic_derivatives):
        full = sympy.lambdify(T, d, modules=["scipy", "numpy"], cse=True)
        assert inspect.getsource(ref._functions[k]) == inspect.getsource(full)
        np.testing.assert_array_equal(np.broadcast_to(ref._functions[k](t), t.shape),
                                      np.broadcast_to(full(t), t.shape))
