"""The compiled engine runs the same law, references and stop rules as the python engine, and
gives the same results: states to 1e-8 relative (in practice to rounding), the same statuses,
zeros, verdicts and messages."""

from __future__ import annotations

import numpy as np
import pytest

import labc
from labc.compiled.programs import NotCompilable, compile_references
from labc.references import Constant, Exponential, Polynomial, Product, References, Sinusoid, Sum, to_reference

STATES = ("xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot")


def _compiled_values(references, t):
    from labc.compiled import kernels as K

    programs = compile_references(references, K.REFERENCE_ORDERS)
    out = np.empty(len(programs.layout))
    K.eval_programs(programs.ops, programs.bounds, programs.consts, t, out, np.empty(64))
    return out


@pytest.mark.parametrize("xi1", [
    Polynomial([40.0, 0.0, 5e-5]), Sum(Sinusoid(0.3, 1.7, 0.2), Exponential(-0.5, -0.3), Constant(2.0)),
    Product(Sinusoid(1.0, 0.5), Polynomial([1.0, 0.2, -0.01])), to_reference("0.5*t**2 + sin(pi*t)*exp(-t/3)"),
    to_reference("sqrt(1 + t**2) + atan(t) - log(2 + t) + tanh(t)/cosh(t)"),
])
def test_reference_programs_compute_what_the_references_compute(xi1):
    refs = References(xi1=xi1, xi3=Sinusoid(0.2, 0.25), xi2=Polynomial([0.1, 0.2]))
    for t in np.linspace(0.0, 12.0, 37):
        got = _compiled_values(refs, t)
        ev = refs.evaluate(t, {"xi1": 4, "xi3": 4, "xi2": 2})
        want = np.concatenate([ev["xi1"], ev["xi3"], ev["xi2"]])
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)


def test_planned_references_compile_bit_for_bit():
    sc = labc.load_scenario("paper-positioning-planned")
    refs = sc.references()
    for t in np.linspace(0.0, 40.0, 81):
        ev = refs.evaluate(t, {"xi1": 4, "xi3": 4, "xi2": 2})
        np.testing.assert_array_equal(_compiled_values(refs, t), np.concatenate([ev["xi1"], ev["xi3"], ev["xi2"]]))


def _pair(name, **changes):
    sc = labc.load_scenario(name) if isinstance(name, str) else name
    if changes:
        sc = labc.scenario_from_dict({**sc.to_dict(), **changes})
    return labc.simulate(sc, engine="python"), labc.simulate(sc, engine="compiled")


def _strict_rows(result) -> slice:
    """The rows both engines must agree on to 1e-8: all of them, except the row where a run noticed a pole.

    That last row of a singular run is where abs(xi2_ez) passed its threshold, next to the zero of
    D: u2 grows like 1/D^3 there, so rounding differences between the engines' arithmetic are
    amplified without bound, and the two engines notice the pole at steps that differ in the last
    digits (the zero itself is located identically: its time is compared to 1e-12).
    """
    return slice(0, len(result.t) - 1) if result.status == "singular" else slice(None)


def _assert_detection_rows_close(python, compiled, states=STATES):
    if python.status == "singular":
        assert compiled.t[-1] == pytest.approx(python.t[-1], rel=1e-6)
        for name in states:
            assert compiled[name][-1] == pytest.approx(python[name][-1], rel=1e-2, abs=1e-8 * max(
                1.0, float(np.max(np.abs(python[name]))))), name


