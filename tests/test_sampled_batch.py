"""Sampled batches (labc.simulate.sampled_batch through run_batch): each member equals its single sampled run,
whatever the workers and the chunking; per-member sample times; NMPC; the errors."""

from __future__ import annotations

import os

import numpy as np
import pytest

import labc
from labc.analysis.study import sample_initial_states, study_settings
from labc.controllers import LabcController
from labc.controllers.labc import LawOptions
from labc.controllers.perturb import MeasurementNoise
from labc.errors import ScenarioError
from labc.plants.chained_form import ChainedForm
from labc.references import References
from labc.simulate import BatchOptions, ClosedLoop, closed_loop, run_batch, run_sampled
from labc.simulate.finish import finish_result
from labc.simulate.sampled import SampledOptions, run_sampled_engine

DURATION = 20.0
#: The NMPC's solve times are wall times: the one summary entry that differs between two runs of the same loop.
WALL_TIMES = ("peak_abs_solve_time",)


#: The initial xi1 of the member whose process :class:`_EndsItsProcess` ends.
SENTINEL = 1.2345


class _EndsItsProcess(LabcController):
    """The paper's law, except that the process evaluating it at xi1 = SENTINEL ends at once, as a pool
    process killed by the system (out of memory) or by a crash in compiled code would."""

    def evaluate(self, t, x, refs, memory=None):
        if np.any(np.asarray(x, dtype=float)[..., 0] == SENTINEL):
            os._exit(3)
        return super().evaluate(t, x, refs, memory)


def _states(n: int, seed: int = 0) -> np.ndarray:
    return sample_initial_states(study_settings(labc.load_scenario("study-positioning")), n, seed)


def _member_scenario(scenario, x: np.ndarray, **changes):
    data = scenario.to_dict()
    data["initial"] = {"xi": list(x[:3]), "xi_dot": list(x[3:])}
    data.update(changes)
    return labc.scenario_from_dict(data, scenario.source)


def _same_member(record, i: int, result, skip=()) -> None:
    """Member i of a batch record against a single run's Result: status, stop, zeros, final state, metrics."""
    assert record.status[i] == result.status.value
    if result.stop is None:
        assert np.isnan(record.stop_time[i]) and record.quantity[i] is None
    else:
        assert record.stop_time[i] == result.stop.time and record.quantity[i] == result.stop.quantity
    assert [z.to_dict() for z in record.zeros[i]] == result.crossings
    loop_states = [result.signals[name][-1] for name in result.metadata["columns"][1:len(record.final_state[i]) + 1]]
    assert np.array_equal(record.final_state[i], loop_states)
    for key, values in record.summary.items():
        if key in skip:
            continue
        single = result.summary[key]
        assert np.array_equal(values[i], np.nan if single is None else single, equal_nan=True), (i, key)


def _same_records(a, b, skip=()) -> None:
    assert list(a.status) == list(b.status)
    assert np.array_equal(a.stop_time, b.stop_time, equal_nan=True)
    assert list(a.quantity) == list(b.quantity)
    assert [[z.to_dict() for z in zs] for zs in a.zeros] == [[z.to_dict() for z in zs] for zs in b.zeros]
    assert np.array_equal(a.final_state, b.final_state)
    assert a.summary.keys() == b.summary.keys()
    for key in a.summary:
        if key not in skip:
            assert np.array_equal(a.summary[key], b.summary[key], equal_nan=True), key


@pytest.mark.parametrize("engine", ["auto", "python"])
@pytest.mark.parametrize("on_singularity", ["continue", "stop"])
def test_members_equal_single_sampled_runs(engine, on_singularity):
    sc = _member_scenario(labc.load_scenario("paper-positioning-sampled"), np.zeros(6), duration=DURATION)
    sc = sc.with_simulation(on_singularity=on_singularity)
    states = _states(6)
    loop = closed_loop(sc)
    x0 = loop.initial_state(0.0, loop.plant.from_chained(states))
    record = run_batch(loop, x0, (0.0, DURATION), BatchOptions(on_singularity=on_singularity, workers=1),
                       engine=engine)
    assert record.simulator["kind"] == "sampled batch"
    assert record.simulator["plant_integration"] == "exact zero-order-hold flow"
    assert record.simulator["engine"] == ("compiled" if engine == "auto" else "python")
    for i, x in enumerate(states):
        _same_member(record, i, labc.simulate(_member_scenario(sc, x), engine=engine))
    if on_singularity == "stop":
        assert "singular" in set(record.status)  # the paper's law stops at a zero from some of these states


