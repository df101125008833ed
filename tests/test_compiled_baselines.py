"""The compiled engine runs the cascade, sigma and flatness baselines (continuous runs) as the python engine
does: the same statuses, rows, zeros and stops, states to 1e-8 relative (flatness: its own states u1, u1' too)."""

from __future__ import annotations

import pytest

import labc
from labc.compiled.programs import NotCompilable
from tests.test_compiled import STATES, RunAccuracy, _assert_same

FLATNESS_STATES = (*STATES, "u1_flat", "u1_flat_dot")


def _with(name: str, controller: str, **changes) -> labc.Scenario:
    sc = labc.load_scenario(name)
    return labc.scenario_from_dict({**sc.to_dict(), "controller": controller, **changes})


def _agree(sc: labc.Scenario, states=STATES):
    python, auto = labc.simulate(sc, engine="python"), labc.simulate(sc)
    assert python.metadata["simulator"]["engine"] == "python"
    assert auto.metadata["simulator"]["engine"] == "compiled", auto.notes
    assert auto.metadata["simulator"]["engine_fallback"] is None
    _assert_same(python, auto, accuracy=RunAccuracy(sc, python), states=states)
    assert python.columns == auto.columns
    assert python.notes == auto.notes
    return python, auto


@pytest.mark.parametrize("name", ["paper-tracking", "claims-pe-exciting", "claims-pe-vanishing"])
def test_cascade_runs_compiled(name):
    python, auto = _agree(_with(name, "cascade"))
    assert python.status == "completed"
    assert python.summary.keys() == auto.summary.keys()


def test_sigma_on_paper_positioning_runs_compiled():
    python, auto = _agree(_with("paper-positioning", "sigma"))
    assert python.status == "completed"


def test_sigma_stops_at_the_same_zero_of_xi1():
    sc = _with("paper-positioning", "sigma", initial={"xi": [1.0, 0.0, 0.01], "xi_dot": [-3.0, 0.0, 0.0]})
    python, auto = _agree(sc)
    assert python.status == "singular" and python.stop.quantity == "sigma_xi1"  # xi1 crosses zero, xi3 does not
    assert auto.stop.message == python.stop.message
    assert [c["verdict"] for c in auto.crossings] == ["singular"]


def test_sigma_passes_a_zero_of_xi1_where_xi3_vanishes_too():
    # xi3 = 0 all along: z = 0/0 where xi1 crosses zero; both engines judge that zero alike
    sc = _with("paper-positioning", "sigma", duration=5.0, initial={"xi": [1.0, 0.0, 0.0], "xi_dot": [-3.0, 0.0, 0.0]})
    python, auto = _agree(sc)
    assert python.status == "completed" and [c["verdict"] for c in auto.crossings] == ["removable"]


@pytest.mark.parametrize("name", ["claims-pe-exciting", "claims-pe-vanishing"])
def test_flatness_tracks_a_persistently_exciting_reference_compiled(name):
    python, auto = _agree(_with(name, "flatness"), FLATNESS_STATES)
    assert python.status == "completed"
    assert [c for c in auto.columns if c in FLATNESS_STATES] == list(FLATNESS_STATES)
    assert python.summary.keys() == auto.summary.keys()


@pytest.mark.parametrize(("name", "t_stop"), [("paper-positioning", 3.6211), ("claims-pe-crossing", None)])
def test_flatness_stops_at_the_same_predicted_zero_of_u1(name, t_stop):
    python, auto = _agree(_with(name, "flatness"), FLATNESS_STATES)
    assert python.status == "singular" and python.stop.quantity == "flat_D"
    if t_stop is not None:
        assert python.stop.time == pytest.approx(t_stop, abs=1e-4)
    assert auto.stop.message.split(";")[0] == python.stop.message.split(";")[0]  # where, D, N, and why
    assert [c["verdict"] for c in auto.crossings] == [c["verdict"] for c in python.crossings]
    assert "singular" in [c["verdict"] for c in auto.crossings]


def test_what_the_baseline_kernels_do_not_cover_runs_on_the_python_engine():
    from labc.compiled.engine import check_compilable
    from labc.simulate import closed_loop

    derived = labc.scenario_from_dict({"name": "x3", "task": "tracking", "duration": 5.0, "controller": "cascade",
                                       "initial": {"xi": [1.1, 0.0, 0.05]},
                                       "gains": {"k10": 1.0, "k11": 2.0, "k20": 4.0, "k21": 4.0, "k30": 9.0,
                                                 "k31": 6.0},
                                       "reference": {"xi1": "0.5*t**2 + 1", "xi3": "0.1*t**2 + 0.2*sin(t)"}})
    res = labc.simulate(derived)
    assert res.metadata["simulator"]["engine"] == "python"
    assert "references that give xi2" in res.metadata["simulator"]["engine_fallback"]
    limited = labc.simulate(_with("claims-pe-exciting", "cascade", duration=5.0, limits={"u1": 1.0}))
    assert limited.metadata["simulator"]["engine"] == "python"
    assert "wrapped in InputLimits" in limited.metadata["simulator"]["engine_fallback"]
    for controller in ("cascade", "sigma", "flatness"):  # the batch kernel runs them on the chained form only
        loop = closed_loop(_with("paper-positioning", controller))
        check_compilable(loop)
        check_compilable(loop, batch=True)
        machine = closed_loop(_with("ppr-park", controller))
        check_compilable(machine)
        with pytest.raises(NotCompilable, match="batch engine runs the chained form, not plant 'ppr'"):
            check_compilable(machine, batch=True)
    flat = labc.simulate(_with("paper-tracking", "flatness", duration=5.0))
    assert flat.metadata["simulator"]["engine"] == "compiled" and flat.metadata["simulator"]["engine_fallback"] is None
    limited = labc.simulate(_with("claims-pe-exciting", "flatness", duration=5.0, limits={"u2": 1.0}))
    assert limited.metadata["simulator"]["engine"] == "python"
    assert "controller 'flatness' wrapped in InputLimits has no compiled kernel" in \
        limited.metadata["simulator"]["engine_fallback"]
    sampled = labc.simulate(_with("claims-pe-exciting", "flatness", duration=5.0).with_simulation(sample_time=0.01))
    assert sampled.metadata["simulator"]["engine"] == "python"
    assert "controller 'flatness' has no compiled sampled kernel" in sampled.metadata["simulator"]["engine_fallback"]