class RunAccuracy:
    """How far a completed python run is from the same run at a hundred times tighter tolerances.

    The engines must agree to 1e-8 relative, or, where a closed loop divides by a small D (a
    vanishing u1_ref) and the run's own integration error is larger than that, to twice that
    error: two engines cannot agree better than either is accurate. Computed only when the
    1e-8 check fails, so a well-conditioned run is held to 1e-8.
    """

    def __init__(self, scenario, python) -> None:
        self.scenario, self.python, self._reference = scenario, python, None

    def allowed(self, col: str, scale: float) -> float:
        if self.scenario is None or self.python.status != "completed":
            return 1e-8 * scale
        if self._reference is None:
            sim = self.scenario.simulation
            tighter = self.scenario.with_simulation(rtol=sim.rtol / 100, atol=sim.atol / 100)
            self._reference = labc.simulate(tighter, engine="compiled")
        a, r = self.python[col], self._reference[col]
        ok = np.isfinite(a) & np.isfinite(r)
        return max(1e-8 * scale, 2.0 * float(np.max(np.abs(a[ok] - r[ok]), initial=0.0)))

    def summary_close(self, key: str, got: float, want: float) -> bool:
        """A summary number within 1e-6 relative, or within twice the python run's own error of it."""
        if got == pytest.approx(want, rel=1e-6, abs=1e-9):
            return True
        self.allowed("t", 1.0)  # makes the reference run
        if self._reference is None:
            return False
        ref = self._reference.summary.get(key)
        return isinstance(ref, float) and abs(got - want) <= 2.0 * abs(want - ref)


def _within(diff: float, col: str, scale: float, accuracy: "RunAccuracy | None") -> bool:
    return diff <= 1e-8 * scale or (accuracy is not None and diff <= accuracy.allowed(col, scale))


def _assert_same(python, compiled, rtol=1e-8, accuracy: "RunAccuracy | None" = None, states=STATES):
    """``states``: the columns held to ``rtol`` (a dynamic controller's own states after the chained ones)."""
    assert compiled.metadata["simulator"]["engine"] == "compiled", compiled.notes
    assert python.status == compiled.status
    strict = _strict_rows(python)
    assert len(python.t) == len(compiled.t)
    np.testing.assert_array_equal(python.t[strict], compiled.t[strict])
    _assert_detection_rows_close(python, compiled, states)
    for name in states:  # relative to each state's size over the run
        a, b = python[name][strict], compiled[name][strict]
        scale = max(float(np.max(np.abs(a))), 1e-300)
        diff = float(np.max(np.abs(a - b)))
        assert diff <= rtol * scale or (accuracy is not None and _within(diff, name, scale, accuracy)), name
    assert [c["verdict"] for c in python.crossings] == [c["verdict"] for c in compiled.crossings]
    np.testing.assert_allclose([c["time"] for c in python.crossings], [c["time"] for c in compiled.crossings],
                               rtol=0, atol=1e-12)
    if python.stop is not None:
        assert compiled.stop.time == pytest.approx(python.stop.time, abs=1e-12)
        assert compiled.stop.quantity == python.stop.quantity


def test_tracking_with_xi2_given():
    python, compiled = _pair("paper-tracking", duration=30.0)
    _assert_same(python, compiled)


def test_tracking_with_xi3_given():
    sc = labc.scenario_from_dict({"name": "t3", "task": "tracking", "duration": 10.0,
                                  "initial": {"xi": [1.1, 0.0, 0.05]},
                                  "gains": {"k10": 1.0, "k11": 2.0, "k20": 4.0, "k21": 4.0, "k30": 9.0, "k31": 6.0},
                                  "reference": {"xi1": "0.5*t**2 + 1", "xi3": "0.1*t**2 + 0.2*sin(t)"}})
    _assert_same(*_pair(sc))


def test_singular_positioning_stops_at_the_same_zero():
    python, compiled = _pair("paper-positioning")
    assert python.status == "singular"
    _assert_same(python, compiled)
    assert compiled.stop.message == python.stop.message


def test_planned_damped_and_limited_laws():
    _assert_same(*_pair("paper-positioning-planned"))
    _assert_same(*_pair("paper-positioning", duration=30.0, law={"sacrificed": "damped", "epsilon": 0.01}))
    _assert_same(*_pair("paper-positioning-planned", limits={"u1": 0.05, "u2": 0.01}))


def test_a_threshold_far_from_any_zero_is_noted_the_same_way():
    sc = labc.scenario_from_dict({"name": "x", "task": "tracking", "duration": 20.0, "initial": {"xi": [40.0, 0, 0]},
                                  "gains": {"k10": 0.72, "k11": 0.72, "k20": 0.55, "k21": 0.55, "k30": 0.9,
                                            "k31": 0.9},
                                  "reference": {"xi1": "40 + 5e-5*t**2", "xi3": "sin(t)"}})
    python, compiled = _pair(sc)
    _assert_same(python, compiled)
    assert python.notes == compiled.notes and any("not a singularity" in n for n in compiled.notes)


