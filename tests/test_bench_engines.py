"""The helpers of benchmarks/bench_engines.py (no timing is asserted)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Literal

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_engines.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_engines", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_supported_engines_without_keyword_is_python_only(bench):
    def run(loop, states, span):
        return None

    assert bench.supported_engines(run) == ("python",)


def test_supported_engines_reads_a_literal_annotation(bench):
    def run(loop, engine: Literal["python", "compiled", "gpu"] = "python"):
        return None

    assert bench.supported_engines(run) == ("python", "compiled", "gpu")


def test_supported_engines_falls_back_to_the_default_names(bench):
    def run(loop, engine: str = "python"):
        return None

    assert bench.supported_engines(run, ("python", "compiled")) == ("python", "compiled")


def test_the_batch_functions_are_inspected_without_error(bench):
    from labc.analysis.study import run_study
    from labc.simulate.batch import run_batch

    for f in (run_batch, run_study):
        engines = bench.supported_engines(f)
        assert "python" in engines


def test_max_error_is_the_largest_absolute_difference(bench):
    a = np.zeros((3, 6))
    b = a.copy()
    b[1, 4] = -2.5
    b[2, 0] = 1.0
    assert bench.max_error(b, a) == 2.5


def test_cpu_medians_returns_the_warm_up_outputs_and_counts_calls(bench):
    calls = {"a": 0, "b": 0}

    def task(name):
        def f():
            calls[name] += 1
            return name.upper()
        return f

    medians, outputs = bench.cpu_medians({"a": task("a"), "b": task("b")}, repeats=3)
    assert outputs == {"a": "A", "b": "B"}
    assert calls == {"a": 4, "b": 4}  # one warm-up and three timed calls each
    assert set(medians) == {"a", "b"} and all(m >= 0 for m in medians.values())


def test_machine_names_the_versions(bench):
    info = bench.machine()
    assert {"cpu", "cores", "python", "numpy", "scipy", "numba"} <= set(info)
