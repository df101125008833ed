"""Machines in scenarios and on the engines: the PPR arm and the hovercraft simulated in their own
coordinates against the chained form, the left_region status against a closed-form exit time,
and the scenario keys of physical units (docs/machines.md)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import labc
from labc.controllers import Controller, Evaluation
from labc.errors import ScenarioError
from labc.plants import Hovercraft, PPRManipulator
from labc.references import References
from labc.simulate import (BatchOptions, ClosedLoop, ContinuousOptions, SampledOptions, run_batch, run_continuous,
                           run_sampled)

GAINS = {"k10": 1.0, "k11": 2.0, "k20": 1.0, "k21": 2.0, "k30": 1.0, "k31": 2.0}
PPR = {"kind": "ppr", "m1": 1.2, "m2": 0.8, "m3": 0.5, "I3": 0.012, "l": 0.22}
CHAINED = ("xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot")
TIGHT = {"rtol": 1e-11, "atol": 1e-13, "output_step": 0.05}


def _lam(table):
    return PPRManipulator(**{k: v for k, v in table.items() if k != "kind"}).lam


def _tracking(plant=PPR, **extra):
    lam = _lam(PPR)  # the path of the default arm (tests of other plants give theirs)
    data = {"name": "ppr-path", "task": "tracking", "controller": "labc", "duration": 12.0, "plant": dict(plant),
            "initial": {"q": [-0.05, 0.02, 0.0], "q_dot": [0.0, 0.01, 0.0]}, "gains": GAINS,
            "reference": {"p_x": f"{lam!r} + 0.02*t**2", "p_y": "0.1*sin(0.5*t)"}, "simulation": dict(TIGHT)}
    data.update(extra)
    return labc.scenario_from_dict(data)


def _chained_twin(sc):
    """The same task on the chained form itself: initial state and references mapped by hand."""
    lam = sc.build_plant().lam
    ref = dict(sc.reference)
    data = sc.to_dict()
    data["plant"] = {"kind": "chained"}
    data["initial"] = {"xi": list(sc.xi0), "xi_dot": list(sc.xi_dot0)}
    if "p_x" in ref:
        data["reference"] = {"xi1": f"({ref['p_x']}) - {lam!r}", "xi3": ref["p_y"]}
    return labc.scenario_from_dict(data)


def _chained(res):
    return np.column_stack([res[n] for n in CHAINED])


@pytest.mark.parametrize("plant", [PPR, {"kind": "hovercraft", "m": 3.0, "J": 0.2},
                                   {"kind": "hovercraft", "m": 3.0, "J": 0.2, "d": 0.4}],
                         ids=["ppr", "hovercraft-torque", "hovercraft-lateral"])
def test_machine_in_its_own_coordinates_agrees_with_the_chained_form(plant):
    """Integrating the machine's Lagrangian dynamics and the chained form give one motion:
    the maps of state and input are right (and invertible) to integration accuracy."""
    if plant["kind"] == "hovercraft":
        lam = Hovercraft(**{k: v for k, v in plant.items() if k != "kind"}).lam
        sc = _tracking(plant, reference={"p_x": f"{lam!r} + 0.02*t**2", "p_y": "0.1*sin(0.5*t)"})
    else:
        sc = _tracking(plant)
    machine = labc.simulate(sc, engine="python")
    twin = labc.simulate(_chained_twin(sc), engine="python")
    assert machine.status == twin.status == "completed"
    scale = np.max(np.abs(_chained(twin)))
    np.testing.assert_allclose(_chained(machine), _chained(twin), rtol=0, atol=1e-8 * scale)
    for name in ("u1", "u2", "e1", "e2", "e3", "D", "N"):
        np.testing.assert_allclose(machine[name], twin[name], rtol=0, atol=1e-7 * max(1.0, np.max(np.abs(twin[name]))))
    # the physical columns are there, in the machine's own units, and P is where the map says
    p = sc.build_plant()
    for name in (*p.state_names, *p.input_names):
        assert name in machine.columns
    states = np.column_stack([machine[n] for n in p.state_names])
    np.testing.assert_allclose(p.point(states)[:, 0] - p.lam, machine["xi1"], atol=1e-12)


class ConstantInputs(Controller):
    """u1 = 0 and u2 = a: xi2 = xi2(0) + a t^2 / 2 exactly, so theta = atan(xi2) reaches theta_max at a known time."""

    name = "constant-test"
    reference_orders: dict = {}

    def __init__(self, a: float) -> None:
        self.a = a

    def evaluate(self, t, x, refs, memory=None):
        x = np.asarray(x, dtype=float)
        u = np.zeros(x.shape[:-1] + (2,))
        u[..., 1] = self.a
        return Evaluation(u=u, signals={})


def _exit_time(a, theta_max):
    return float(np.sqrt(2.0 * np.tan(theta_max) / a))


@pytest.mark.parametrize("machine", [PPRManipulator(theta_max=1.2), Hovercraft(m=2.0, J=0.3, d=0.5, theta_max=1.2)],
                         ids=["ppr", "hovercraft"])
def test_left_region_stops_every_engine_at_the_closed_form_time(machine):
    a = 0.8
    loop = ClosedLoop(machine, ConstantInputs(a), References.zero(), task="positioning")
    x0 = np.zeros(6)
    t_star = _exit_time(a, 1.2)
    cont = run_continuous(loop, x0, (0.0, 5.0), ContinuousOptions(rtol=1e-12, atol=1e-14))
    assert cont.status == "left_region"
    assert cont.stop.time == pytest.approx(t_star, abs=1e-8)
    assert cont.stop.quantity == "theta" and cont.stop.value == pytest.approx(1.2, abs=1e-9)
    assert f"t = {t_star:.4f} s" in cont.stop.message and "+1.2000 rad" in cont.stop.message
    assert cont.signals["t"][-1] == pytest.approx(t_star, abs=1e-8)  # the rows end at the border
    assert np.all(np.abs(cont.signals["theta"]) <= 1.2 + 1e-9)
    # sampled: the forces are held between samples (so the closed form does not apply); the border is
    # located inside the hold interval that crossed it, where an event of SciPy's integrator finds it
    samp = run_sampled(loop, x0, (0.0, 5.0), SampledOptions(sample_time=0.05))
    assert samp.status == "left_region"
    last = {name: samp.signals[name][-1] for name in samp.signals}
    xk = np.array([last[n] for n in machine.state_names])
    held = np.array([last[n] for n in machine.input_names])

    def border(t, y):
        return 1.2 - abs(y[2])
    border.terminal = True
    ev = solve_ivp(lambda t, y: machine.rhs(t, y, held), (last["t"], last["t"] + 0.05), xk, rtol=1e-12, atol=1e-14,
                   events=border)
    assert len(ev.t_events[0]) == 1
    assert samp.stop.time == pytest.approx(ev.t_events[0][0], abs=1e-8)
    assert last["t"] < samp.stop.time <= last["t"] + 0.05
    # batch: two members that leave at their own closed-form times (the second starts at theta = pi/4)
    start = np.array([x0, machine.from_chained(np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]))])
    batch = run_batch(loop, start, (0.0, 3.0), BatchOptions(step=1e-3))
    assert list(batch.status) == ["left_region", "left_region"]
    expected = [t_star, float(np.sqrt(2.0 * (np.tan(1.2) - 1.0) / a))]
    np.testing.assert_allclose(batch.stop_time, expected, atol=1e-5)
    assert list(batch.quantity) == ["theta", "theta"]


def test_left_region_exit_code_and_the_singularity_behind_it(tmp_path):
    """LABC positioning of the arm from the paper's initial state: the pole of xi2_ez drives theta to its limit,
    and the run says so (status, exit code 5, the predicted zero of D just after)."""
    from click.testing import CliRunner

    from labc.cli import cli

    path = tmp_path / "ppr.toml"
    plant = "\n".join(f"{k} = {v!r}" if k != "kind" else f'kind = "{v}"' for k, v in PPR.items())
    path.write_text(f"""name = "ppr-paper"
