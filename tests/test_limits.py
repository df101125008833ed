"""Limits on hostile input (labc.limits): each refusal is one line naming the key, the limit and the fix."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

import labc
from labc import limits
from labc.cli import main
from labc.errors import LabcError, ScenarioError
from labc.outcome import EXIT_BAD_INPUT
from labc.references import ExpressionError, ExpressionReference, admissible_xi3, parse_expression

from .conftest import SMALL_TRACKING

# -- helpers --------------------------------------------------------------------------------


def _load(write_toml, text: str) -> labc.Scenario:
    return labc.load_scenario(write_toml(text))


def _refused(write_toml, text: str, *needles: str) -> str:
    with pytest.raises(ScenarioError) as info:
        _load(write_toml, text)
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message
    return message


def _with(old: str, new: str) -> str:
    assert old in SMALL_TRACKING
    return SMALL_TRACKING.replace(old, new)


# -- files ----------------------------------------------------------------------------------


def test_toml_depth_ignores_brackets_in_strings_and_comments():
    text = 'a = "[[[[{{{{"\nb = \'[[[\'  # [[[[[[\nc = """\n[[[[[\n"""\nd = [[1], [2]]\n'
    assert limits.toml_depth(text) == (2, 6)


@pytest.mark.parametrize("nested", ["[" * 5000 + "]" * 5000, "{b=" * 5000 + "1" + "}" * 5000,
                                    "[" * 51 + "]" * 51])
def test_deep_toml_is_refused_before_parsing(write_toml, nested):
    message = _refused(write_toml, SMALL_TRACKING + f"\nx = {nested}\n", "nested more than 50 levels",
                       "MAX_TOML_DEPTH")
    line = (SMALL_TRACKING + "\nx").count("\n") + 1
    assert f"line {line}:" in message  # the line of x


def test_toml_scan_is_linear():
    # Unterminated triple quotes, each after an escaped one: once rescanned the file per line.
    for text in ('\\"""\n' * 200_000, '"' * 1_000_000, "[" * 1_000_000, "# [[[[\n" * 100_000):
        start = time.perf_counter()
        limits.toml_depth(text, limits.MAX_TOML_DEPTH)
        assert time.perf_counter() - start < 1.0


def test_toml_nesting_within_the_limit_reaches_the_key_check(write_toml):
    _refused(write_toml, SMALL_TRACKING + "\nx = " + "[" * 50 + "]" * 50 + "\n", "simulation.x: unknown key")


def test_deep_dotted_keys_are_refused(write_toml):
    _refused(write_toml, SMALL_TRACKING + "\n[simulation.a" + ".a" * 60 + "]\nb = 1\n", "nested more than 50 levels")


def test_large_file_is_refused_before_reading(write_toml):
    path = write_toml(SMALL_TRACKING + "#" * 1_100_000 + "\n")
    with pytest.raises(ScenarioError, match=r"1,100,\d{3} bytes, more than the limit of 1,000,000 .*MAX_FILE_BYTES"):
        labc.load_scenario(path)


def test_integer_past_pythons_digit_limit(write_toml):
    # tomllib raises ValueError (not TOMLDecodeError) for more than 4300 digits.
    message = _refused(write_toml, _with("k10 = 1.0", "k10 = 1" + "0" * 5000), "a value cannot be read",
                       "4300 digits")
    assert len(message) < 300


def test_huge_values_are_shortened_in_messages(write_toml):
    message = _refused(write_toml, _with('xi1 = "0.5*t**2 + 1"', "xi1 = [" + "[" * 40 + "]" * 40 + "]"),
                       "reference.xi1", "expected an expression")
    assert len(message) < 300
    message = _refused(write_toml, _with("k10 = 1.0", 'k10 = "' + "9" * 100_000 + '"'), "gains.k10")
    assert len(message) < 300
    message = _refused(write_toml, SMALL_TRACKING + "\n" + "k" * 5000 + " = 1\n", "unknown key")
    assert len(message) < 400


# -- magnitudes -----------------------------------------------------------------------------


@pytest.mark.parametrize("old, new, needles", [
    ("duration = 4.0", "duration = 1e308", ("duration: 1e+308 is above the limit of 1e+06", "MAX_DURATION")),
    ("duration = 4.0", "duration = 1e12", ("duration: 1e+12",)),
    ("xi = [1.1, 0.0, 0.05]", "xi = [1e150, 1e150, 1e150]", ("initial.xi[0]: 1e+150", "MAX_STATE")),
    ("xi_dot = [0.0, 0.0, 0.0]", "xi_dot = [0.0, -2e6, 0.0]", ("initial.xi_dot[1]: -2e+06 is below",)),
    ("k10 = 1.0", "k10 = 1" + "0" * 400, ("gains.k10: the integer", "too large for a float")),
    ("k30 = 9.0", "k30 = 1e308", ("gains.k30: 1e+308 is above the limit of 1e+08", "GAIN_RANGE")),
    ("k11 = 2.0", "k11 = 1e-9", ("gains.k11: 1e-09 is below the limit of 1e-06",)),
    ("rtol = 1e-10", "rtol = 1e-15", ("simulation.rtol", "double precision", "RTOL_RANGE")),
    ("rtol = 1e-10", "rtol = 2.0", ("simulation.rtol: 2 is above the limit of 1",)),
    ("atol = 1e-12", "atol = 1e-300", ("simulation.atol", "ATOL_RANGE")),
    ("output_step = 0.05", "output_step = 0.05\nmax_step = 1e-300",
     ("simulation.max_step: 1e-300 s makes 4e+300 integrator steps", "MAX_INTEGRATOR_STEPS")),
    ("output_step = 0.05", "output_step = 0.05\nsample_time = 10",
     ("simulation.sample_time: 10 s is longer than the duration (4 s): the run would have one sample",)),
    ("output_step = 0.05", "output_step = 0.05\nmax_xi2_ez = 1e300", ("simulation.max_xi2_ez",)),
    ("output_step = 0.05", "output_step = 0.05\ndivergence_bound = 1e200", ("simulation.divergence_bound",)),
    ("output_step = 0.05", "output_step = 0.05\nwall_time = 1e9", ("simulation.wall_time",)),
    ("output_step = 0.05", "output_step = 0.05\nmax_rows = 2.5", ("simulation.max_rows: 2.5 is not a whole",)),
    ("output_step = 0.05", "output_step = 0.05\nmax_rows = 0", ("simulation.max_rows: 0.0 must be > 0",)),
    ('xi1 = "0.5*t**2 + 1"', "xi1 = 1e150", ("reference.xi1: 1e+150",)),
])
def test_out_of_range_numbers_are_refused(write_toml, old, new, needles):
    message = _refused(write_toml, _with(old, new), *needles)
    assert "docs/limits.md" in message or "sample" in message or "integer" in message or "whole" in message \
        or "> 0" in message


POSITIONING = """
controller = "positioning"
duration = 4.0
[initial]
xi = [1.0, 0.0, 1e-3]
[gains]
k10 = 0.15
k11 = 0.15
k20 = 0.45
k21 = 0.45
k30 = 0.95
k31 = 0.95
"""


@pytest.mark.parametrize("table", ["[plan]\nhorizon = 1e-300\n",
                                   "[study]\nxi_low = [0, 0, 0]\nxi_high = [1, 1, 1]\nplan_horizon = 1e-300\n"])
def test_tiny_plan_horizon_is_refused(write_toml, table):
    # 1e-300 s divided by zero in the planner (an internal error).
    _refused(write_toml, POSITIONING + table, "horizon: 1e-300 is below the limit of 0.001", "PLAN_HORIZON_RANGE")


def test_study_step_making_too_many_steps_is_refused(write_toml):
    study = "\n[study]\nxi_low = [0, 0, 0]\nxi_high = [1, 1, 1]\nstep = 1e-3\n"
    text = _with("duration = 4.0", "duration = 1e5") + study
    _refused(write_toml, text, "study.step: 0.001 s makes 1e+08 RK4 steps", "MAX_STUDY_STEPS")


def test_limits_are_read_when_a_check_runs(write_toml, monkeypatch):
    text = _with("duration = 4.0", "duration = 2e6")
    _refused(write_toml, text, "duration")
    monkeypatch.setattr(limits, "MAX_DURATION", 1e7)
    monkeypatch.setattr(limits, "DEFAULT_MAX_ROWS", 10**8)
    assert _load(write_toml, text).duration == 2e6


# -- rows -----------------------------------------------------------------------------------


def test_rows_are_estimated_before_the_run(small_tracking_file):
    sc = labc.load_scenario(small_tracking_file)
    with pytest.raises(ScenarioError) as info:
        labc.simulate(sc, output_step=1e-6)
    message = str(info.value)
    assert "simulation.output_step: the run would hold 4e+06 output rows" in message
    assert "about 4.8 GB of memory, more than simulation.max_rows = 1,000,000" in message
    assert "labc run --max-rows" in message
    with pytest.raises(ScenarioError, match=r"simulation.sample_time: the run would hold 4e\+06 samples"):
        labc.simulate(sc, sample_time=1e-6)
    with pytest.raises(ScenarioError, match=r"would hold 81 output rows .*max_rows = 50"):
        labc.simulate(sc, max_rows=50)
    assert labc.simulate(sc, max_rows=81).status == "completed"


def test_default_output_step_is_named_when_rows_are_too_many(write_toml):
    sc = _load(write_toml, _with("output_step = 0.05", "").replace("duration = 4.0", "duration = 20000.0"))
    with pytest.raises(ScenarioError, match=r"simulation.output_step \(default 0.01 s\): the run would hold 2e\+06"):
        sc.check_run_size()


def test_max_rows_option_of_labc_run(tmp_path, small_tracking_file, capsys):
    code = main(["run", str(small_tracking_file), "--out", str(tmp_path / "o"), "--no-figures", "--max-rows", "10"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_BAD_INPUT and len(err) == 1
    assert "(an option overrides [simulation]): simulation.output_step: the run would hold 81" in err[0]
    assert not (tmp_path / "o" / "timeseries.csv").exists()


# -- expression text ------------------------------------------------------------------------


@pytest.mark.parametrize("text, needle", [
    ("sin(" * 40 + "t" + ")" * 40, "nested more than 20 levels"),
    ("sin(" * 199 + "t" + ")" * 199, "nested more than 20 levels"),
    ("**".join(["t"] * 100), "nested more than 20 levels"),
    ("-" * 30 + "t", "nested more than 20 levels"),
    ("(" * 25 + "t" + ")" * 25, "MAX_EXPRESSION_DEPTH"),
    ("+".join(["sin(t)"] * 51), "51 function calls, more than the limit of 50"),
    ("t" * 1001, "1001 characters long"),
    ("(t**50)**3", "t**150"),
    ("t**60*t**60", "exponent above 100"),
    ("asin(9)*t", "'asin(9)' is not real"),
    ("tanh(acos(2)**t)", "'acos(2)' is not real"),
    ("1if t else 2", "syntax error"),
])
def test_expression_text_limits(text, needle):
    start = time.perf_counter()
    with pytest.raises(ExpressionError) as info:
        parse_expression(text)
    assert time.perf_counter() - start < 1.0
    assert needle in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("text", ["sin(" * 20 + "t" + ")" * 20, "-(" * 10 + "t" + ")" * 10,
                                  "+".join(["sin(t)"] * 50), "t**100", "exp(-((t - 5)/2)**2)*sin(3*t)"])
def test_expressions_at_the_limits_are_accepted(text):
    assert parse_expression(text).free_symbols <= {labc.references.T}


def test_nesting_measure():
    assert limits.expression_text_problem("sin(cos(t))") is None
    depth = limits.MAX_EXPRESSION_DEPTH
    assert limits.expression_text_problem("(" * depth + "t" + ")" * depth) is None
    assert limits.expression_text_problem("(" * (depth + 1) + "t" + ")" * (depth + 1)) is not None
    # ** chains count per level; a binary operator ends the chain, 1e-5 is one number.
    assert limits.expression_text_problem("*".join(["t**2"] * 100)) is None
    assert limits.expression_text_problem(" + ".join(["1e-5*t"] * 100)) is None


def test_no_warning_reaches_the_terminal(recwarn):
    for text in ("1if t else 2", "'\\d'", "0x1for"):
        with pytest.raises(ExpressionError):
            parse_expression(text)
    assert not [w for w in recwarn.list if issubclass(w.category, (SyntaxWarning, DeprecationWarning))]


# -- derivatives and integrals (worker) -----------------------------------------------------


@pytest.mark.parametrize("text, needle", [
    ("*".join(f"sin({i + 1}*t)" for i in range(25)), "would have about"),
    ("sin(" * 12 + "t" + ")" * 12, "more than the limit of 20000 nodes"),
    ("**".join(["t"] * 7), "MAX_EXPRESSION_NODES"),
])
def test_derivatives_too_large_are_refused_quickly(text, needle):
    start = time.perf_counter()
    with pytest.raises(ExpressionError) as info:
        ExpressionReference(text)
    assert time.perf_counter() - start < 8.0
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_slow_integration_ends_at_the_time_limit(monkeypatch):
    monkeypatch.setattr(limits, "INTEGRATION_TIMEOUT", 1.0)
    start = time.perf_counter()
    with pytest.raises(ExpressionError) as info:
        admissible_xi3("0.5*t**2", "(1+t)**100*sin(t)")
    assert time.perf_counter() - start < 5.0
    message = str(info.value)
    assert "SymPy did not finish integrating it twice within 1 s" in message
    assert "INTEGRATION_TIMEOUT" in message and "xi3 explicitly" in message and "\n" not in message


def test_slow_differentiation_ends_at_the_time_limit(monkeypatch):
    monkeypatch.setattr(limits, "DIFFERENTIATION_TIMEOUT", 0.05)
    with pytest.raises(ExpressionError, match=r"did not finish differentiating it within 0.05 s"):
        ExpressionReference("exp(sin(t)*cos(t)/(1+t**2))*tanh(log(1+t**2))")


@pytest.mark.parametrize("use_worker", [True, False])
def test_sympy_failure_becomes_expression_error(monkeypatch, use_worker):
    monkeypatch.setattr(limits, "USE_WORKER", use_worker)
    with pytest.raises(ExpressionError) as info:
        admissible_xi3("0.5*t**2", "1/(1+t**5)")
    message = str(info.value)
    assert "SymPy failed integrating it twice (PolynomialDivisionFailed" in message
    assert "'1.0/(t**5 + 1)'" in message and "xi3 explicitly" in message and "\n" not in message


def test_scenario_names_the_key_of_a_slow_integral(write_toml, monkeypatch):
    monkeypatch.setattr(limits, "INTEGRATION_TIMEOUT", 1.0)
    text = _with('xi3 = "0.1*t**2 + 0.2*sin(t)"', 'xi2 = "(1+t)**100*sin(t)"')
    _refused(write_toml, text, "reference (xi3 built from xi1 and xi2):", "within 1 s", "give reference.xi3")


def test_shipped_references_unchanged_by_the_worker():
    # The worker returns derivatives; the caller lambdifies: same numbers as before.
    sc = labc.load_scenario("paper-tracking")
    t = np.linspace(0.0, 100.0, 7)
    xi3 = sc.references().xi3
    expected = admissible_xi3("40 + 5e-5*t**2", "0.2*t + 12.8*sin(0.25*t)", 0.0, -1e-3)
    np.testing.assert_array_equal(xi3.derivatives(t), expected.derivatives(t))
    np.testing.assert_allclose(xi3.derivatives(t, 2)[2], sc.references().xi2(t) * 1e-4, rtol=1e-12)


# -- bounded_call itself --------------------------------------------------------------------


def _sleep(seconds: float) -> float:
    time.sleep(seconds)
    return seconds


def _pid() -> int:
    return os.getpid()


def _fail_with(kind: str) -> None:
    if kind == "labc":
        raise ScenarioError("one line")
    if kind == "value":
        raise ValueError("bad\nvalue")
    if kind == "exit":
        os._exit(3)
    if kind == "memory":
        bytearray(1 << 30)


def test_bounded_call_returns_and_times_out():
    assert limits.bounded_call(_sleep, (0.0,), 5.0) == 0.0
    start = time.perf_counter()
    with pytest.raises(limits.BoundedCallError) as info:
        limits.bounded_call(_sleep, (30.0,), 0.5)
    assert info.value.kind == "timeout" and time.perf_counter() - start < 3.0


def test_bounded_call_errors():
    with pytest.raises(ScenarioError, match="one line"):
        limits.bounded_call(_fail_with, ("labc",), 5.0)
    with pytest.raises(limits.BoundedCallError) as info:
        limits.bounded_call(_fail_with, ("value",), 5.0)
    assert info.value.kind == "error" and info.value.detail == "ValueError: bad value"
    with pytest.raises(limits.BoundedCallError) as info:
        limits.bounded_call(_fail_with, ("exit",), 5.0)
    assert info.value.kind == "crashed" and "exit code 3" in info.value.detail


def test_bounded_call_memory(monkeypatch):
    monkeypatch.setattr(limits, "WORKER_MEMORY", 256 * 1024**2)
    with pytest.raises(limits.BoundedCallError) as info:
        limits.bounded_call(_fail_with, ("memory",), 10.0)
    assert info.value.kind == "memory"


def test_one_worker_per_session_and_a_new_one_after_a_timeout():
    with limits.worker_session():
        first, second = limits.bounded_call(_pid, (), 5.0), limits.bounded_call(_pid, (), 5.0)
        with pytest.raises(limits.BoundedCallError):
            limits.bounded_call(_sleep, (30.0,), 0.3)
        third = limits.bounded_call(_pid, (), 5.0)
    assert first == second != os.getpid()
    assert third not in (first, os.getpid())


def test_without_worker_the_call_runs_here(monkeypatch):
    monkeypatch.setattr(limits, "USE_WORKER", False)
    assert limits.bounded_call(_pid, (), 5.0) == os.getpid()


def test_labc_errors_cross_the_process_boundary_intact():
    with pytest.raises(LabcError) as info:
        limits.bounded_call(_fail_with, ("labc",), 5.0)
    assert type(info.value) is ScenarioError


# -- hostile references at run time ---------------------------------------------------------


@pytest.mark.parametrize("key, text, needle", [
    ("xi1", "exp(exp(exp(exp(exp(t)))))", "the value is not finite at t = 0 s (inf: overflow"),
    ("xi1", "log(t)", "the value is not finite at t = 0 s (-inf"),
    ("xi1", "1/t", "not finite at t = 0 s (inf"),
    ("xi1", "sqrt(t-1)", "not finite at t = 0 s (nan: undefined there"),
    ("xi1", "sin(t)/t", "NaN at t = 0 s although finite next to it: a 0/0 such as sin(t)/t"),
    ("xi2", "log(t)", "not finite at t = 0 s (-inf"),
    ("xi2", "1/t", "not finite at t = 0 s (inf"),
    ("xi2", "sqrt(t-1)", "not finite at t = 0 s (nan"),
    ("xi2", "sin(t)/t", "0/0"),
    ("xi3", "exp(exp(exp(exp(exp(t)))))", "not finite at t = 0 s (inf"),
    ("xi3", "sqrt(t-2)", "not finite at t = 0 s (nan"),
])
def test_hostile_references_name_the_key_and_time(write_toml, key, text, needle):
    reference = {"xi1": 'xi1 = "0.5*t**2 + 1"', "xi3": 'xi3 = "0.1*t**2 + 0.2*sin(t)"'}
    if key == "xi2":
        reference["xi3"] = f'xi2 = "{text}"'
    else:
        reference[key] = f'{key} = "{text}"'
    body = SMALL_TRACKING.replace('xi1 = "0.5*t**2 + 1"\nxi3 = "0.1*t**2 + 0.2*sin(t)"',
                                  f'{reference["xi1"]}\n{reference["xi3"]}')
    _refused(write_toml, body, f"reference.{key}: ", needle)


def test_wall_time_advice_fits_an_implicit_method(write_toml):
    # xi1 starts on its reference, so D has no zeros to find; Radau stalls on k10 = 1e8.
    text = _with("k10 = 1.0", "k10 = 1e8").replace('method = "DOP853"', 'method = "Radau"')
    sc = _load(write_toml, text.replace("xi = [1.1, 0.0, 0.05]", "xi = [1.0, 0.0, 0.05]") + "wall_time = 0.5\n")
    res = labc.simulate(sc)
    assert res.status == "failed" and "gave up after 0.5 s" in res.message
    assert "method = 'Radau'" not in res.message and "smaller gains" in res.message