def _continuous_scenarios():
    """Every shipped scenario `labc run` integrates continuously (the machines' too), and variants of the laws and
    limits (more machine variants: tests/test_compiled_machines.py)."""
    from labc.shipped import shipped_scenarios

    cases = [(name, labc.load_scenario(name)) for name in sorted(shipped_scenarios())]
    cases = [(name, sc) for name, sc in cases if not sc.simulation.sampled]
    variants = {"damped": ("paper-positioning", {"law": {"sacrificed": "damped", "epsilon": 0.01}}),
                "damped-tracking": ("paper-tracking", {"law": {"sacrificed": "damped", "epsilon": 1e-3}}),
                "limited": ("paper-positioning", {"limits": {"u1": 0.05, "u2": 0.01}}),
                "limited-planned": ("paper-positioning-planned", {"limits": {"u1": 0.05, "u2": 0.01}})}
    for name, (base, changes) in variants.items():
        cases.append((name, labc.scenario_from_dict({**labc.load_scenario(base).to_dict(), **changes,
                                                    "name": name})))
    return cases


CONTINUOUS = _continuous_scenarios()


def test_the_cases_cover_every_shipped_continuous_scenario():
    names = {name for name, _ in CONTINUOUS}
    assert {"paper-tracking", "paper-positioning", "paper-positioning-planned"} <= names
    assert {"ppr-path", "ppr-park", "hovercraft-park"} <= names
    assert "paper-positioning-sampled" not in names


def test_a_machine_runs_on_the_compiled_engine():
    """The compiled kernels integrate the planar machines through their maps: a machine's run is compiled by
    default, with nothing to say about it, and ``engine="python"`` still runs SciPy."""
    res = labc.simulate(labc.load_scenario("ppr-park"), output_step=0.5)
    assert res.metadata["simulator"]["engine"] == "compiled"
    assert res.metadata["simulator"]["engine_fallback"] is None
    assert not any("engine" in n for n in res.notes)
    checked = labc.simulate(labc.load_scenario("ppr-park"), output_step=0.5, engine="python")
    assert checked.metadata["simulator"]["engine"] == "python"


@pytest.mark.parametrize("name, sc", CONTINUOUS, ids=[name for name, _ in CONTINUOUS])
def test_both_engines_agree_on_every_continuous_scenario(name, sc):
    python, auto = labc.simulate(sc, engine="python"), labc.simulate(sc)
    assert python.metadata["simulator"]["engine"] == "python"
    assert auto.metadata["simulator"]["engine"] == "compiled", auto.notes  # the default runs it compiled
    assert auto.metadata["simulator"]["engine_fallback"] is None
    accuracy = RunAccuracy(sc, python)
    _assert_same(python, auto, accuracy=accuracy)
    assert python.columns == auto.columns
    strict = _strict_rows(python)
    for col in python.columns:  # every signal, relative to its size and to the sizes it is computed from
        a, b = python[col][strict], auto[col][strict]
        np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b), err_msg=col)
        ok = np.isfinite(a)
        scale = float(np.max(np.abs(a[ok]), initial=1e-300))
        if col in ("e1", "e2", "e3"):  # e_i = xi_i,ref - xi_i: rounding of xi_i
            scale = max(scale, float(np.max(np.abs(python[f"xi{col[1]}"][strict]))),
                        float(np.max(np.abs(python[f"xi{col[1]}_ref"][strict]))))
        assert _within(float(np.max(np.abs(a[ok] - b[ok]), initial=0.0)), col, scale, accuracy), col
    assert python.notes == auto.notes
    assert [c["kind"] for c in python.crossings] == [c["kind"] for c in auto.crossings]
    if python.stop is not None:  # the zero, its verdict and the advice; the state where the pole was noticed may differ
        where = "; at t = "
        assert auto.stop.message.split(where)[0] == python.stop.message.split(where)[0]
        assert auto.stop.message.split("; ")[-1] == python.stop.message.split("; ")[-1]
    assert python.summary.keys() == auto.summary.keys()
    singular = python.status == "singular"
    for key, value in python.summary.items():
        if isinstance(value, float) and singular and key.startswith(("final_", "peak_", "min_")):  # the detection row
            # holds the final values and, near the pole, the peaks and min abs(D): see _strict_rows
            assert auto.summary[key] == pytest.approx(value, rel=1e-2), key
        elif isinstance(value, float):
            assert accuracy.summary_close(key, auto.summary[key], value), key
        else:
            assert auto.summary[key] == value, key


