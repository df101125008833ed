"""Any Controller on any Plant, on every engine: a user's controller and a second plant class,
written here against the documented interfaces only (docs/extending.md)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import labc
from labc.controllers import Controller, Evaluation, InputLimits, LabcController
from labc.errors import ScenarioError
from labc.plants import ChainedForm, Plant
from labc.references import References
from labc.simulate import BatchOptions, ClosedLoop, ContinuousOptions, SampledOptions, run_batch, run_continuous, run_sampled

GAINS = {"k10": 1.0, "k11": 2.0, "k20": 4.0, "k21": 4.0, "k30": 9.0, "k31": 6.0}


class LinearStabiliser(Controller):
    """u_i = -k xi_i - c xi_i' for xi1 and xi2 (a user's controller: it leaves xi3 alone)."""

    name = "linear-test"
    signal_names = ("v1",)
    reference_orders = {"xi1": 0}

    def __init__(self, k: float = 2.0, c: float = 3.0) -> None:
        self.k, self.c = k, c

    def evaluate(self, t, x, refs, memory=None):
        x = np.asarray(x, dtype=float)
        u1 = -self.k * (x[..., 0] - refs["xi1"][0]) - self.c * x[..., 3]
        u2 = -self.k * x[..., 1] - self.c * x[..., 4]
        return Evaluation(u=np.stack(np.broadcast_arrays(u1, u2), axis=-1), signals={"v1": u1})


class HeldOneSample(LinearStabiliser):
    """A digital controller: it applies the input it computed one sample earlier (its memory)."""

    name = "held-test"
    discrete = True

    def initial_memory(self, t0, x0):
        return np.zeros(2)

    def evaluate(self, t, x, refs, memory=None):
        now = super().evaluate(t, x, refs)
        previous = memory if memory is not None else np.zeros(2)
        return Evaluation(u=np.asarray(previous, dtype=float), signals=now.signals, memory=now.u)


class ReorderedChained(Plant):
    """The chained form with its states in another order: (xi1, xi1', xi2, xi2', xi3, xi3')."""

    kind = "chained-reordered-test"
    state_names = ("p1", "v1", "p2", "v2", "p3", "v3")
    input_names = ("a1", "a2")
    order = np.array([0, 3, 1, 4, 2, 5])  # plant index i holds chained index order[i]

    def rhs(self, t, x, u):
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        out = np.empty(np.broadcast_shapes(x.shape, u.shape[:-1] + (6,)))
        out[..., 0], out[..., 1] = x[..., 1], u[..., 0]
        out[..., 2], out[..., 3] = x[..., 3], u[..., 1]
        out[..., 4], out[..., 5] = x[..., 5], x[..., 2] * u[..., 0]
        return out

    def to_chained(self, x):
        x = np.asarray(x, dtype=float)
        xi = np.empty_like(x)
        xi[..., self.order] = x
        return xi

    def from_chained(self, xi):
        return np.asarray(xi, dtype=float)[..., self.order]

    def inputs_from_chained(self, x, v):
        return np.asarray(v, dtype=float)

    def inputs_to_chained(self, x, u):
        return np.asarray(u, dtype=float)


def _scenario(task="positioning", **extra):
    data = {"name": "iface", "task": task, "controller": "labc", "duration": 6.0,
            "initial": {"xi": [0.6, 0.1, 0.2], "xi_dot": [-0.3, 0.0, 0.1]}, "gains": GAINS,
            "simulation": {"rtol": 1e-11, "atol": 1e-13, "output_step": 0.05}}
    data.update(extra)
    return labc.scenario_from_dict(data)


def _chained_states(res):
    return np.column_stack([res[n] for n in ("xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot")])


def test_user_controller_runs_on_the_continuous_engine_against_an_independent_integration():
    sc = _scenario()
    res = labc.simulate(sc, controller=LinearStabiliser())
    assert res.status == "completed"
    assert res.columns[-3:] == ("e1", "e2", "e3") and "v1" in res.columns and "xi2_ez" not in res.columns

    def rhs(t, y):  # the same closed loop written out by hand
        u1 = -2.0 * y[0] - 3.0 * y[3]
        u2 = -2.0 * y[1] - 3.0 * y[4]
        return [y[3], y[4], y[5], u1, u2, y[1] * u1]

    ref = solve_ivp(rhs, (0, 6.0), list(sc.initial_state), method="DOP853", rtol=1e-12, atol=1e-14,
                    t_eval=res.t)
    np.testing.assert_allclose(_chained_states(res), ref.y.T, atol=1e-9)
    np.testing.assert_allclose(res["v1"], res["u1"], rtol=0, atol=0)


def test_user_controller_agrees_across_continuous_sampled_and_batch_engines():
    sc = _scenario()
    cont = labc.simulate(sc, controller=LinearStabiliser())
    final = _chained_states(cont)[-1]
    # batch: RK4 at 1e-3 s agrees with the adaptive engine to the integrators' accuracy
    loop = labc.closed_loop(sc, controller=LinearStabiliser())
    states = np.array([sc.initial_state, [0.1, -0.2, 0.3, 0.0, 0.1, 0.0]])
    batch = run_batch(loop, states, (0.0, 6.0), BatchOptions(step=1e-3))
    np.testing.assert_allclose(batch.final_state[0], final, atol=1e-9)
    assert list(batch.status) == ["completed", "completed"]
    # the summaries of the single run and of the batch member are the same numbers
    assert batch.summary["peak_abs_u1"][0] == pytest.approx(cont.summary["peak_abs_u1"], rel=1e-6)
    # sampled: first order in T0 towards the continuous result
    errors = []
    for T0 in (0.025, 0.0125, 0.00625):  # output_step = 0.05 s is a multiple of each
        samp = labc.simulate(sc, controller=LinearStabiliser(), sample_time=T0)
        assert samp.status == "completed"
        errors.append(np.max(np.abs(_chained_states(samp)[-1] - final)))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 1.7) & (ratios < 2.3)), errors