task = "positioning"
controller = "labc"
duration = 20.0
[plant]
{plant}
[initial]
xi = [1.0, 0.0, 1e-3]
[gains]
k10 = 0.15
k11 = 0.15
k20 = 0.45
k21 = 0.45
k30 = 0.95
k31 = 0.95
[simulation]
rtol = 1e-10
atol = 1e-12
""")
    out = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "out"), "--no-figures"])
    assert out.exit_code == 5, out.output
    assert "left_region: the passive angle theta reached" in out.output
    assert "D has a predicted zero at t = " in out.output and "controller's singularity" in out.output
    stop = json.loads((tmp_path / "out" / "result.json").read_text())["diagnosis"]["stop"]
    assert stop["status"] == "left_region" and abs(abs(stop["value"]) - 1.5) < 1e-9
    twin = labc.simulate(_chained_twin(labc.load_scenario(path)))
    assert twin.status == "singular"  # the chained form alone meets the zero itself, just after
    assert stop["time"] < twin.stop.time == pytest.approx(stop["next_zero"], abs=1e-6)


def test_physical_initial_state_and_path_round_trip():
    sc = _tracking()
    p = sc.build_plant()
    x0 = np.array([-0.05, 0.02, 0.0, 0.0, 0.01, 0.0])
    np.testing.assert_allclose(sc.initial_state, p.to_chained(x0), atol=1e-15)
    data = sc.to_dict()
    assert data["initial"] == {"q": [-0.05, 0.02, 0.0], "q_dot": [0.0, 0.01, 0.0]}
    assert set(data["reference"]) == {"p_x", "p_y"}
    again = labc.scenario_from_dict(data)
    assert again.initial_state == sc.initial_state
    xi1, _, xi3 = again.references()
    t = np.linspace(0, 12, 7)
    np.testing.assert_allclose(xi1(t), p.lam + 0.02 * t**2 - p.lam, atol=1e-14)
    np.testing.assert_allclose(xi3(t), 0.1 * np.sin(0.5 * t), atol=1e-15)


@pytest.mark.parametrize("change, key", [
    ({"plant": {"kind": "chained"}}, "initial.q"),
    ({"initial": {"q": [0.0, 0.0, 0.0], "xi": [1.0, 0.0, 0.0]}}, "initial"),
    ({"initial": {"q": [0.0, 0.0]}}, "initial.q"),
    ({"initial": {"q": [0.0, 0.0, 1.55]}}, "initial.q"),
    ({"initial": {"xi": [0.0, 20.0, 0.0]}}, "initial.xi"),
    ({"plant": {**PPR, "m3": 0.0}}, "plant.m3"),
    ({"plant": {**PPR, "theta_max": 2.0}}, "plant.theta_max"),
    ({"reference": {"p_x": "t**2", "xi3": "t"}}, "reference.xi3"),
    ({"reference": {"p_x": "t**2"}}, "reference.p_y"),
    ({"reference": {"p_x": "0.01*t**2", "p_y": "t**2"}}, "reference.p_x"),  # tan theta_ref = 100
    ({"reference": {"p_x": "t", "p_y": "0.0"}}, "reference.p_x"),  # p_x'' = 0: no heading defined
])
def test_bad_machine_input_is_one_line_naming_the_key(change, key):
    with pytest.raises(ScenarioError) as err:
        _tracking(**change)
    text = str(err.value)
    assert "\n" not in text and f": {key}: " in text, text


def test_point_path_needs_a_machine():
    data = {"name": "x", "task": "tracking", "controller": "labc", "duration": 5.0, "initial": {"xi": [0, 0, 0]},
            "gains": GAINS, "reference": {"p_x": "t**2", "p_y": "t"}}
    with pytest.raises(ScenarioError, match="reference.p_x: plant 'chained' has no point P"):
        labc.scenario_from_dict(data)
