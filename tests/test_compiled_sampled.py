"""The compiled sampled engine gives the python sampled engine's results: the truth here is the python engine.

Where both engines compute the same floats (the references are constants or planned
polynomials, which compile bit for bit; the law, the backward differences, the exact hold
and a machine's RK4 sub-steps are the same scalar-core functions) every output signal is
compared bit for bit. Where the references are general expressions, whose compiled programs
agree with NumPy to rounding only, the signals are compared to 1e-12 of each signal's peak.
Statuses, stop times, messages, zeros (kinds, times, verdicts, every field) and summaries
are compared exactly in every case.
"""

from __future__ import annotations

import numpy as np
import pytest

import labc
from labc.compiled.programs import NotCompilable


def _variant(base, simulation=None, **changes) -> labc.Scenario:
    data = labc.load_scenario(base).to_dict() if isinstance(base, str) else dict(base)
    data = {**data, **changes}
    if simulation:
        data["simulation"] = {**data["simulation"], **simulation}
    return labc.scenario_from_dict(data)


def _pair(sc, **options):
    python = labc.simulate(sc, engine="python", **options)
    compiled = labc.simulate(sc, engine="compiled", **options)
    assert compiled.metadata["simulator"]["engine"] == "compiled", compiled.metadata["simulator"]["engine_fallback"]
    assert python.metadata["simulator"]["engine"] == "python"
    return python, compiled


def _assert_same_run(python, compiled, bitwise=True):
    """Same outcome, zeros and summary; every signal bit for bit (or to 1e-12 of its peak)."""
    assert compiled.status == python.status
    assert compiled.message == python.message
    assert (compiled.stop is None) == (python.stop is None)
    if python.stop is not None:
        assert compiled.stop.to_dict() == python.stop.to_dict()
    assert compiled.crossings == python.crossings  # kinds, times, verdicts, numerators, rounding levels
    assert compiled.notes == python.notes
    assert set(compiled.signals) == set(python.signals)
    for name, want in python.signals.items():
        got = compiled.signals[name]
        assert got.shape == want.shape, name
        if bitwise:
            np.testing.assert_array_equal(got, want, err_msg=name)
        else:
            scale = max(float(np.max(np.abs(want))), 1e-300)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale, err_msg=name)
    if bitwise:
        assert compiled.summary == python.summary
    sim_c = {k: v for k, v in compiled.metadata["simulator"].items() if k not in ("engine", "engine_requested",
                                                                                   "numba")}
    sim_p = {k: v for k, v in python.metadata["simulator"].items() if k not in ("engine", "engine_requested")}
    assert sim_c == sim_p


def test_paper_positioning_sampled_is_the_python_run_bit_for_bit():
    python, compiled = _pair(labc.load_scenario("paper-positioning-sampled"))
    assert python.status == "completed" and len(python.crossings) > 10  # on_singularity = "continue": every zero
    assert {z["verdict"] for z in python.crossings} == {"singular"}
    _assert_same_run(python, compiled)
    auto = labc.simulate(labc.load_scenario("paper-positioning-sampled"))
    assert auto.metadata["simulator"]["engine"] == "compiled" and auto.metadata["simulator"]["engine_fallback"] is None
    np.testing.assert_array_equal(auto["u2"], python["u2"])


@pytest.mark.parametrize("law,limits", [
    ({"sacrificed": "damped", "epsilon": 1e-3}, None),
    ({"sacrificed": "ratio"}, {"u1": 0.1, "u2": 5.0}),
    ({"sacrificed": "damped", "epsilon": 1e-2}, {"u2": 2.0}),
])
@pytest.mark.parametrize("derivatives", ["backward", "exact"])
def test_the_sacrificed_variable_rules_limits_and_derivatives(law, limits, derivatives):
    changes = {"law": law} if limits is None else {"law": law, "limits": limits}
    sc = _variant("paper-positioning-sampled", simulation={"derivatives": derivatives}, duration=60.0, **changes)
    _assert_same_run(*_pair(sc))


@pytest.mark.parametrize("derivatives", ["backward", "exact"])
def test_the_planned_rule_on_its_plan(derivatives):
    sc = _variant("paper-positioning-planned", simulation={"sample_time": 0.02, "derivatives": derivatives})
    python, compiled = _pair(sc)
    assert python.crossings  # the plan's zeros of D, judged removable or not as the python engine judges them
    _assert_same_run(python, compiled)


def test_a_sampled_tracking_run():
    # General reference expressions: the compiled programs agree with NumPy to rounding, not bit for bit.
    sc = _variant("paper-tracking", simulation={"sample_time": 0.01}, duration=20.0)
    python, compiled = _pair(sc)
    assert python.status == "completed"
    _assert_same_run(python, compiled, bitwise=False)


def test_a_run_that_stops_singular_at_a_zero_of_D():
    sc = _variant("paper-positioning-sampled", simulation={"on_singularity": "stop"})
    python, compiled = _pair(sc)
    assert python.status == "singular" and python.stop.time == pytest.approx(python.crossings[0]["time"])
    assert python.t[-1] < 10.0
    _assert_same_run(python, compiled)


def test_D_exactly_zero_at_a_sample_stops_there():
    # xi1 = xi1' = 0: D = k11 e1' + k10 e1 = 0 at t = 0, the law divides by zero at the first sample.
    sc = _variant("paper-positioning-sampled", initial={"xi": [0.0, 0.1, 1e-3], "xi_dot": [0.0, 0.0, 0.0]})
    python, compiled = _pair(sc)
    assert python.status == "singular" and python.stop.time == 0.0
    _assert_same_run(python, compiled)