def test_a_digital_controller_keeps_its_own_memory_and_needs_the_sampled_engine():
    sc = _scenario()
    with pytest.raises(ScenarioError, match="sample_time"):
        labc.simulate(sc, controller=HeldOneSample())
    T0 = 0.01
    held = labc.simulate(sc, controller=HeldOneSample(), sample_time=T0, output_step=T0)
    plain = labc.simulate(sc, controller=LinearStabiliser(), sample_time=T0, output_step=T0)
    assert held.status == plain.status == "completed"
    # the input held over [t_k, t_k+1) is the one the plain controller computed at t_{k-1}
    np.testing.assert_allclose(held["u1"][0], 0.0)
    assert not np.allclose(held["u1"][1:], plain["u1"][1:])
    np.testing.assert_allclose(held["u1"][1:], held["v1"][:-1], rtol=0, atol=0)


def test_a_second_plant_class_runs_unchanged_through_every_engine():
    sc = _scenario("tracking", reference={"xi1": "0.5*t**2 + 1", "xi2": "0.3*sin(t)"})
    base = labc.simulate(sc)
    other = labc.simulate(sc, plant=ReorderedChained())
    assert base.status == other.status == "completed"
    # columns come from the plant: its own states and inputs, then the chained ones it maps to
    assert other.columns[1:7] == ReorderedChained.state_names
    assert {"xi1", "xi3_dot", "u1", "u2", "a1", "a2"} <= set(other.columns)
    np.testing.assert_allclose(_chained_states(other), _chained_states(base), atol=1e-9)
    np.testing.assert_allclose(other["a2"], base["u2"], atol=1e-8)
    # sampled: the reordered plant has no exact hold flow, so it sub-steps RK4 (close, not identical)
    s_base = labc.simulate(sc, sample_time=0.05)
    s_other = labc.simulate(sc, sample_time=0.05, plant=ReorderedChained())
    np.testing.assert_allclose(_chained_states(s_other), _chained_states(s_base), atol=1e-9)
    # batch
    loop = labc.closed_loop(sc, plant=ReorderedChained())
    x0 = ReorderedChained().from_chained(np.array([sc.initial_state]))
    batch = run_batch(loop, x0, (0.0, sc.duration), BatchOptions(step=2e-3))
    np.testing.assert_allclose(ReorderedChained().to_chained(batch.final_state[0]), _chained_states(base)[-1],
                               atol=1e-7)


def test_engines_take_dynamics_not_files():
    loop = ClosedLoop(ChainedForm(), LabcController(labc.Gains(**GAINS)), References.zero(), task="positioning")
    x0 = np.array([0.6, 0.1, 0.2, -0.9, 0.0, 0.1])  # D = (1.2 - 0.3 t) exp(-t): no zero before t = 4
    cont = run_continuous(loop, x0, (0.0, 2.0), ContinuousOptions(rtol=1e-11, atol=1e-13))
    samp = run_sampled(loop, x0, (0.0, 2.0), SampledOptions(sample_time=1e-3))
    assert cont.status == samp.status == "completed"
    assert abs(cont.signals["xi1"][-1] - samp.signals["xi1"][-1]) < 5e-3


