"""Halved RK4 steps (``BatchOptions.local_tolerance``): the rule, both engines, and single runs as the truth."""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np
import pytest

import labc
from labc.analysis import study as S
from labc.simulate.batch import BatchOptions, choose_step, run_batch
from labc.simulate.halving import (MAX_LEVEL, REFERENCE_STEP, after_node, next_node, node_step, scaled_tolerance,
                                   too_coarse)


def _rk4_on_exponential(h: float):
    """One RK4 step of x' = x from x = 1: (k4, f at the step's end, x_new), in closed form by hand below."""
    k1 = 1.0
    k2 = 1.0 + h / 2 * k1
    k3 = 1.0 + h / 2 * k2
    k4 = 1.0 + h * k3
    x_new = 1.0 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return k4, x_new, x_new  # f(x_new) = x_new


@pytest.mark.parametrize("h", [0.2, 0.05, 0.01])
def test_the_estimate_is_the_embedded_order3_error_in_closed_form(h):
    """On x' = x, k4 - f(x_new) = h^3/12 - h^4/24, so the estimate is h^4/72 - h^5/144: the rule halves the
    step just when the tolerance is below that (and the order-3 formula's own error is of order h^4)."""
    k4, f_new, x_new = _rk4_on_exponential(h)
    estimate = h**4 / 72 - h**5 / 144
    x, xn, k4a, fa = np.array([1.0]), np.array([x_new]), np.array([k4]), np.array([f_new])
    scale = max(1.0, x_new)
    assert too_coarse(h, k4a, fa, x, xn, estimate / scale * (1 - 1e-9), 0)
    assert not too_coarse(h, k4a, fa, x, xn, estimate / scale * (1 + 1e-9), 0)
    # The formula with f(x_new) in place of k4 is of order 3: its error falls 16-fold when h halves.
    errors = []
    for step in (h, h / 2):
        k4, f_new, x_new = _rk4_on_exponential(step)
        embedded = x_new - step / 6 * (k4 - f_new)
        errors.append(abs(embedded - math.exp(step)))
    assert errors[0] / errors[1] == pytest.approx(16.0, rel=0.2)


def test_no_halving_without_a_tolerance_nor_below_the_deepest_level():
    nan = np.array([np.nan])
    one = np.array([1.0])
    assert too_coarse(0.1, nan, one, one, one, 1e-6, 0)  # a step that is not finite is halved
    assert not too_coarse(0.1, nan, one, one, one, 0.0, 0)  # fixed steps
    assert not too_coarse(0.1, nan, one, one, one, 1e-6, MAX_LEVEL)  # the deepest level is kept


@pytest.mark.parametrize("seed", range(6))
def test_the_kept_steps_tile_each_step_in_time_order(seed):
    """Whatever is halved, the steps the walk keeps cover [t, t + h) once, in order, and the walk ends."""
    rng = np.random.default_rng(seed)
    level, index, end, kept = 0, 0, Fraction(0), 0
    while True:
        if level < MAX_LEVEL and rng.random() < 0.45:  # halve this node
            level, index = level + 1, 2 * index
            continue
        start = Fraction(index, 2**level)
        assert start == end  # no gap, no overlap
        end = start + Fraction(1, 2**level)
        kept += 1
        k, after_level, after_index = after_node(7, level, index)
        level, index = next_node(level, index)
        assert (k, after_level, after_index) == ((8, 0, 0) if level == 0 else (7, level, index))
        if level == 0:
            break
    assert end == 1 and index == 1 and kept >= 1
    ts, hs = node_step(2.0, 3, 0.08, 3, 5)
    assert hs == 0.08 / 8 and ts == 2.0 + 3 * 0.08 + 5 * hs
    assert node_step(2.0, 3, 0.08, 0, 0) == (2.0 + 3 * 0.08, 0.08)


def test_the_tolerance_scales_with_the_fourth_power_of_the_step():
    assert scaled_tolerance(None, 0.01) is None
    assert scaled_tolerance(1e-6, REFERENCE_STEP) == 1e-6
    assert scaled_tolerance(1e-6, REFERENCE_STEP / 2) == pytest.approx(1e-6 / 16, rel=1e-15)


@pytest.fixture(scope="module")
def damped_case():
    sc = labc.load_scenario("study-positioning")
    settings = S.study_settings(sc)
    states = S.sample_initial_states(settings, 6, seed=0)
    loop = S.variant_loop(sc, settings, "damped", states)
    return sc, settings, states, loop, loop.plant.from_chained(states)