def test_the_default_engine_says_what_ran_and_why():
    from tests.test_interfaces import LinearStabiliser

    sc = labc.load_scenario("paper-positioning")
    own = labc.simulate(sc, controller=LinearStabiliser())  # a user's controller: no kernel
    sim = own.metadata["simulator"]
    assert sim["engine"] == "python" and sim["engine_requested"] == "auto"
    assert sim["engine_fallback"] == "the compiled engine cannot run this loop (controller 'linear-test' has no " \
                                     "compiled kernel)"
    assert any(n.startswith(sim["engine_fallback"]) and n.endswith("it ran on the python engine") for n in own.notes)
    rk = labc.simulate(sc, method="RK45")
    assert rk.metadata["simulator"]["engine"] == "python"
    assert "DOP853, not RK45" in rk.metadata["simulator"]["engine_fallback"]
    sampled = labc.simulate(labc.load_scenario("paper-positioning-sampled"))  # the compiled sampled engine
    assert sampled.metadata["simulator"]["engine"] == "compiled"
    assert sampled.metadata["simulator"]["engine_fallback"] is None
    own_sampled = labc.simulate(labc.load_scenario("paper-positioning-sampled"), controller=LinearStabiliser())
    assert own_sampled.metadata["simulator"]["engine"] == "python"
    assert own_sampled.metadata["simulator"]["engine_fallback"] == (
        "the compiled sampled engine cannot run this loop (controller 'linear-test' has no compiled sampled kernel "
        "(the LABC law has))")
    assert not any("engine" in n for n in own_sampled.notes)  # a sampled fallback: a note only when asked
    checked = labc.simulate(sc, engine="python")
    assert checked.metadata["simulator"]["engine_requested"] == "python"
    assert checked.metadata["simulator"]["engine_fallback"] is None


def test_labc_run_uses_the_compiled_engine_unless_told_python(tmp_path):
    import json

    from labc.cli import main

    for engine, expected in ((None, "compiled"), ("python", "python"), ("compiled", "compiled")):
        out = tmp_path / str(engine)
        args = ["run", "paper-positioning-planned", "--no-figures", "--out", str(out)]
        assert main(args + ([] if engine is None else ["--engine", engine])) == 0
        sim = json.loads((out / "result.json").read_text())["metadata"]["simulator"]
        assert sim["engine"] == expected and sim["engine_requested"] == (engine or "auto")
    assert (tmp_path / "None" / "timeseries.csv").read_text() == (tmp_path / "python" / "timeseries.csv").read_text()


def test_what_the_compiled_engine_cannot_run_runs_on_the_python_engine():
    from tests.test_interfaces import LinearStabiliser

    sc = labc.load_scenario("paper-positioning")
    res = labc.simulate(sc, controller=LinearStabiliser(), engine="compiled")
    assert res.status == "completed" and res.metadata["simulator"]["engine"] == "python"
    assert any("compiled engine cannot run this loop (controller 'linear-test' has no compiled kernel)" in n
               for n in res.notes)
    sampled = labc.simulate(labc.load_scenario("paper-positioning-sampled"), controller=LinearStabiliser(),
                            engine="compiled")
    assert sampled.metadata["simulator"]["engine"] == "python" and any(
        "compiled sampled engine cannot run this loop" in n and n.endswith("it ran on the python engine")
        for n in sampled.notes)
    rk = labc.simulate(sc, engine="compiled", method="RK45")
    assert rk.metadata["simulator"]["engine"] == "python"
    with pytest.raises(labc.ScenarioError, match="engine: 'fast'; use 'auto', 'python' or 'compiled'"):
        labc.simulate(sc, engine="fast")


def test_a_function_without_a_kernel_is_not_compilable():
    import sympy

    from labc.compiled.programs import Program, emit_sympy
    from labc.references.expression import T

    with pytest.raises(NotCompilable, match="besselj"):
        emit_sympy(Program(), sympy.besselj(0, T))
