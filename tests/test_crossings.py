"""One crossing analysis: every zero once, none dropped, tangencies and intervals, verdicts that
`labc analyze`, `labc run`, the batch engine and the study share."""

from __future__ import annotations

import numpy as np
import pytest

import labc
from labc.analysis.crossings import EPS, find_zeros, first_stop, verdict
from labc.analysis.prediction import predict
from labc.simulate import BatchOptions, run_batch

PAPER_POS = {"k10": 0.15, "k11": 0.15, "k20": 0.45, "k21": 0.45, "k30": 0.95, "k31": 0.95}


def _zeros(f, t0, t1, n=4001, noise_scale=None):
    t = np.linspace(t0, t1, n)
    v = f(t)
    nz = 100 * EPS * (np.abs(v) if noise_scale is None else noise_scale(t))
    return find_zeros(t, v, nz, lambda s: float(f(np.array([s]))[0]),
                      lambda s: float(100 * EPS * (abs(f(np.array([s]))[0]) if noise_scale is None
                                                   else noise_scale(np.array([s]))[0])))


# --- the zero finder ---------------------------------------------------------------------

def test_every_sign_change_once_at_full_precision():
    zeros = _zeros(np.sin, 0.0, 10.0, noise_scale=lambda t: np.ones_like(t))
    # sin(0) = 0 is a zero at the start of the horizon, with no sign change inside it: a touch
    assert [z.kind for z in zeros] == ["tangency"] + ["crossing"] * 3 and zeros[0].time == 0.0
    np.testing.assert_allclose([z.time for z in zeros[1:]], [np.pi, 2 * np.pi, 3 * np.pi], rtol=0, atol=1e-14)


def test_a_root_on_a_grid_sample_is_listed_once():
    t = np.linspace(0.0, 1.0, 11)  # 0.5 is a grid sample where f is exactly zero
    f = lambda s: np.asarray(s) - 0.5  # noqa: E731
    zeros = find_zeros(t, f(t), 100 * EPS * np.ones_like(t), lambda s: float(f(s)))
    assert len(zeros) == 1 and zeros[0].kind == "crossing" and zeros[0].time == pytest.approx(0.5, abs=1e-15)


def test_small_zeros_are_not_dropped():
    """A decaying oscillation 1e-20 times smaller than at the start still crosses zero, every half period."""
    f = lambda s: np.exp(-4.0 * np.asarray(s)) * np.cos(3.0 * np.asarray(s))  # noqa: E731
    zeros = _zeros(f, 0.0, 12.0)
    expected = (np.pi / 2 + np.pi * np.arange(12)) / 3.0
    np.testing.assert_allclose([z.time for z in zeros], expected[expected < 12.0], atol=1e-12)
    assert abs(f(np.array([zeros[-1].time + 0.1]))[0]) < 1e-18  # down to 1e-20 of the peak


def test_tangency_and_a_pair_closer_than_the_grid():
    touch = _zeros(lambda s: (np.asarray(s) - 1.234567) ** 2, 0.0, 3.0,
                   noise_scale=lambda t: 1e3 * np.ones_like(t))  # rounding level 2e-11
    assert [z.kind for z in touch] == ["tangency"] and touch[0].time == pytest.approx(1.234567, abs=1e-5)
    pair = _zeros(lambda s: (np.asarray(s) - 1.2345) ** 2 - 1e-10, 0.0, 3.0, n=301)  # 2e-5 apart, grid 1e-2
    assert [z.kind for z in pair] == ["crossing", "crossing"]
    np.testing.assert_allclose([z.time for z in pair], [1.2345 - 1e-5, 1.2345 + 1e-5], atol=1e-12)


def test_an_interval_at_rounding_level_is_one_zero():
    f = lambda s: np.where(np.asarray(s) < 3.0, np.asarray(s) - 3.0, 0.0)  # noqa: E731
    zeros = _zeros(f, 0.0, 5.0, noise_scale=lambda t: np.ones_like(t))
    assert [(z.kind, round(z.time, 3), z.end) for z in zeros] == [("interval", 3.0, 5.0)]


def test_verdicts():
    assert verdict(0.0, 1e-10, False) == "removable"
    assert verdict(5e-12, 1e-10, True) == "removable"
    assert verdict(-5e-12, 1e-10, False) == "undetermined"
    assert verdict(None, 1e-10, False) == "undetermined"
    assert verdict(1.6e-4, 2e-10, False) == "singular"


# --- the cases the independent check reported --------------------------------------------

