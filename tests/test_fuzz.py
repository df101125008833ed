"""Hostile and faulty input: the command line in separate processes, and the expression parser.

A seeded sample of the corpus of :mod:`tests.fuzzing` (every kind of case at least once)
runs against ``labc run`` and ``labc analyze``, two processes at a time, each with a time
limit and a 2 GB address space; ``benchmarks/fuzz_corpus.py`` runs the whole corpus.
Property tests check that :func:`parse_expression` never raises anything but
ExpressionError, never takes long, and that what it prints it reads back.
"""

from __future__ import annotations

import string
import sys
import time

import numpy as np
import pytest
import sympy
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from sympy.printing.str import StrPrinter

from labc.references import ExpressionError, T, parse_expression

from . import fuzzing

SAMPLE_SEED = 20240613
SAMPLE_SIZE = 40

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="uses resource limits and process groups")


def test_fuzz_sample_of_hostile_scenarios():
    cases = fuzzing.sample(SAMPLE_SEED, SAMPLE_SIZE)
    assert len(cases) == SAMPLE_SIZE
    assert {c.kind for c in cases} == set(fuzzing.GENERATORS)
    assert sum(c.bad for c in cases) >= 30 and {"run", "analyze"} <= {c.command for c in cases}
    outcomes = fuzzing.run_cases(cases, jobs=2)
    failed = [o.describe() for o in outcomes if not o.passed]
    assert not failed, "\n".join(failed)


def test_fuzz_checks_can_fail(tmp_path):
    # The runner itself: a case whose input is fine, claimed to be bad, must be reported.
    good = fuzzing.Case("self-check", "valid scenario claimed bad", fuzzing._toml(fuzzing.base_tracking()),
                        "analyze", bad=True)
    outcome = fuzzing.run_case(good)
    assert outcome.returncode == 0 and outcome.problems == ["bad input but the exit code is not 2"]


def test_corpus_is_reproducible():
    first, second = fuzzing.corpus(5, 2), fuzzing.corpus(5, 2)
    assert [c.data for c in first] == [c.data for c in second]
    assert len({c.data for c in fuzzing.corpus(6, 2)} - {c.data for c in first}) > 0


# -- the parser -----------------------------------------------------------------------------

PARSE_BOUND = 2.0  # seconds for one call, however hostile the text


def _parse_within_bound(text: str) -> sympy.Expr | None:
    start = time.perf_counter()
    try:
        return parse_expression(text)
    except ExpressionError as exc:
        assert "\n" not in str(exc)
        return None
    finally:
        assert time.perf_counter() - start < PARSE_BOUND, repr(text[:80])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=1200))
def test_parse_any_text_only_expression_error(text):
    _parse_within_bound(text)


_SYMBOLS = "t0123456789.eE+-*/()** ,sincoexplgqrtahbm_[]'\"\\:;=<>!@#%^&|~`{}\n\t"


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(alphabet=_SYMBOLS, min_size=1, max_size=300))
def test_parse_formula_like_text_only_expression_error(text):
    expr = _parse_within_bound(text)
    if expr is not None:
        assert expr.free_symbols <= {T}


_NESTS = st.sampled_from(["sin(", "(", "-(", "exp(", "sqrt(", "t**(", "2**("])


@settings(max_examples=60, deadline=None)
@given(st.lists(_NESTS, min_size=1, max_size=400))
def test_parse_deep_nesting_only_expression_error(openers):
    text = "".join(openers) + "t" + ")" * len(openers)
    expr = _parse_within_bound(text)
    if len(openers) > 30:
        assert expr is None


class _Printer(StrPrinter):
    """SymPy's printer in the parser's vocabulary: ``e`` for E, sqrt(x**2) for Abs(x), floats
    with all their digits (``repr``)."""

    def _print_Float(self, expr: sympy.Float) -> str:
        return repr(float(expr))

    def _print_Exp1(self, expr: sympy.Expr) -> str:
        return "e"

    def _print_Abs(self, expr: sympy.Expr) -> str:
        return f"sqrt(({self._print(expr.args[0])})**2)"


_DECIMALS = st.decimals(min_value=-1000, max_value=1000, places=3, allow_nan=False, allow_infinity=False)
_LEAF = st.one_of(st.just("t"), st.just("pi"), st.just("e"), st.integers(-50, 50).map(str),
                  _DECIMALS.map(lambda d: format(d, "f")))
_FUNCTIONS = st.sampled_from(["sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "sinh", "cosh", "atan", "asin",
                              "acos"])


def _combine(children: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    return st.one_of(
        st.tuples(children, st.sampled_from("+-*/"), children).map(lambda p: f"({p[0]}) {p[1]} ({p[2]})"),
        st.tuples(children, st.integers(-4, 4)).map(lambda p: f"({p[0]})**{p[1]}"),
        st.tuples(_FUNCTIONS, children).map(lambda p: f"{p[0]}({p[1]})"),
        children.map(lambda c: f"-({c})"),
    )


_FORMULAS = st.recursive(_LEAF, _combine, max_leaves=12)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(_FORMULAS)
def test_printed_expressions_read_back(text):
    expr = _parse_within_bound(text)
    assume(expr is not None)
    printed = _Printer().doprint(expr)
    assert set(printed) <= set(string.printable)
    again = parse_expression(printed)
    if again != expr:  # SymPy may order an equal expression differently: compare the functions
        probe = np.array([0.3, 0.7, 1.3, 2.9, 5.1])
        with np.errstate(all="ignore"):
            a = np.broadcast_to(sympy.lambdify(T, expr, "numpy")(probe), probe.shape).astype(complex)
            b = np.broadcast_to(sympy.lambdify(T, again, "numpy")(probe), probe.shape).astype(complex)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-300, equal_nan=True, err_msg=f"{text} -> {printed}")