def test_halved_steps_agree_with_single_runs_where_fixed_steps_diverge(damped_case):
    """The damped law's input spikes where D passes zero: at a fixed 0.08-s step members diverge that a
    continuous run (DOP853, rtol 1e-10) completes; halving the steps there gives its statuses and final states."""
    sc, settings, states, loop, x0 = damped_case
    span = (0.0, sc.duration)
    options = S.batch_options(sc, settings)
    fixed = run_batch(loop, x0, span, dataclasses.replace(options, step=0.08), engine="compiled")
    halved = run_batch(loop, x0, span, dataclasses.replace(options, step=0.08, local_tolerance=1e-6),
                       engine="compiled")
    assert halved.simulator["local_tolerance"] == 1e-6 and fixed.simulator["local_tolerance"] is None
    singles = []
    for state in states:
        data = sc.to_dict()
        data.pop("study")
        data.update(initial={"xi": list(state[:3]), "xi_dot": list(state[3:])},
                    law={"sacrificed": "damped", "epsilon": settings.damped_epsilon},
                    simulation={"rtol": 1e-10, "atol": 1e-12})
        singles.append(labc.simulate(labc.scenario_from_dict(data)))
    truth = np.array([r.status.value for r in singles])
    assert np.any(fixed.status != truth)  # the case needs the halving
    np.testing.assert_array_equal(halved.status, truth)
    for i, r in enumerate(singles):
        if r.completed:
            final = np.array([r[name][-1] for name in loop.state_names])
            scale = np.max(np.abs(x0[i]))
            assert np.max(np.abs(halved.final_state[i] - final)) / scale < 1e-5
            # The spike of u2 is sampled at the halved steps' ends, finer than the run's output grid.
            assert halved.summary["peak_abs_u2"][i] >= 0.999 * r.summary["peak_abs_u2"]


def test_the_python_engine_halves_the_same_steps(damped_case):
    sc, settings, _states, loop, x0 = damped_case
    options = dataclasses.replace(S.batch_options(sc, settings), step=0.08, local_tolerance=1e-6)
    span = (0.0, 16.0)  # the first zeros of D, where the steps are halved
    python = run_batch(loop, x0, span, options, engine="python")
    compiled = run_batch(loop, x0, span, options, engine="compiled")
    fixed = run_batch(loop, x0, span, dataclasses.replace(options, local_tolerance=None), engine="compiled")
    assert np.any(fixed.status != compiled.status)  # the steps were halved, and it mattered
    np.testing.assert_array_equal(python.status, compiled.status)
    assert [[(z.time, z.verdict) for z in zs] for zs in python.zeros] == \
        [[(z.time, z.verdict) for z in zs] for zs in compiled.zeros]
    # The same steps and the same floats: the law's arithmetic is the same in NumPy and in the kernel.
    np.testing.assert_array_equal(compiled.final_state, python.final_state)
    for key in python.summary:
        np.testing.assert_array_equal(np.asarray(compiled.summary[key], float), np.asarray(python.summary[key], float),
                                      err_msg=key)


def test_members_at_their_own_times_read_their_own_plans():
    """Halved members drift apart in time; the python engine then steps the members of each node together, each
    member's plan read at its node's time (a plan is one row per member: one time for all rows)."""
    sc = labc.load_scenario("study-positioning")
    settings = S.study_settings(sc)
    states = S.sample_initial_states(settings, 3, seed=3)
    loop = S.variant_loop(sc, settings, "planned", states)
    x0 = loop.plant.from_chained(states)
    options = dataclasses.replace(S.batch_options(sc, settings), step=0.08, local_tolerance=1e-9)
    python = run_batch(loop, x0, (0.0, 3.0), options, engine="python")
    compiled = run_batch(loop, x0, (0.0, 3.0), options, engine="compiled")
    fixed = run_batch(loop, x0, (0.0, 3.0), dataclasses.replace(options, local_tolerance=None), engine="compiled")
    assert not np.array_equal(compiled.final_state, fixed.final_state)  # steps were halved
    np.testing.assert_array_equal(python.status, compiled.status)
    # Horner's rule in the kernel, NumPy's polyval in Python: the plans agree to rounding (as with fixed steps).
    np.testing.assert_allclose(compiled.final_state, python.final_state, rtol=1e-9, atol=1e-12)


def test_a_baseline_halves_its_steps_on_both_engines():
    """The sigma-process law finds its zeros as sign changes between the (halved) steps' ends."""
    from labc.analysis.compare import scenario_for
    from labc.simulate import closed_loop

    study = labc.load_scenario("study-positioning")
    states = S.sample_initial_states(S.study_settings(study), 4, seed=0)
    loop = closed_loop(scenario_for(study, "sigma"))
    x0 = loop.initial_state(0.0, loop.plant.from_chained(states))
    options = BatchOptions(step=0.08, tolerance=1e-2, local_tolerance=1e-7)
    python = run_batch(loop, x0, (0.0, 30.0), options, engine="python")
    compiled = run_batch(loop, x0, (0.0, 30.0), options, engine="compiled")
    fixed = run_batch(loop, x0, (0.0, 30.0), dataclasses.replace(options, local_tolerance=None), engine="compiled")
    np.testing.assert_array_equal(python.status, compiled.status)
    np.testing.assert_allclose(compiled.final_state, python.final_state, rtol=1e-9, atol=1e-13)
    assert not np.array_equal(compiled.final_state, fixed.final_state)  # steps were halved