def _positioning(xi, xi_dot, gains, duration, **tables):
    data = {"name": "p", "task": "positioning", "controller": "labc", "duration": duration,
            "initial": {"xi": list(xi), "xi_dot": list(xi_dot)},
            "gains": dict(zip(("k10", "k11", "k20", "k21", "k30", "k31"), gains)) if not isinstance(gains, dict)
            else gains, "simulation": {"rtol": 1e-10, "atol": 1e-12, "output_step": 0.05}}
    data.update(tables)
    return labc.scenario_from_dict(data)


def test_analyze_and_run_agree_where_n_is_at_rounding_level():
    sc = _positioning((2.35, -0.2345, -0.01418), (-1.551, -0.3566, 0.1954),
                      (0.6909, 1.635, 3.037, 3.271, 6.478, 2.815), 62.9)
    pred = predict(sc)
    first = pred.zeros[0]
    assert first.time == pytest.approx(18.2501, abs=1e-4) and first.verdict == "undetermined"
    assert pred.doubtful is first and pred.stop is None
    res = labc.simulate(sc)
    if res.status == "singular":  # the run could not pass it: it says so, with the same verdict
        assert res.stop.time == pytest.approx(first.time, abs=1e-9)
        assert res.stop.details["verdict"] == "undetermined" and "undetermined" in res.stop.message
    else:
        assert res.status == "completed" and res.crossings[0]["verdict"] == "undetermined"


def test_no_crossing_is_listed_twice():
    sc = _positioning((2.557, 0.3793, 0.7013), (0, 0, 0), (3.844, 1.861, 1.82, 1.933, 2.937, 2.131), 42.1)
    times = predict(sc).d_zero_crossings
    assert len(times) == 23 and len(set(np.round(times, 9))) == 23
    # D = -(k11 xi1' + k10 xi1) is a damped sinusoid: its zeros are exactly half a damped period apart
    wd = np.sqrt(3.844 - (1.861 / 2) ** 2)
    np.testing.assert_allclose(np.diff(times), np.pi / wd, rtol=1e-9)


def test_a_planned_run_at_rest_after_its_horizon_has_no_singular_crossing():
    sc = _positioning((1.0, 0.0, 1e-3), (0, 0, 0), PAPER_POS, 40.0, plan={"horizon": 30.0})
    res = labc.simulate(sc)
    pred = predict(sc)
    assert res.status == "completed" and res.summary["singular_crossings"] == 0
    assert [z["verdict"] for z in res.crossings] == [z.verdict for z in pred.zeros]
    assert all(z.verdict == "removable" for z in pred.zeros)
    assert pred.zeros[-1].kind == "interval" and pred.zeros[-1].end == 40.0


# --- the mathematical statements of the docs, each with its condition ---------------------

def test_a_plan_that_starts_moving_towards_the_origin_keeps_one_sign_of_d():
    """docs/singularity.md: the rest-to-rest argument needs the start at rest; a moving start may need no sign change."""
    sc = _positioning((1.0, 0.0, 0.0), (-0.2, 0.0, 0.0), PAPER_POS, 25.0, plan={"horizon": 20.0})
    pred = predict(sc)
    assert [z.kind for z in pred.zeros] == ["interval"]  # only the rest after the horizon: D = 0 identically
    assert pred.zeros[0].time > 19.9 and pred.zeros[0].verdict == "removable"
    plan = sc.rest_to_rest_plan()
    d1 = plan.xi1.derivatives(np.linspace(0.0, 19.9, 2000), 2)[2]
    assert np.all(d1 < 0) or np.all(d1 > 0)


def test_a_pure_xi1_displacement_from_rest_crosses_d_and_completes():
    """docs/controller.md: with xi2 = xi3 = 0 at rest N stays 0: the zero of D is removable."""
    res = labc.simulate(_positioning((1.0, 0.0, 0.0), (0, 0, 0), PAPER_POS, 40.0))
    assert res.status == "completed" and res.summary["d_crossings"] >= 1
    assert {z["verdict"] for z in res.crossings} == {"removable"}
    assert np.all(res["N"] == 0.0) and np.all(res["xi2"] == 0.0)


def test_crossing_free_positioning_with_real_e1_poles_and_a_moving_start():
    """docs/study.md: with real e1 poles and a start moving towards the origin D need not cross zero."""
    gains = {"k10": 1.0, "k11": 2.5, "k20": 4.0, "k21": 4.0, "k30": 9.0, "k31": 6.0}  # e1 poles -0.5, -2
    sc = _positioning((1.0, 0.2, 0.3), (-0.9, 0.0, 0.0), gains, 30.0)
    t = np.linspace(0, 30, 7)
    closed = 0.18333333333333 * np.exp(-0.5 * t) + 1.0666666666667 * np.exp(-2 * t)  # D by hand
    from labc.analysis.prediction import denominator_closed_form
    np.testing.assert_allclose(denominator_closed_form(sc, t), closed, rtol=1e-10)
    assert predict(sc).zeros == []
    res = labc.simulate(sc)
    assert res.status == "completed" and res.summary["converged"]


