"""The reference cache: a formula made once by SymPy is made again without it, to the same bits."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import labc
from labc.compiled.programs import compile_references
from labc.references import ExpressionReference, References, admissible_xi3
from labc.references import cache as reference_cache
from labc.references.expression import ExpressionError

T_GRID = np.linspace(0.0, 40.0, 401)
ORDERS = {"xi1": 4, "xi3": 4, "xi2": 2}


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("LABC_CACHE_DIR", str(tmp_path))
    return tmp_path


def _same(a: ExpressionReference, b: ExpressionReference) -> None:
    np.testing.assert_array_equal(a.derivatives(T_GRID), b.derivatives(T_GRID))
    np.testing.assert_array_equal(a.derivatives(3.7), b.derivatives(3.7))
    assert a.text == b.text and a.expr == b.expr and a.symbolic_derivatives == b.symbolic_derivatives


def test_a_cached_formula_is_the_formula(cache_dir):
    made = ExpressionReference("0.2*t + 12.8*sin(0.25*t)")
    assert len(list(cache_dir.glob("expr-*.json"))) == 1
    again = ExpressionReference("0.2*t + 12.8*sin(0.25*t)")
    assert again._symbolic is None  # from the cache: SymPy not asked
    import inspect

    for f, g in zip(made._functions, again._functions):  # the code lambdify printed, run again
        assert inspect.getsource(f) == inspect.getsource(g)
    programs = [compile_references(References(xi1=r, xi3=r, xi2=r), ORDERS) for r in (made, again)]
    np.testing.assert_array_equal(programs[0].ops, programs[1].ops)
    np.testing.assert_array_equal(programs[0].consts, programs[1].consts)
    _same(made, again)


def test_a_cached_admissible_xi3_is_the_integral(cache_dir):
    made = admissible_xi3("40 + 5e-5*t**2", "0.2*t + 12.8*sin(0.25*t)", 0.0, -1e-3)
    again = admissible_xi3("40 + 5e-5*t**2", "0.2*t + 12.8*sin(0.25*t)", 0.0, -1e-3)
    assert again._symbolic is None and len(list(cache_dir.glob("xi3-*.json"))) == 1
    p = [compile_references(References(xi1=r, xi3=r), {"xi3": 4}) for r in (made, again)]
    np.testing.assert_array_equal(p[0].ops, p[1].ops)
    np.testing.assert_array_equal(p[0].consts, p[1].consts)
    _same(made, again)
    other = admissible_xi3("40 + 5e-5*t**2", "0.2*t + 12.8*sin(0.25*t)", 0.0, 0.0)  # another key
    assert other._symbolic is not None


def test_a_formula_printed_with_common_subexpressions_is_kept_and_made_again_without_sympy(cache_dir):
    """lambdify(cse=True) takes out common subexpressions (``x0 = 0.5*t``): such code is a hit too."""
    import inspect

    text = "0.25*t**2 + 0.4*(1 - cos(0.5*t))"  # its first derivative prints as x0 = 0.5*t; return x0 + 0.2*sin(x0)
    made = ExpressionReference(text)
    sources = [inspect.getsource(f) for f in made._functions]
    assert any("x0 = " in c for c in sources) and all(reference_cache.is_printed_arithmetic(c) for c in sources)
    again = ExpressionReference(text)
    assert again._symbolic is None  # from the cache: SymPy not asked
    _same(made, again)
    xi3 = admissible_xi3(text, "0.5*sin(0.3*t)")
    xi3_again = admissible_xi3(text, "0.5*sin(0.3*t)")
    assert xi3_again._symbolic is None
    _same(xi3, xi3_again)


def test_runs_with_a_warm_cache_give_the_same_files_without_sympy(cache_dir, tmp_path):
    code = ("import sys, labc; sc = labc.load_scenario('paper-tracking'); r = labc.simulate(sc); "
            "print('sympy' in sys.modules, r.csv_text() == open(sys.argv[1]).read() if len(sys.argv) > 1 else '')")
    env = {**os.environ, "LABC_CACHE_DIR": str(cache_dir)}
    first = labc.simulate(labc.load_scenario("paper-tracking"))  # fills the cache
    (tmp_path / "first.csv").write_text(first.csv_text())
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "first.csv")], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out == ["False", "True"]


def test_an_unreadable_entry_is_a_miss_and_is_made_again(cache_dir):
    ExpressionReference("1 + t**3")
    (entry,) = cache_dir.glob("expr-*.json")
    entry.write_text("{not json")
    again = ExpressionReference("1 + t**3")
    assert again._symbolic is not None  # made by SymPy
    assert json.loads(entry.read_text())["parts"] == ["1 + t**3"]  # and kept again


def test_an_empty_cache_dir_setting_turns_the_cache_off(monkeypatch, tmp_path):
    monkeypatch.setenv("LABC_CACHE_DIR", "")
    assert reference_cache.cache_dir() is None
    ExpressionReference("2 + t**3")
    assert ExpressionReference("2 + t**3")._symbolic is not None


def test_formulas_that_need_scipy_are_not_kept(cache_dir):
    import sympy

    from labc.references.expression import T

    ExpressionReference(sympy.erf(T) + T)  # not text: never kept
    admissible_xi3("t**2", "exp(-t**2)", 0.0, 0.0)  # its integral names scipy.special.erf
    assert not list(cache_dir.glob("xi3-*.json"))


@pytest.mark.parametrize("code", [
    "import os\ndef _lambdifygenerated(t):\n    return t",
    "def _lambdifygenerated(t):\n    return __import__('os').system('true')",
    "def _lambdifygenerated(t):\n    return open('/etc/passwd')",
    "def _lambdifygenerated(t):\n    return sin.__class__",
    "def _lambdifygenerated(t):\n    return load('x.npy')",  # a NumPy function that is not a ufunc
    "def _lambdifygenerated(t, x=1):\n    return t",
    "@staticmethod\ndef _lambdifygenerated(t):\n    return t",
    # Assignments other than lambdify's common subexpressions x0, x1, ... each assigned once before use:
    "def _lambdifygenerated(t):\n    sin = cos\n    return sin(t)",
    "def _lambdifygenerated(t):\n    x0 = __import__('os')\n    return t",
    "def _lambdifygenerated(t):\n    x0 = t\n    x0 = x0.real\n    return x0",
    "def _lambdifygenerated(t):\n    x0 = t\n    x0 = 2*x0\n    return x0",
    "def _lambdifygenerated(t):\n    return x0",
    "def _lambdifygenerated(t):\n    x1 = x0\n    x0 = t\n    return x1",
    "def _lambdifygenerated(t):\n    x0 = x1 = t\n    return x0",
    "def _lambdifygenerated(t):\n    x0, x1 = t, t\n    return x0",
    "def _lambdifygenerated(t):\n    x0 += t\n    return x0",
    "def _lambdifygenerated(t):\n    x0: float = t\n    return x0",
    "def _lambdifygenerated(t):\n    x0 = t\n    return x0\n    return t",
    "def _lambdifygenerated(t):\n    x0 = t",
    "def _lambdifygenerated(t):\n    return sin(t, t)",  # a second argument is the ufunc's output: it would write t
    "def _lambdifygenerated(t):\n    x0 = 0.5*t\n    return add(x0, 1.0, t)",
    "def _lambdifygenerated(t: __import__('os').system('true')):\n    return t",
    "def _lambdifygenerated(t):\n    return 9**99999999",  # Python's integers: memory and time
    "def _lambdifygenerated(t):\n    x0 = 9**9\n    return t*x0**x0",
    "def _lambdifygenerated(t):\n    return t*(9**9)**(9**9)",
])
def test_an_entry_whose_code_is_not_printed_arithmetic_is_a_miss_and_never_runs(cache_dir, code):
    """A cache file is data: tampered code is not run, and the formula is made by SymPy again."""
    ExpressionReference("0.5*t + sin(t)")
    (path,) = cache_dir.glob("expr-*.json")
    entry = json.loads(path.read_text())
    assert all(reference_cache.is_printed_arithmetic(c) for c in entry["sources"])  # what labc writes passes
    entry["sources"][0] = code
    path.write_text(json.dumps(entry))
    assert not reference_cache.is_printed_arithmetic(code)
    again = ExpressionReference("0.5*t + sin(t)")
    assert again._symbolic is not None  # a miss: made by SymPy
    np.testing.assert_array_equal(again.derivatives(T_GRID)[0], 0.5 * T_GRID + np.sin(T_GRID))


def test_a_printed_power_of_numbers_is_arithmetic_when_small():
    assert reference_cache.is_printed_arithmetic("def _lambdifygenerated(t):\n    return 2**(1/3)*t + t**3")
    assert reference_cache.is_printed_arithmetic("def _lambdifygenerated(t):\n    x0 = t**2\n    return x0**3")


@pytest.mark.parametrize("srepr", [
    "__import__('pathlib').Path({flag!r}).write_text('x')",
    "Add(Symbol('t', real=True), __import__('pathlib').Path({flag!r}).write_text('x'))",
    "Mul(Symbol('t', real=True), Symbol('t', real=True).__class__)",
    "Symbol('x', real=True)",
    "Pow(Integer(9), Integer(999999999))",
    "Integer(10**60)",
    "Float('nan', precision=53)",
    "Function('f')(Symbol('t', real=True))",
])
def test_a_cached_xi3_whose_sympy_form_is_not_what_labc_writes_is_a_miss_and_never_runs(cache_dir, tmp_path, srepr):
    """The exact form of an admissible xi3 is read from its own syntax tree, never evaluated (sympify would run it)."""
    import pickle

    flag = tmp_path / "ran"
    made = admissible_xi3("t**2", "t")
    (path,) = cache_dir.glob("xi3-*.json")
    entry = json.loads(path.read_text())
    assert reference_cache.is_sympy_repr(entry["srepr"])  # what labc writes passes
    entry["srepr"] = srepr.format(flag=str(flag))
    path.write_text(json.dumps(entry))
    assert not reference_cache.is_sympy_repr(entry["srepr"])
    again = admissible_xi3("t**2", "t")
    assert again._symbolic is not None  # a miss: integrated by SymPy again
    pickle.dumps(again)
    assert again.expr == made.expr and not flag.exists()
    with pytest.raises(ExpressionError, match="not one labc writes"):
        from labc.references.base import expression_from_srepr

        expression_from_srepr(entry["srepr"])
    assert not flag.exists()


@pytest.mark.parametrize("program", [
    [[0, 5], [1.0], 1],  # constant index out of range
    [[2, 0], [], 1],  # ADD on an empty stack
    [[0, 0, 0, 0], [1.0], 2],  # two values left
    [[99, 0, 0, 0], [1.0], 1],  # unknown opcode
    [[8, 0, 1, 0], [5.0, 1.0], 1],  # POLY whose coefficients run past the constants (and before TIME)
    [[0, 0], [1.0], 65],  # deeper than the interpreter's stack
])
def test_an_entry_with_a_malformed_program_is_a_miss(cache_dir, program):
    ExpressionReference("0.5*t + sin(t)")
    (path,) = cache_dir.glob("expr-*.json")
    entry = json.loads(path.read_text())
    assert all(isinstance(p, str) or reference_cache.is_program(p) for p in entry["programs"])
    entry["programs"][0] = program
    path.write_text(json.dumps(entry))
    assert not reference_cache.is_program(program)
    assert ExpressionReference("0.5*t + sin(t)")._symbolic is not None
