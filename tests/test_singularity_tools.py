"""Prediction of the singularity, gain design, planned / damped / limited variants, batch runs, study."""

from __future__ import annotations

import json

import numpy as np
import pytest
import sympy
from scipy.integrate import solve_ivp

import labc
from labc.analysis.design import (
    frequency_from_gains,
    gains_from_frequency,
    gains_from_poles,
    poles_from_gains,
    search_crossing_free_gains,
)
from labc.analysis.prediction import predict
from labc.cli import main
from labc.references import T as TIME
from labc.references.planner import plan_rest_to_rest
from labc.controllers import LabcController, LawOptions
from labc.plants import ChainedForm
from labc.references import References
from labc.simulate import BatchOptions, ClosedLoop, run_batch

PAPER_POSITIONING_GAINS = {"k10": 0.15, "k11": 0.15, "k20": 0.45, "k21": 0.45, "k30": 0.95, "k31": 0.95}


def positioning(xi, xi_dot=(0.0, 0.0, 0.0), duration=30.0, gains=None, **tables):
    data = {"name": "p", "controller": "positioning", "duration": duration,
            "initial": {"xi": list(xi), "xi_dot": list(xi_dot)}, "gains": gains or PAPER_POSITIONING_GAINS,
            "simulation": {"rtol": 1e-10, "atol": 1e-12, "output_step": 0.05}}
    data.update(tables)
    return labc.scenario_from_dict(data)


# --- prediction ---------------------------------------------------------------------------

@pytest.mark.parametrize("xi, xi_dot, gains", [
    ((1.0, 0.0, 1e-3), (0, 0, 0), PAPER_POSITIONING_GAINS),
    ((-0.7, 0.2, 0.5), (0.1, 0.0, -0.2), PAPER_POSITIONING_GAINS),
    ((2.0, -0.5, -1.0), (0.0, 0.3, 0.1), {"k10": 1.0, "k11": 2.5, "k20": 2.0, "k21": 3.0, "k30": 4.0, "k31": 4.0}),
])
def test_predicted_crossing_matches_the_simulator(xi, xi_dot, gains):
    sc = positioning(xi, xi_dot, gains=gains)
    pred = predict(sc)
    res = labc.simulate(sc)
    assert res.status == "singular"
    first = pred.first_singular
    assert first is not None
    assert abs(first.time - res.singularity.time) < 1e-6
    assert first.N == pytest.approx(res.singularity.N, rel=1e-3)  # the run stops just before D = 0
    assert pred.d_zero_crossings == sorted(pred.d_zero_crossings)