def test_a_halved_approach_to_a_pole_is_singular_as_in_a_single_run():
    """Halved steps approach the sigma-process's pole (xi1 = 0) until u2 runs away before the sign changes: the
    zero just ahead (the denominator extrapolated, as a single run does) is judged, and the run is singular there."""
    from labc.analysis.compare import scenario_for
    from labc.simulate import closed_loop

    study = labc.load_scenario("study-positioning")
    states = S.sample_initial_states(S.study_settings(study), 200, seed=0)[[0, 14, 24]]
    variant = scenario_for(study, "sigma")
    loop = closed_loop(variant)
    x0 = loop.initial_state(0.0, loop.plant.from_chained(states))
    options = BatchOptions(step=0.08, tolerance=1e-3, local_tolerance=1e-6)
    batches = [run_batch(loop, x0, (0.0, 10.0), options, engine=engine) for engine in ("compiled", "python")]
    for i, state in enumerate(states):
        data = variant.to_dict()
        data.update(initial={"xi": list(state[:3]), "xi_dot": list(state[3:])}, duration=10.0)
        single = labc.simulate(labc.scenario_from_dict(data))
        assert single.status.value == "singular"
        for batch in batches:
            assert batch.status[i] == "singular" and batch.quantity[i] == "sigma_xi1"
            assert batch.stop_time[i] == pytest.approx(single.stop.time, abs=5e-4)
    np.testing.assert_array_equal(batches[0].stop_time, batches[1].stop_time)


def test_a_divergence_far_from_a_zero_is_not_made_singular():
    """A run that diverges while the sigma-process's xi1 happens to fall: the line through xi1 reaches zero
    seconds ahead, past the end of the run, and neither a single run nor a batch takes that for the pole."""
    from labc.analysis.compare import scenario_for
    from labc.simulate import closed_loop

    study = labc.load_scenario("study-positioning")
    states = S.sample_initial_states(S.study_settings(study), 8, seed=1)[[2, 6]]
    variant = scenario_for(study, "sigma")
    loop = closed_loop(variant)
    x0 = loop.initial_state(0.0, loop.plant.from_chained(states))
    options = BatchOptions(step=0.08, tolerance=1e-3, divergence_bound=5.0)
    for engine in ("python", "compiled"):
        batch = run_batch(loop, x0, (0.0, 4.0), options, engine=engine)
        assert list(batch.status) == ["diverged", "diverged"] and np.all(batch.stop_time <= 4.0)
    for state in states:
        data = variant.to_dict()
        data.update(initial={"xi": list(state[:3]), "xi_dot": list(state[3:])}, duration=4.0)
        data.setdefault("simulation", {})["divergence_bound"] = 5.0
        single = labc.simulate(labc.scenario_from_dict(data))
        assert single.status.value == "diverged" and single.stop.time <= 4.0


def test_the_step_choice_and_the_accuracy_check_halve_the_tolerance_with_the_step(damped_case):
    sc, settings, _states, loop, x0 = damped_case
    options = S.batch_options(sc, settings)
    choice = choose_step(loop, x0, (0.0, 40.0), options, 1e-6, engine="compiled", members=6, local_tolerance=1e-6)
    assert choice["met"]
    assert choice["local_tolerance"] == pytest.approx(scaled_tolerance(1e-6, choice["step"]), rel=1e-15)
    chosen = dataclasses.replace(options, step=choice["step"], local_tolerance=choice["local_tolerance"])
    record = run_batch(loop, x0, (0.0, 40.0), chosen, engine="compiled", halved=choice["halved_run"])
    accuracy = record.simulator["accuracy"]
    assert "16" in accuracy["method"] and "pilot" in accuracy["method"]  # the pilot at h/2 and tol/16, reused
    assert accuracy["relative"] is not None and accuracy["relative"] <= 1e-6


def test_a_bad_local_tolerance_is_named():
    sc = labc.load_scenario("study-positioning")
    from labc.simulate import closed_loop

    loop = closed_loop(sc)
    with pytest.raises(ValueError, match="local_tolerance"):
        run_batch(loop, np.array([sc.initial_state]), (0.0, 1.0), BatchOptions(local_tolerance=-1.0))
    bad = sc.to_dict()
    bad["study"] = {**bad["study"], "halve_steps": "yes"}
    with pytest.raises(labc.ScenarioError, match="study.halve_steps"):
        S.study_settings(labc.scenario_from_dict(bad))