# --- one verdict for analyze, run, batch and study ----------------------------------------

def _random_scenarios(seed: int, count: int):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        kind = ("rest", "moving", "tracking", "planned")[i % 4]
        w1, z1 = rng.uniform(0.3, 1.5), rng.uniform(0.2, 1.5)
        w2, w3 = w1 * rng.uniform(1.2, 2.5), w1 * rng.uniform(1.5, 3.0)
        gains = {"k10": w1**2, "k11": 2 * z1 * w1, "k20": w2**2, "k21": 1.4 * w2, "k30": w3**2, "k31": 1.4 * w3}
        xi = rng.uniform(-1.0, 1.0, 3)
        xi_dot = np.zeros(3) if kind == "rest" else rng.uniform(-0.5, 0.5, 3)
        data = {"name": f"r{i}", "task": "positioning", "controller": "labc", "duration": 15.0,
                "initial": {"xi": xi.tolist(), "xi_dot": xi_dot.tolist()}, "gains": gains,
                "simulation": {"rtol": 1e-9, "atol": 1e-11, "output_step": 0.1}}
        if kind == "planned":
            data["plan"] = {"horizon": 10.0}
        if kind == "tracking":
            a = rng.uniform(0.05, 0.5) * rng.choice([-1, 1])
            data.update(task="tracking", reference={"xi1": f"{a:.6g}*t**2", "xi2": f"{rng.uniform(-0.5, 0.5):.6g}"})
        out.append(labc.scenario_from_dict(data))
    return out


SAMPLE = _random_scenarios(2026, 160)


def test_analyze_says_singular_exactly_where_run_stops():
    stops = completes = doubtful = 0
    for sc in SAMPLE:
        pred = predict(sc)
        res = labc.simulate(sc)
        if pred.doubtful is not None:
            doubtful += 1
            assert res.status in ("singular", "completed")
            if res.status == "singular":
                assert res.stop.time == pytest.approx(pred.doubtful.time, abs=1e-9), sc.name
            continue
        if pred.stop is not None:
            stops += 1
            assert res.status == "singular", (sc.name, res.message)
            assert res.stop.time == pytest.approx(pred.stop.time, abs=1e-9), sc.name
            assert res.stop.details["verdict"] == "singular"
        else:
            completes += 1
            assert res.status == "completed", (sc.name, res.message)
        # every zero the run reached is a zero of the analysis, with the same verdict
        assert [round(c["time"], 9) for c in res.crossings] == [round(z.time, 9) for z in pred.zeros][
            :len(res.crossings)], sc.name
        assert [c["verdict"] for c in res.crossings] == [z.verdict for z in pred.zeros][:len(res.crossings)], sc.name
    assert stops > 30 and completes > 30 and doubtful < 10  # the sample exercises both outcomes


def test_batch_members_reach_the_verdicts_of_single_runs():
    by_loop: dict[tuple, list] = {}
    for sc in SAMPLE[:48]:
        key = (sc.task, tuple(sorted(sc.gains.as_dict().items())), tuple(sorted(sc.reference.items())),
               sc.plan is not None)
        by_loop.setdefault(key, []).append(sc)
    checked = 0
    for group in by_loop.values():
        sc = group[0]
        if sc.plan is not None:
            continue  # each plan is its own reference: the study test covers batched plans
        loop = labc.closed_loop(sc)
        states = np.array([s.initial_state for s in group])
        batch = run_batch(loop, states, (0.0, sc.duration), BatchOptions(step=0.005, rtol=1e-9, atol=1e-11))
        for i, member in enumerate(group):
            single = labc.simulate(member)
            assert batch.status[i] == single.status.value, member.name
            if single.status == "singular":
                assert batch.stop_time[i] == pytest.approx(single.stop.time, abs=1e-9)
            else:
                assert bool(batch.converged[i]) == bool(single.summary["converged"]), member.name
            checked += 1
    assert checked >= 30


def test_first_stop_ignores_zeros_of_a_bounded_law():
    sc = _positioning((1.0, 0.0, 1e-3), (0, 0, 0), PAPER_POS, 20.0, law={"sacrificed": "damped", "epsilon": 0.01})
    pred = predict(sc)
    assert pred.zeros and pred.zeros[0].verdict == "singular"
    assert first_stop(pred.zeros, bounded=True) is None and pred.stop is None
    assert labc.simulate(sc).status == "completed"