def test_prediction_of_a_regular_tracking_scenario_is_empty(capsys):
    assert main(["analyze", "paper-tracking", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["d_zero_crossings"] == []
    assert payload["min_abs_D"] == pytest.approx(1e-4)
    assert payload["ordering_holds"] is True


def test_analyze_json_lists_every_crossing_of_the_paper_positioning_test(capsys):
    assert main(["analyze", "paper-positioning", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    times = payload["d_zero_crossings"]
    # D = -e1'' with e1 = -xi1 a damped oscillation: its zeros are half a damped period apart.
    wd = np.sqrt(0.15 - 0.075**2)
    np.testing.assert_allclose(np.diff(times), np.pi / wd, rtol=1e-9)
    assert len(times) == int((150.0 - times[0]) // (np.pi / wd)) + 1
    assert payload["rest_to_rest"] is True and payload["singular"] is True


def test_analyze_human_output_names_the_verdict(capsys):
    assert main(["analyze", "paper-positioning"]) == 0
    out = capsys.readouterr().out
    assert "SINGULAR at t = 3.6211 s" in out and "holds" in out


# --- gain design -------------------------------------------------------------------------

def test_design_round_trips():
    for p1, p2 in [(-1.0, -2.0), (-0.5 + 0.8j, -0.5 - 0.8j), (-3.0, -3.0)]:
        k0, k1 = gains_from_poles(p1, p2)
        np.testing.assert_allclose(np.poly([p1, p2]).real, [1.0, k1, k0], rtol=1e-14)
        back = sorted(poles_from_gains(k0, k1), key=lambda z: (z.real, z.imag))
        np.testing.assert_allclose(back, sorted([p1, p2], key=lambda z: (complex(z).real, complex(z).imag)),
                                   atol=1e-7)
    k0, k1 = gains_from_frequency(2.0, 0.3)
    assert (k0, k1) == pytest.approx((4.0, 1.2))
    assert frequency_from_gains(k0, k1) == pytest.approx((2.0, 0.3))
    with pytest.raises(ValueError, match="negative real part"):
        gains_from_poles(1.0, -2.0)
    with pytest.raises(ValueError, match="conjugate"):
        gains_from_poles(-1 + 1j, -1 + 2j)


def test_no_crossing_free_gains_for_rest_to_rest_positioning(capsys):
    found = search_crossing_free_gains(labc.load_scenario("paper-positioning"))
    assert not found.found and "rest-to-rest" in found.reason
    assert main(["design", "--search", "paper-positioning"]) == 1
    assert "none found" in capsys.readouterr().out


def test_found_gains_remove_the_singularity():
    # The README's example with xi1_ref = 0.5 t^2 and xi1(0) = 1.1 is singular at t = 0.047 s.
    data = {"name": "ex", "controller": "tracking", "duration": 20.0,
            "initial": {"xi": [1.1, 0.0, 0.05]},
            "gains": {"k10": 1.0, "k11": 2.0, "k20": 4.0, "k21": 4.0, "k30": 9.0, "k31": 6.0},
            "reference": {"xi1": "0.5*t**2", "xi3": "0.1*t**2 + 0.2*sin(t)"}}
    sc = labc.scenario_from_dict(data)
    assert labc.simulate(sc).status == "singular"
    found = search_crossing_free_gains(sc)
    assert found.found and found.gains != sc.gains
    fixed = labc.scenario_from_dict({**data, "gains": found.gains.as_dict()})
    assert predict(fixed).d_zero_crossings == []
    res = labc.simulate(fixed)
    assert res.status == "completed" and res.summary["final_abs_e1"] < 1e-3
    # gains that already qualify are kept
    assert search_crossing_free_gains(fixed).gains == fixed.gains


# --- planner -----------------------------------------------------------------------------

STATES = [
    ((1.0, 0.0, 1e-3), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, 1.0), (0.0, 0.0, 0.0)),
    ((-2.0, 0.5, 3.0), (0.0, 0.0, 0.0)),
    ((0.5, -0.3, -0.8), (0.2, 0.1, -0.3)),
    ((0.0, 0.0, 0.0), (0.4, -0.2, 0.1)),
]


@pytest.mark.parametrize("xi, xi_dot", STATES)
def test_plan_meets_its_boundary_conditions_and_is_a_plant_trajectory(xi, xi_dot):
    T = 20.0
    plan = plan_rest_to_rest(xi, xi_dot, T)
    for ref, x0, v0, smooth in ((plan.xi1, xi[0], xi_dot[0], 4), (plan.xi2, xi[1], xi_dot[1], 2),
                                (plan.xi3, xi[2], xi_dot[2], 4)):
        # Independent check through SymPy: the polynomial piece, differentiated symbolically.
        poly = ref.to_sympy().args[0][0]
        derivs = [sympy.lambdify(TIME, sympy.diff(poly, TIME, k)) for k in range(smooth + 1)]
        assert derivs[0](0.0) == pytest.approx(x0, abs=1e-12)
        assert derivs[1](0.0) == pytest.approx(v0, abs=1e-12)
        scale = max(1.0, max(abs(float(np.asarray(ref.derivatives(s)).max())) for s in (0.0, T / 2)))
        for k in range(smooth + 1):
            assert abs(derivs[k](T)) < 1e-9 * scale
        np.testing.assert_array_equal(ref.derivatives(np.array([T, T + 3.0])), 0.0)
    # Feed the plan's own inputs to the plant with a second integrator: it must follow the plan.
    def rhs(t, y):
        u1 = plan.xi1.derivatives(t, 2)[2]
        u2 = plan.xi2.derivatives(t, 2)[2]
        return [y[3], y[4], y[5], u1, u2, y[1] * u1]

    sol = solve_ivp(rhs, (0.0, T + 2.0), [*xi, *xi_dot], method="DOP853", rtol=1e-12, atol=1e-14,
                    t_eval=np.linspace(0, T + 2.0, 221))
    for i, ref in enumerate((plan.xi1, plan.xi2, plan.xi3)):
        np.testing.assert_allclose(sol.y[i], ref(sol.t), atol=1e-8)
    assert np.abs(sol.y[:, -1]).max() < 1e-8


@pytest.mark.parametrize("xi, xi_dot", STATES)
def test_planned_positioning_reaches_the_origin_with_bounded_controls(xi, xi_dot):
    T = 20.0
    sc = positioning(xi, xi_dot, duration=T + 5.0, plan={"horizon": T})
    assert sc.law.sacrificed == "planned"
    res = labc.simulate(sc)
    assert res.status == "completed"
    s = res.signals
    assert max(abs(s[k][-1]) for k in ("xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot")) < 1e-4
    assert np.all(np.isfinite(s["u1"])) and np.all(np.isfinite(s["u2"]))
    assert np.abs(s["u1"]).max() < 5.0 and np.abs(s["u2"]).max() < 5.0
    # The zeros of D on the way are removable: xi2_ez stays on xi2_ref.
    assert np.abs(s["xi2_ez"] - s["xi2_ref"]).max() < 1e-6


def test_plan_table_rules():
    with pytest.raises(labc.ScenarioError, match=r"plan: only used with task = 'positioning'"):
        labc.scenario_from_dict({"controller": "tracking", "duration": 5.0, "initial": {"xi": [0, 0, 0]},
                                 "gains": PAPER_POSITIONING_GAINS, "reference": {"xi1": "t", "xi3": "0"},
                                 "plan": {"horizon": 3.0}})
    with pytest.raises(labc.ScenarioError, match=r"plan\.horizon: 40\.0 is beyond duration"):
        positioning((1, 0, 0), duration=30.0, plan={"horizon": 40.0})
    with pytest.raises(labc.ScenarioError, match=r"law\.epsilon: the paper's ratio N/D has no epsilon"):
        positioning((1, 0, 0), law={"epsilon": 0.1})
    with pytest.raises(labc.ScenarioError, match=r"law\.sacrificed: 'planned' needs an admissible xi2 reference"):
        positioning((1, 0, 0), law={"sacrificed": "planned", "epsilon": 0.1})
    with pytest.raises(labc.ScenarioError, match=r"law\.epsilon: missing for sacrificed = 'damped'"):
        positioning((1, 0, 0), law={"sacrificed": "damped"})


# --- damped sacrificed variable and input limits -------------------------------------------

def test_damped_variable_is_bounded_and_its_e3_equation_holds():
    eps = 0.01
    sc = positioning((1.0, 0.0, 1e-3), duration=20.0, law={"sacrificed": "damped", "epsilon": eps})
    sc = sc.with_simulation(output_step=0.001)
    res = labc.simulate(sc)
    assert res.status == "completed"
    s = res.signals
    assert np.all(np.abs(s["xi2_ez"]) <= np.abs(s["N"]) / (2 * eps) * (1 + 1e-12))
    # e3'' + k31 e3' + k30 e3 = e2 u1 + M eps^2 / (D^2 + eps^2), with e2 = xi2_ez - xi2 and M = N.
    e3 = s["e3"]
    e3dd = -s["xi2"] * s["u1"]  # e3 = -xi3, xi3'' = xi2 u1
    lhs = e3dd + 0.95 * (-s["xi3_dot"]) + 0.95 * e3
    rhs = (s["xi2_ez"] - s["xi2"]) * s["u1"] + s["N"] * eps**2 / (s["D"] ** 2 + eps**2)
    np.testing.assert_allclose(lhs, rhs, atol=1e-12 * max(1.0, np.abs(lhs).max()))
    # and the paper's law on the same scenario is singular: the damping is what makes it finite
    assert labc.simulate(positioning((1.0, 0.0, 1e-3), duration=20.0)).status == "singular"


def test_input_limits_are_respected():
    sc = positioning((1.0, 0.0, 1e-3), duration=30.0, plan={"horizon": 20.0}, limits={"u1": 0.05, "u2": 0.01})
    res = labc.simulate(sc)
    assert np.abs(res["u1"]).max() <= 0.05 + 1e-15
    assert np.abs(res["u2"]).max() <= 0.01 + 1e-15
    assert np.abs(res["u1"]).max() == pytest.approx(0.05)  # the limit is active in this run


# --- batch simulation and the study ------------------------------------------------------

def test_batch_rk4_matches_the_adaptive_simulator():
    states = np.array([[*x, *v] for x, v in STATES[:4]])
    plan = plan_rest_to_rest(states[:, :3], states[:, 3:], 20.0)
    refs = References(xi1=plan.xi1, xi2=plan.xi2, xi3=plan.xi3, admissible=True, starts_on_state=True)
    controller = LabcController(labc.Gains(**PAPER_POSITIONING_GAINS), LawOptions("planned", plan.epsilon))
    loop = ClosedLoop(ChainedForm(), controller, refs, task="positioning")
    batch = run_batch(loop, states, (0.0, 25.0), BatchOptions(step=0.01))
    assert batch.converged.all()
    for i, (x, v) in enumerate(STATES[:4]):
        single = labc.simulate(positioning(x, v, duration=25.0, plan={"horizon": 20.0}))
        end = np.array([single[k][-1] for k in ("xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot")])
        np.testing.assert_allclose(batch.final_state[i], end, atol=1e-8)


def test_batch_stops_singular_members_like_the_continuous_simulator():
    states = np.array([[1.0, 0.0, 1e-3, 0, 0, 0], [-0.5, 0.1, 0.2, 0, 0, 0]])
    loop = ClosedLoop(ChainedForm(), LabcController(labc.Gains(**PAPER_POSITIONING_GAINS)), References.zero(),
                      task="positioning")
    batch = run_batch(loop, states, (0.0, 10.0), BatchOptions(step=0.005))
    for i, row in enumerate(states):
        single = labc.simulate(positioning(row[:3], row[3:], duration=10.0))
        assert batch.status[i] == single.status == "singular"
        # both stop at the zero of D the shared crossing analysis locates
        assert abs(batch.stop_time[i] - single.singularity.time) < 1e-9
    assert not batch.converged.any()


def test_study_end_to_end(tmp_path, write_toml, capsys):
    path = write_toml("""
name = "mini-study"
controller = "positioning"
duration = 25.0
[initial]
xi = [1.0, 0.0, 0.001]
[gains]
k10 = 0.15
k11 = 0.15
k20 = 0.45
k21 = 0.45
k30 = 0.95
k31 = 0.95
[study]
xi_low = [-1.0, -0.5, -1.0]
xi_high = [1.0, 0.5, 1.0]
variants = ["paper", "damped", "planned"]
damped_epsilon = 0.001
plan_horizon = 20.0
step = 0.02
""")
    assert main(["study", str(path), "--samples", "12", "--seed", "3", "--out", str(tmp_path / "st")]) == 0
    out = capsys.readouterr().out
    assert "| planned | 100.0 % |" in out and "| paper | 0.0 % | 100.0 % |" in out
    payload = json.loads((tmp_path / "st" / "study.json").read_text())
    assert payload["samples"] == 12 and payload["seed"] == 3
    rows = (tmp_path / "st" / "runs.csv").read_text().splitlines()
    assert rows[0].startswith("# status as exit code: 0 completed, 1 failed, 3 singular, 4 diverged, 5 left_region, "
                              "130") and len(rows) == 14
    for name in ("hist_peak_u2", "hist_settling_time", "hist_stop_time"):
        assert (tmp_path / "st" / "figures" / f"{name}.png").exists()
    # same seed, same sample
    assert main(["study", str(path), "--samples", "12", "--seed", "3", "--out", str(tmp_path / "st2")]) == 0
    assert (tmp_path / "st2" / "runs.csv").read_text() == (tmp_path / "st" / "runs.csv").read_text()


def test_study_needs_its_table(capsys):
    assert main(["study", "paper-positioning", "--samples", "3"]) == 2
    assert "study: missing" in capsys.readouterr().err
