"""A study's verdicts are those of single runs of the same states: one code path for both."""

from __future__ import annotations


import pytest

import labc
from labc.analysis.study import run_study

TRACKING = {
    "name": "example", "task": "tracking", "controller": "labc", "duration": 12.0,
    "initial": {"xi": [1.1, 0.0, 0.05]},
    "gains": {"k10": 1.0, "k11": 2.0, "k20": 4.0, "k21": 4.0, "k30": 9.0, "k31": 6.0},
    "simulation": {"rtol": 1e-10, "atol": 1e-12, "output_step": 0.01},
    "study": {"xi_low": [1.0, -0.1, 0.0], "xi_high": [1.2, 0.1, 0.1], "variants": ["paper", "damped"],
              "step": 0.005},
}


def _single(scenario, state, **changes):
    data = scenario.to_dict()
    data["initial"] = {"xi": list(state[:3]), "xi_dot": list(state[3:])}
    data.pop("study", None)
    data.update(changes)
    return labc.simulate(labc.scenario_from_dict(data))


@pytest.mark.parametrize("reference", [
    {"xi1": "0.5*t**2 + 1", "xi3": "0.1*t**2 + 0.2*sin(t)"},   # xi2_ref = xi3''/xi1'' derived
    {"xi1": "0.5*t**2 + 1", "xi2": "0.2 + 0.1*sin(t)"},        # xi3_ref built admissible
])
def test_tracking_study_verdicts_equal_single_runs(reference):
    sc = labc.scenario_from_dict({**TRACKING, "reference": reference})
    study = run_study(sc, samples=6, seed=1)
    paper = study.records["paper"]
    for i, state in enumerate(study.states):
        single = _single(sc, state)
        assert paper.status[i] == single.status.value
        assert bool(paper.converged[i]) == bool(single.summary["converged"])
        assert paper.summary["settling_time"][i] == pytest.approx(single.summary["settling_time"], abs=0.011)
        assert paper.summary["peak_abs_u2"][i] == pytest.approx(single.summary["peak_abs_u2"], rel=1e-2)
    # the example converges: the study says so (it once reported 0 % here, measuring e2 against 0)
    assert study.table()[0]["converged"] == 1.0


def test_positioning_study_verdicts_equal_single_runs():
    sc = labc.scenario_from_dict({
        "name": "pos", "task": "positioning", "controller": "labc", "duration": 25.0,
        "initial": {"xi": [1.0, 0.0, 1e-3]},
        "gains": {"k10": 0.15, "k11": 0.15, "k20": 0.45, "k21": 0.45, "k30": 0.95, "k31": 0.95},
        "simulation": {"rtol": 1e-10, "atol": 1e-12, "output_step": 0.05},
        "study": {"xi_low": [-1.0, -0.5, -1.0], "xi_high": [1.0, 0.5, 1.0], "variants": ["paper", "planned"],
                  "plan_horizon": 20.0, "step": 0.01}})
    study = run_study(sc, samples=5, seed=4)
    for i, state in enumerate(study.states):
        single = _single(sc, state)
        assert study.records["paper"].status[i] == single.status.value == "singular"
        assert study.records["paper"].stop_time[i] == pytest.approx(single.stop.time, abs=1e-9)
        planned = _single(sc, state, plan={"horizon": 20.0})
        assert study.records["planned"].status[i] == planned.status.value == "completed"
        assert bool(study.records["planned"].converged[i]) == bool(planned.summary["converged"]) is True
        assert study.records["planned"].summary["settling_time"][i] == pytest.approx(
            planned.summary["settling_time"], abs=0.051)