def test_an_output_step_stride():
    python, compiled = _pair(labc.load_scenario("paper-positioning-sampled"), output_step=0.5)
    assert len(python.t) == 301
    _assert_same_run(python, compiled)


def test_a_divergence():
    sc = _variant("paper-positioning-sampled", simulation={"divergence_bound": 20.0})
    python, compiled = _pair(sc)
    assert python.status == "diverged" and python.stop.quantity == "u2"
    _assert_same_run(python, compiled)


def test_measurement_noise_on_the_chained_form_is_drawn_as_the_python_engine_draws_it():
    sc = _variant("paper-positioning-sampled", noise={"xi": [1e-4, 1e-4, 1e-5], "xi_dot": [1e-4, 0.0, 0.0],
                                                      "seed": 7}, duration=40.0)
    python, compiled = _pair(sc)
    assert python.status == "completed" and len(python.crossings) > 2
    _assert_same_run(python, compiled)
    other = labc.simulate(_variant(sc.to_dict(), noise={**sc.noise, "seed": 8}), engine="compiled")
    assert not np.array_equal(other["u2"], compiled["u2"])  # the seed reaches the kernel


@pytest.mark.parametrize("name,derivatives", [("ppr-park", "backward"), ("hovercraft-park", "exact"),
                                              ("ppr-path", "backward")])
def test_the_machines(name, derivatives):
    # ppr-park and hovercraft-park: planned references, bit for bit; ppr-path: a path of P (general
    # expressions), it leaves the map's region at the border located by the shared bisection.
    sc = _variant(name, simulation={"sample_time": 0.01, "derivatives": derivatives})
    python, compiled = _pair(sc)
    if name == "ppr-path":
        assert python.status == "left_region"
    _assert_same_run(python, compiled, bitwise=name != "ppr-path")


def test_a_machine_with_a_model_error_and_force_limits():
    base = labc.load_scenario("ppr-park")
    sc = _variant("ppr-park", simulation={"sample_time": 0.01, "derivatives": "backward"},
                  plant={**base.plant, "model_error": {"m3": 0.05, "l": -0.03}}, limits={"F1": 3.0})
    python, compiled = _pair(sc)
    assert python.metadata["plant_input_limits"] == {"F1": 3.0} and np.max(np.abs(python["F1"])) == 3.0
    _assert_same_run(python, compiled)


def test_progress_reports_and_an_interrupt_keep_the_samples_computed_so_far():
    sc = labc.load_scenario("paper-positioning-sampled")
    runs = {}
    for engine in ("python", "compiled"):
        seen: list[float] = []

        def progress(t: float) -> None:
            seen.append(t)
            if t >= 50.0:
                raise KeyboardInterrupt

        runs[engine] = (labc.simulate(sc, progress=progress, engine=engine), seen)
    (python, p_seen), (compiled, c_seen) = runs["python"], runs["compiled"]
    assert c_seen == p_seen and len(p_seen) > 30
    # Interrupted while reporting sample k: samples 0..k-1 are kept, by either engine.
    assert python.status == "interrupted" and python.t[-1] == pytest.approx(p_seen[-1] - 0.1)
    _assert_same_run(python, compiled)
    full: dict[str, list[float]] = {"python": [], "compiled": []}
    for engine, seen in full.items():
        labc.simulate(sc, progress=seen.append, engine=engine)
    assert full["compiled"] == full["python"] and len(full["python"]) == 101  # every 15th of the 1501 samples


def test_what_the_compiled_sampled_engine_cannot_run_falls_back_with_its_reason():
    from labc.compiled.sampled import check_sampled_compilable
    from labc.simulate import closed_loop
    from tests.test_interfaces import LinearStabiliser

    sc = labc.load_scenario("paper-positioning-sampled")
    auto = labc.simulate(sc, controller=LinearStabiliser())
    want = labc.simulate(sc, controller=LinearStabiliser(), engine="python")
    sim = auto.metadata["simulator"]
    assert sim["engine"] == "python" and sim["engine_requested"] == "auto"
    assert sim["engine_fallback"] == ("the compiled sampled engine cannot run this loop (controller 'linear-test' "
                                      "has no compiled sampled kernel (the LABC law has))")
    assert auto.notes == want.notes  # no note unless the compiled engine was asked for
    np.testing.assert_array_equal(auto["u1"], want["u1"])
    asked = labc.simulate(sc, controller=LinearStabiliser(), engine="compiled")
    assert asked.notes[-1] == f"{sim['engine_fallback']}: it ran on the python engine"
    # Noise measured in a machine's coordinates: its map back takes NumPy's arctan (not Numba's).
    noisy = _variant("ppr-park", simulation={"sample_time": 0.01}, noise={"q": [1e-4, 1e-4, 1e-4], "seed": 1})
    res = labc.simulate(noisy)
    assert res.metadata["simulator"]["engine"] == "python"
    assert "measurement noise in the coordinates of plant 'ppr' is not compiled" in \
        res.metadata["simulator"]["engine_fallback"]
    with pytest.raises(NotCompilable, match="controller 'sigma' has no compiled sampled kernel"):
        check_sampled_compilable(closed_loop(_variant("paper-positioning-sampled", controller="sigma")))