def test_workers_and_chunks_do_not_change_the_results():
    sc = labc.load_scenario("paper-positioning-sampled")
    states = _states(7, seed=3)
    loop = closed_loop(sc)
    x0 = loop.initial_state(0.0, loop.plant.from_chained(states))
    span = (0.0, DURATION)
    one = run_batch(loop, x0, span, BatchOptions(on_singularity="continue", workers=1), engine="auto")
    for chunk in (1, 3):
        two = run_batch(loop, x0, span, BatchOptions(on_singularity="continue", workers=2, chunk_size=chunk),
                        engine="auto")
        assert two.simulator["workers"] == 2 and two.simulator["chunk_size"] == chunk
        _same_records(one, two)
    # Workers not given: the cores, or this process for members too quick to pay for a pool; the same floats.
    _same_records(one, run_batch(loop, x0, span, BatchOptions(on_singularity="continue"), engine="auto"))


@pytest.mark.parametrize("noise", [False, True])
def test_per_member_sample_times_and_a_batched_loop(noise):
    """A planned batch (one plan and epsilon per member), each member at its own T0 (with measurement noise:
    at its T0): each equals the sampled run of that member's loop built on its own."""
    sc = labc.load_scenario("paper-positioning")
    states = _states(4, seed=1)
    plan = ChainedForm.plan_rest_to_rest(states[:, :3], states[:, 3:], 10.0)

    def planned(p) -> ClosedLoop:
        refs = References(xi1=p.xi1, xi2=p.xi2, xi3=p.xi3, admissible=True, starts_on_state=True)
        law = LabcController(sc.gains, LawOptions("planned", p.epsilon))
        return ClosedLoop(sc.build_plant(), MeasurementNoise(law, 1e-3, seed=4) if noise else law, refs,
                          "positioning")

    loop = planned(plan)
    T = np.full(4, 0.01) if noise else np.array([0.05, 0.1, 0.2, 0.1])
    if noise:
        assert loop.member(2).controller.inner.law.epsilon == plan.epsilon[2]
    span = (0.0, 15.0)
    # With noise the controller is digital: sampled at its own T0 when none is given.
    record = run_batch(loop, states, span, BatchOptions(sample_time=None if noise else T, workers=1), engine="auto")
    assert record.simulator["sample_time"] == (0.01 if noise else T.tolist())
    assert record.simulator["engine"] == "compiled"
    summary_keys = record.summary.keys()
    for i, x in enumerate(states):
        own = planned(ChainedForm.plan_rest_to_rest(x[:3], x[3:], 10.0))
        single, _ = run_sampled_engine(own, x, span, SampledOptions(float(T[i])), engine="auto")
        result = finish_result(own, single, {})
        assert single.simulator["sample_time"] == T[i]
        _same_member(record, i, result)
    assert set(summary_keys) == set(run_batch(loop, states, span, BatchOptions(), engine="python").summary)


def test_nmpc_batch_equals_its_single_runs():
    pytest.importorskip("casadi")
    from labc.analysis.compare import scenario_for

    study = labc.load_scenario("study-positioning")
    variant = _member_scenario(scenario_for(study, "nmpc"), np.zeros(6), duration=1.0,
                               controllers={"nmpc": {"horizon": 5}})
    states = _states(3, seed=2)
    loop = closed_loop(variant)
    x0 = loop.initial_state(0.0, loop.plant.from_chained(states))
    one = run_batch(loop, x0, (0.0, 1.0), BatchOptions(workers=1), engine="auto")
    assert one.simulator["sample_time"] == 0.1 and one.simulator["engine"] == "python"
    assert any("compiled sampled engine cannot run" in note for note in one.simulator["notes"])
    for i, x in enumerate(states):
        _same_member(one, i, labc.simulate(_member_scenario(variant, x)), skip=WALL_TIMES)
    two = run_batch(loop, x0, (0.0, 1.0), BatchOptions(workers=2, chunk_size=1), engine="auto")
    _same_records(one, two, skip=WALL_TIMES)


def test_a_digital_controller_at_another_sample_time_is_refused_as_a_single_run_is():
    sc = labc.load_scenario("paper-positioning-sampled")
    loop = closed_loop(sc)
    x0 = loop.initial_state(0.0, loop.plant.from_chained(_states(2)))
    with pytest.raises(ScenarioError) as single:
        run_sampled(loop, x0[0], (0.0, 1.0), SampledOptions(0.05))
    with pytest.raises(ScenarioError) as batch:
        run_batch(loop, x0, (0.0, 1.0), BatchOptions(sample_time=0.05, workers=1))
    assert str(batch.value) == str(single.value) and "\n" not in str(batch.value)


