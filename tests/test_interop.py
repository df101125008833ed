"""labc.interop: labc's plants and controllers as python-control blocks, the error equations as StateSpace."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import labc
from labc.analysis.closed_form import error_solution
from labc.errors import LabcTypeError

control = pytest.importorskip("control")
from labc import interop  # noqa: E402

TIGHT = dict(rtol=1e-10, atol=1e-12)


def _scenario(name: str, **changes) -> labc.Scenario:
    return labc.scenario_from_dict({**labc.load_scenario(name).to_dict(), **changes})


def _io_response(scenario: labc.Scenario, t: np.ndarray):
    sim = scenario.simulation
    return control.input_output_response(interop.closed_loop(scenario), t, 0, interop.initial_state(scenario),
                                         solve_ivp_method=sim.method,
                                         solve_ivp_kwargs=dict(rtol=sim.rtol, atol=sim.atol))


@pytest.mark.parametrize("name, changes", [
    ("paper-tracking", {"duration": 20.0}),
    ("paper-tracking", {"duration": 20.0, "controller": "flatness"}),  # a dynamic controller: its states in the block
    ("ppr-path", {"duration": 6.0}),  # a machine: forces out of the controller block, the arm's states into it
])
def test_interconnected_loop_reproduces_labc_simulate(name, changes):
    sc = _scenario(name, **changes)
    res = labc.simulate(sc, engine="python")
    assert res.completed
    resp = _io_response(sc, res.t)
    system = interop.closed_loop(sc)
    # the same SciPy solver on the same right-hand side: the runs agree far inside the integrator's tolerance
    for i, label in enumerate(system.output_labels):
        np.testing.assert_allclose(resp.outputs[i], res[label], rtol=1e-7, atol=1e-9, err_msg=label)


def test_blocks_are_named_so_interconnect_connects_them():
    sc = _scenario("ppr-path")
    plant, controller = interop.blocks(sc)
    assert plant.state_labels == plant.output_labels == ["x", "y", "theta", "x_dot", "y_dot", "theta_dot"]
    assert plant.input_labels == ["F1", "F2"]
    assert controller.input_labels == plant.output_labels
    assert controller.output_labels[:2] == ["F1", "F2"] and {"xi2_ez", "D", "N"} <= set(controller.output_labels)
    flat = interop.blocks(_scenario("paper-tracking", controller="flatness"))[1]
    assert flat.state_labels == ["u1_flat", "u1_flat_dot"]
    x0 = interop.initial_state(_scenario("paper-tracking", controller="flatness"))
    assert x0[0].shape == (6,) and x0[1].shape == (2,)


def test_to_nlsys_of_a_controller_and_a_plant():
    sc = _scenario("paper-tracking", duration=10.0)
    plant = interop.to_nlsys(labc.ChainedForm())
    ctrl = interop.to_nlsys(sc.build_controller(), sc.references())
    loop = control.interconnect([plant, ctrl], inputs=[], outputs=plant.output_labels, check_unused=False)
    res = labc.simulate(sc, engine="python")
    resp = control.input_output_response(loop, res.t, 0, [np.array(sc.initial_state), []],
                                         solve_ivp_method="DOP853", solve_ivp_kwargs=TIGHT)
    np.testing.assert_allclose(resp.outputs[1], res["xi2"], rtol=1e-7, atol=1e-9)
    with pytest.raises(LabcTypeError, match="references"):
        interop.to_nlsys(sc.build_controller())
    with pytest.raises(LabcTypeError, match="Plant or Controller"):
        interop.to_nlsys(sc)


def test_plant_block_alone_matches_the_closed_form_open_loop():
    x0 = np.array([1.0, -0.3, 0.2, 0.5, 0.4, -0.1])
    u1, u2 = 0.7, -0.25
    t = np.linspace(0.0, 3.0, 61)
    resp = control.input_output_response(interop.to_nlsys(labc.ChainedForm()), t, [u1 * np.ones_like(t),
                                         u2 * np.ones_like(t)], x0, solve_ivp_method="DOP853",
                                         solve_ivp_kwargs=TIGHT)
    xi1 = x0[0] + x0[3] * t + u1 * t**2 / 2
    xi2 = x0[1] + x0[4] * t + u2 * t**2 / 2
    # xi3'' = xi2(t) u1, integrated twice
    xi3 = x0[2] + x0[5] * t + u1 * (x0[1] * t**2 / 2 + x0[4] * t**3 / 6 + u2 * t**4 / 24)
    for got, want in zip(resp.outputs[:3], (xi1, xi2, xi3)):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-10)


def test_a_digital_controller_is_refused_in_one_line():
    sc = _scenario("paper-positioning-sampled")
    with pytest.raises(LabcTypeError, match="digital") as info:
        interop.blocks(sc, controller=labc.LabcController(sc.gains, derivatives="backward", sample_time=0.1))
    assert "\n" not in str(info.value)


def test_error_dynamics_poles_and_transfer_functions():
    sc = labc.load_scenario("paper-positioning")
    system = interop.error_dynamics(sc)
    assert system.state_labels == ["e1", "e1_dot", "e2", "e2_dot", "e3", "e3_dot"]
    assert system.output_labels == ["e1", "e2", "e3"] and system.input_labels == ["w1", "w2", "w3"]
    want = np.sort_complex(np.concatenate([sc.gains.poles(i) for i in (1, 2, 3)]).astype(complex))
    np.testing.assert_allclose(np.sort_complex(control.poles(system)), want, rtol=1e-12, atol=1e-12)
    for i in (1, 2, 3):
        tf = interop.error_transfer_function(sc.gains, i)
        k0, k1 = getattr(sc.gains, f"k{i}0"), getattr(sc.gains, f"k{i}1")
        np.testing.assert_allclose(np.ravel(tf.den[0][0]) / tf.den[0][0][0], [1.0, k1, k0], rtol=1e-12)
        assert control.dcgain(tf) == pytest.approx(1.0 / k0)
        loop = interop.error_loop(sc.gains, i)  # 1 + L = 0 at the gains' poles
        closed = control.feedback(loop, 1)
        np.testing.assert_allclose(np.sort_complex(control.poles(closed)),
                                   np.sort_complex(sc.gains.poles(i).astype(complex)), rtol=1e-10)
    with pytest.raises(ValueError, match="equation"):
        interop.error_dynamics(sc.gains, 4)
    with pytest.raises(LabcTypeError, match="k31"):
        interop.error_dynamics({"k10": 1.0})


def test_error_dynamics_free_response_is_labc_error_equation():
    # paper-positioning: e1 = -xi1 obeys (19) until the singular zero of D at t = 3.6211 s
    sc = _scenario("paper-positioning", duration=3.0)
    res = labc.simulate(sc, engine="python")
    e1_0, e1_dot0 = float(res["e1"][0]), -float(res["xi1_dot"][0])
    system = interop.error_dynamics(sc.gains, 1)
    resp = control.input_output_response(system, res.t, 0, [e1_0, e1_dot0], solve_ivp_method="DOP853",
                                         solve_ivp_kwargs=TIGHT)
    closed = error_solution(sc.gains.k10, sc.gains.k11, e1_0, e1_dot0, res.t)[0]
    np.testing.assert_allclose(resp.outputs, closed, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(res["e1"], closed, rtol=1e-7, atol=1e-9)


def test_import_labc_does_not_import_control_and_a_missing_control_says_what_to_install():
    code = ("import sys, labc, labc.interop\n"
            "assert 'control' not in sys.modules, 'labc imported python-control'\n"
            "sys.modules['control'] = None\n"  # as if it were not installed
            "try:\n    labc.interop.error_dynamics({})\n"
            "except labc.LabcError as exc:\n    print(exc)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "labc.interop needs python-control, which is not installed; run pip install 'labc[control]'"