def test_input_limits_wrap_any_controller():
    limited = InputLimits(LinearStabiliser(), {"u1": 0.1})
    res = labc.simulate(_scenario(), controller=limited)
    assert np.max(np.abs(res["u1"])) == pytest.approx(0.1)
    assert np.max(np.abs(res["u2"])) > 0.1  # u2 is free
    with pytest.raises(ValueError, match="no input named 'u3'"):
        InputLimits(LinearStabiliser(), {"u3": 1.0})
    # LABC takes its limits inside the law, so that the exact derivatives know about saturation
    lab = LabcController(labc.Gains(**GAINS)).with_input_limits({"u1": 0.1})
    assert isinstance(lab, LabcController) and lab.law.u1_max == 0.1


def test_registries_pick_implementations_by_scenario_name():
    assert isinstance(_scenario().build_controller(), LabcController)
    assert isinstance(_scenario().build_plant(), ChainedForm)
    assert "labc" in labc.CONTROLLERS and "chained" in labc.PLANTS
    labc.register_controller("linear-test", lambda scenario: LinearStabiliser())
    try:
        sc = labc.scenario_from_dict({"name": "r", "task": "positioning", "controller": "linear-test",
                                      "duration": 1.0, "initial": {"xi": [0.5, 0.0, 0.0]}})
        res = labc.simulate(sc)
        assert res.status == "completed" and res.metadata["controller"] == "linear-test"
    finally:
        del labc.CONTROLLERS["linear-test"]
    with pytest.raises(ScenarioError, match="controller: 'linear-test' is not a registered controller"):
        labc.scenario_from_dict({"name": "r", "task": "positioning", "controller": "linear-test",
                                 "duration": 1.0, "initial": {"xi": [0.5, 0.0, 0.0]}})


def test_task_and_controller_are_separate_keys_and_the_first_format_still_reads():
    old = labc.scenario_from_dict({"name": "o", "controller": "positioning", "duration": 1.0,
                                   "initial": {"xi": [0.5, 0.0, 0.0]}, "gains": GAINS})
    new = labc.scenario_from_dict({"name": "o", "task": "positioning", "controller": "labc", "duration": 1.0,
                                   "initial": {"xi": [0.5, 0.0, 0.0]}, "gains": GAINS})
    assert old.task == new.task == "positioning" and old.controller == new.controller == "labc"
    assert old.to_dict() == new.to_dict()
    with pytest.raises(ScenarioError, match="task: 'tracking' contradicts controller = 'positioning'"):
        labc.scenario_from_dict({"name": "o", "task": "tracking", "controller": "positioning", "duration": 1.0,
                                 "initial": {"xi": [0.5, 0.0, 0.0]}, "gains": GAINS})
    with pytest.raises(ScenarioError, match="task: missing"):
        labc.scenario_from_dict({"name": "o", "controller": "labc", "duration": 1.0,
                                 "initial": {"xi": [0.5, 0.0, 0.0]}, "gains": GAINS})


def test_wrong_objects_are_refused_with_a_clear_message():
    sc = _scenario()
    with pytest.raises(TypeError, match="controller: expected a labc.controllers.Controller"):
        labc.simulate(sc, controller=lambda *a: None)
    with pytest.raises(TypeError, match="plant: expected a labc.plants.Plant"):
        labc.simulate(sc, plant="chained")
    with pytest.raises(ScenarioError, match="scenario: expected a labc.Scenario"):
        labc.simulate({"name": "x"})


def test_the_examples_of_docs_extending_run_as_written():
    """Every Python block of docs/extending.md, executed in order in one namespace."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "extending.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 5
    namespace: dict = {}
    before_c, before_p = dict(labc.CONTROLLERS), dict(labc.PLANTS)
    try:
        for block in blocks:
            exec(compile(block, "docs/extending.md", "exec"), namespace)  # noqa: S102 - our own documentation
    finally:
        labc.CONTROLLERS.clear()
        labc.CONTROLLERS.update(before_c)
        labc.PLANTS.clear()
        labc.PLANTS.update(before_p)
    assert namespace["result"].status == "completed"
    assert namespace["record"].status == "completed"