@pytest.mark.parametrize("options, field", [
    (BatchOptions(sample_time=0.0), "BatchOptions.sample_time"),
    (BatchOptions(sample_time=-0.1), "BatchOptions.sample_time"),
    (BatchOptions(sample_time=float("nan")), "BatchOptions.sample_time"),
    (BatchOptions(sample_time=[0.1, 0.1, 0.1]), "BatchOptions.sample_time"),
    (BatchOptions(sample_time=[[0.1, 0.1]]), "BatchOptions.sample_time"),
    (BatchOptions(sample_time="fast"), "BatchOptions.sample_time"),
    (BatchOptions(sample_time=0.1, workers=0), "BatchOptions.workers"),
    (BatchOptions(sample_time=0.1, chunk_size=2.5), "BatchOptions.chunk_size"),
    (BatchOptions(sample_time=0.1, on_singularity="ignore"), "BatchOptions.on_singularity"),
])
def test_bad_sampled_options_are_one_line_errors_naming_the_field(options, field):
    sc = labc.load_scenario("paper-positioning")
    loop = closed_loop(sc)
    with pytest.raises(ScenarioError) as err:
        run_batch(loop, _states(2), (0.0, 1.0), options)
    assert str(err.value).startswith(field) and "\n" not in str(err.value)


def test_accuracy_and_a_machine_say_how_the_plant_was_advanced():
    sc = labc.load_scenario("paper-positioning-sampled")
    loop = closed_loop(sc)
    x0 = loop.initial_state(0.0, loop.plant.from_chained(_states(2)))
    record = run_batch(loop, x0, (0.0, 2.0), BatchOptions(workers=1, accuracy_members=2))
    assert "exact zero-order-hold flow" in record.simulator["accuracy"]["method"]
    park = labc.scenario_from_dict({**labc.load_scenario("ppr-park").to_dict(), "duration": 10.0})
    park = park.with_simulation(sample_time=0.01)
    machine = closed_loop(park)
    x = machine.initial_state(0.0, machine.plant.from_chained(np.array(park.initial_state, dtype=float)))[None]
    record = run_batch(machine, x, (0.0, 10.0), BatchOptions(sample_time=0.01, workers=1, accuracy_members=1))
    assert record.simulator["plant_integration"] == f"{machine.plant.hold_substeps} RK4 sub-steps per sample"
    assert record.simulator["accuracy"]["method"] == f"not estimated: {record.simulator['plant_integration']}"
    _same_member(record, 0, labc.simulate(park))


def test_a_pool_process_that_ends_abruptly_fails_its_members_and_keeps_the_others():
    """A member whose process dies is ``failed``, with a note; the members done by the other tasks are kept."""
    sc = labc.load_scenario("paper-positioning-sampled")
    base = closed_loop(sc)
    c = base.controller
    loop = base.with_parts(_EndsItsProcess(c.gains, c.law, c.derivatives, c.sample_time))
    states = _states(4, seed=5)
    states[2, 0] = SENTINEL
    x0 = loop.initial_state(0.0, loop.plant.from_chained(states))
    span = (0.0, 2.0)
    record = run_batch(loop, x0, span, BatchOptions(on_singularity="continue", workers=2, chunk_size=1),
                       engine="python")
    assert record.status[2] == "failed"
    assert any("ended abruptly" in note and "1 member(s)" in note for note in record.simulator["notes"])
    kept = [0, 1, 3]
    alone = run_batch(base, x0[kept], span, BatchOptions(on_singularity="continue", workers=1), engine="python")
    assert list(record.status[kept]) == list(alone.status)
    assert np.array_equal(record.final_state[kept], alone.final_state)
    assert np.array_equal(record.final_state[2], x0[2])  # nothing made up for the lost member


class _Raises(LabcController):
    """The paper's law, except that it raises at xi1 = SENTINEL (an error of the members' own)."""

    def evaluate(self, t, x, refs, memory=None):
        if np.any(np.asarray(x, dtype=float)[..., 0] == SENTINEL):
            raise ValueError("an error of the member's own")
        return super().evaluate(t, x, refs, memory)


@pytest.mark.parametrize("workers", [1, 2])
def test_an_error_of_a_member_reaches_the_caller_with_or_without_a_pool(workers):
    base = closed_loop(labc.load_scenario("paper-positioning-sampled"))
    c = base.controller
    loop = base.with_parts(_Raises(c.gains, c.law, c.derivatives, c.sample_time))
    states = _states(4, seed=5)
    states[1, 0] = SENTINEL
    x0 = loop.initial_state(0.0, loop.plant.from_chained(states))
    with pytest.raises(ValueError, match="member's own"):
        run_batch(loop, x0, (0.0, 2.0), BatchOptions(on_singularity="continue", workers=workers, chunk_size=1),
                  engine="python")


def test_ctrl_c_keeps_the_members_done():
    sc = labc.load_scenario("paper-positioning-sampled")
    loop = closed_loop(sc)
    x0 = loop.initial_state(0.0, loop.plant.from_chained(_states(4)))
    calls = []

    def progress(samples: int) -> None:
        calls.append(samples)
        if len(calls) == 2:
            raise KeyboardInterrupt

    record = run_batch(loop, x0, (0.0, 2.0), BatchOptions(on_singularity="continue", workers=1), progress)
    assert list(record.status) == ["completed", "completed", "interrupted", "interrupted"]
    assert calls == [21, 21]
    assert np.array_equal(record.final_state[2:], x0[2:]) and np.all(record.stop_time[2:] == 0.0)
