"""labc robustness against independent truth: a zero model error is the nominal run, force limits hold and
a slack one changes nothing, zero noise is the noise-free sampled run, the noise the controller reads is the
seeded noise in the machine's coordinates, a wrong m1 changes F1 by delta_m1 x'' (computed by hand), the
CSV holds the run summaries, and the command writes its files or fails in one line."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

import labc
from labc.analysis.robustness import (ALL, RobustnessLevels, model_error_variant, model_parameters, noise_variant,
                                      nominal_scenario, run_robustness)
from labc.cli import EXIT_BAD_INPUT, main
from labc.controllers.base import WrappedController
from labc.errors import ScenarioError
from labc.report.robustness_report import robustness_csv
from labc.simulate import closed_loop

PPR = {"kind": "ppr", "m1": 1.0, "m2": 1.0, "m3": 0.5, "I3": 0.01, "l": 0.2}  # lam = 0.3 m
GAINS = {"k10": 1.0, "k11": 2.0, "k20": 1.0, "k21": 2.0, "k30": 1.0, "k31": 2.0}
STATES = ("x", "y", "theta", "x_dot", "y_dot", "theta_dot")


def _scenario(duration: float = 3.0, **extra):
    """The issue's tracking example on the PPR arm, on a short horizon."""
    data = {"name": "ppr-path-short", "task": "tracking", "controller": "labc", "duration": duration,
            "plant": dict(PPR), "initial": {"q": [-0.05, 0.02, 0.0]}, "gains": GAINS,
            "reference": {"p_x": "0.3 + 0.01*t**2", "p_y": "0.1*sin(0.5*t)"}}
    data.update(extra)
    return labc.scenario_from_dict(data)


def _same_run(a, b) -> None:
    assert a.status == b.status and a.columns == b.columns
    for name in a.columns:
        assert np.array_equal(a[name], b[name]), name


@pytest.fixture(scope="module")
def small():
    levels = RobustnessLevels(model_errors=(0.0, 0.1), parameters=("m3", "l"), noise=(1e-4,),
                              force_fractions=(1.5, 0.3))
    return run_robustness(_scenario(), levels)


def test_zero_model_error_reproduces_the_nominal_run_bit_for_bit(small):
    zero = [r for r in small.family("model_error") if r.level == 0.0]
    assert [r.parameter for r in zero] == ["m3", "l", ALL]
    for r in zero:
        _same_run(r.result, small.nominal.result)
        assert r.result.metadata["model"]["m3"] == PPR["m3"]  # a model was built, and it is the true machine


def test_a_nonzero_model_error_is_the_controllers_model_only(small):
    run = next(r for r in small.family("model_error") if r.parameter == "l" and r.level == 0.1)
    assert run.result.metadata["model"]["l"] == pytest.approx(0.22, rel=1e-15)
    assert run.result.metadata["plant_parameters"]["l"] == 0.2  # the machine simulated is the true one
    # The errors are measured against the true path of P, the same as the nominal run's; the motion differs.
    assert np.array_equal(run.result["xi1_ref"], small.nominal.result["xi1_ref"])
    assert not np.array_equal(run.result["xi1"], small.nominal.result["xi1"])


def test_force_limits_hold_and_a_slack_limit_changes_nothing(small):
    peaks = {n: small.nominal.row[f"peak_abs_{n}"] for n in ("F1", "F2")}
    for r in small.family("force_limit"):
        limited = ("F1", "F2") if r.parameter == ALL else (r.parameter,)
        for n in limited:
            bound = r.level * peaks[n]
            assert r.result.metadata["plant_input_limits"][n] == bound
            assert np.max(np.abs(r.result[n])) <= bound
            if r.level < 1:  # the limit is reached: the saturation acts
                assert np.max(np.abs(r.result[n])) == bound
        if r.level > 1:  # above the nominal peak: the same run, bit for bit
            _same_run(r.result, small.nominal.result)


def test_noise_free_level_is_the_sampled_controller_and_noise_std_zero_equals_it(small):
    clean = next(r for r in small.family("noise") if r.level == 0.0)
    sim = clean.result.metadata["simulator"]
    assert sim["kind"] == "sampled" and sim["sample_time"] == 0.01 and small.sample_time == 0.01
    data = small.scenario.to_dict()
    data["noise"] = {"q": [0.0] * 3, "q_dot": [0.0] * 3, "seed": 5}
    zero = labc.simulate(labc.scenario_from_dict(data))  # sampled at the noise's own 0.01 s
    assert zero.metadata["simulator"]["sample_time"] == 0.01
    # Not bit for bit: the zero noise goes through the map q -> xi -> q (arctan of tan), rounding only.
    for name in clean.result.columns:
        np.testing.assert_allclose(zero[name], clean.result[name], rtol=0,
                                   atol=1e-10 * max(1.0, float(np.max(np.abs(clean.result[name])))), err_msg=name)


class _Recorder(WrappedController):
    """The scenario's controller, recording the chained state it is given at each call."""

    def __init__(self, inner):
        super().__init__(inner)
        self.seen: list[np.ndarray] = []

    def evaluate(self, t, x, refs, memory=None):
        self.seen.append(np.array(x, dtype=float))
        return self.inner.evaluate(t, x, refs, memory)


def test_the_noise_the_controller_reads_is_the_seeded_noise_on_q_and_q_dot():
    nominal = _scenario(duration=1.0)
    std, seed = 2e-3, 7
    variant = noise_variant(nominal, std, seed, 0.01)
    recorder = _Recorder(variant.build_controller())
    res = labc.simulate(variant, controller=recorder)  # wrapped in the scenario's noise as closed_loop does
    assert res.status == "completed" and len(recorder.seen) == len(res.t) == 101
    plant = nominal.build_plant()
    read = plant.from_chained(np.array(recorder.seen))  # what the sensors said, in q and q_dot
    true = np.column_stack([res[n] for n in STATES])
    expected = np.array([np.random.default_rng((seed, k)).standard_normal(6) * std for k in range(len(res.t))])
    np.testing.assert_allclose(read - true, expected, rtol=0, atol=1e-12)


def test_a_wrong_m1_changes_F1_by_delta_m1_times_x_ddot():
    """m1 does not enter lam: the chained inputs are the same, and only the inertia joint 1 drives
    (m1 + m2 + m3) is wrong in the model, so F1 differs by delta_m1 x'' and F2 not at all."""
    nominal = _scenario(duration=2.0, simulation={"output_step": 0.001})
    res = labc.simulate(nominal)
    delta = 0.25 * PPR["m1"]
    loop_true, loop_wrong = closed_loop(nominal), closed_loop(model_error_variant(nominal, {"m1": 0.25}))
    states = np.column_stack([res[n] for n in STATES])
    t = res.t
    rows = np.arange(10, len(t) - 10, 50)
    forces = np.array([loop_wrong.evaluate(float(t[i]), states[i]).u for i in rows])
    again = np.array([loop_true.evaluate(float(t[i]), states[i]).u for i in rows])
    np.testing.assert_allclose(again, np.column_stack([res["F1"], res["F2"]])[rows], rtol=0, atol=1e-12)
    x_ddot = np.gradient(res["x_dot"], t)[rows]  # the nominal machine's acceleration, from its own motion
    np.testing.assert_allclose(forces[:, 1], again[:, 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(forces[:, 0] - again[:, 0], delta * x_ddot, rtol=0,
                               atol=1e-5 * max(1.0, float(np.max(np.abs(x_ddot)))))
    assert np.max(np.abs(delta * x_ddot)) > 1e-2  # the check is not vacuous


def test_csv_rows_are_the_run_summaries(small):
    rows = list(csv.DictReader(io.StringIO(robustness_csv(small))))
    assert len(rows) == len(small.runs) == 1 + 6 + 2 + 6
    assert tuple(rows[0]) == small.columns
    for line, run in zip(rows, small.runs):
        s, sig = run.result.summary, run.result.signals
        assert line["family"] == run.family and line["status"] == run.result.status.value
        for key in ("final_abs_e1", "final_abs_e2", "final_abs_e3", "final_target_error", "peak_abs_F1",
                    "peak_abs_F2"):
            assert float(line[key]) == s[key], key
        for e in ("e1", "e2", "e3"):  # IAE: trapezoids of abs(e) on the output rows, computed here again
            a = np.abs(sig[e])
            assert float(line[f"iae_{e}"]) == pytest.approx(float(np.sum((a[1:] + a[:-1]) / 2 * np.diff(sig["t"]))),
                                                            rel=1e-12)
        assert float(line["peak_abs_theta"]) == np.max(np.abs(sig["theta"]))
        assert float(line["t_end"]) == run.result.t[-1]


def test_a_run_that_leaves_the_region_is_left_region():
    # The path asks for |theta| up to atan(1.25) = 0.90 rad; the nominal run overshoots it to 1.01 rad at 3.2 s.
    sc = _scenario(duration=3.0, plant={**PPR, "theta_max": 0.95})
    res = run_robustness(sc, RobustnessLevels(model_errors=(0.05,), parameters=("m3",), noise=(),
                                              force_fractions=(0.5,)))
    row = res.nominal.row
    assert row["status"] == "left_region" and row["t_end"] < 3.0
    assert row["peak_abs_theta"] <= 0.95
    assert row["t_end"] == res.nominal.result.stop.time
    assert any("did not complete" in n for n in res.notes)
    assert {r.row["status"] for r in res.runs} <= {"left_region", "completed", "diverged", "singular"}


def test_the_nominal_drops_the_files_robustness_keys_and_parameters_are_the_machines():
    sc = _scenario(plant={**PPR, "model_error": {"m3": 0.1}}, noise={"q": [1e-3] * 3, "seed": 2},
                   limits={"F1": 2.0, "u2": 50.0})
    nominal, notes = nominal_scenario(sc)
    assert nominal.build_model() is None and nominal.noise is None and nominal.plant_limits == {}
    assert nominal.law.u2_max == 50.0 and len(notes) == 3  # a limit on the chained u2 is the law's: kept
    assert model_parameters(sc, None) == ("m3", "I3", "l")
    hover = {"name": "h", "task": "positioning", "controller": "labc", "duration": 1.0, "gains": GAINS,
             "initial": {"q": [0.1, 0.05, 0.0]}}
    assert model_parameters(labc.scenario_from_dict({**hover, "plant": {"kind": "hovercraft"}}), None) == ("m", "J")
    lateral = labc.scenario_from_dict({**hover, "plant": {"kind": "hovercraft", "d": 0.3}})
    assert model_parameters(lateral, None) == ("m", "J", "d")
    with pytest.raises(ScenarioError, match="--parameters"):
        model_parameters(sc, ("m9",))
    with pytest.raises(ScenarioError, match="machine scenario"):
        run_robustness(labc.load_scenario("paper-tracking"))


def test_cli_writes_every_file(tmp_path, write_toml, capsys):
    path = write_toml('name = "ppr-cli"\ntask = "tracking"\ncontroller = "labc"\nduration = 2.0\n'
                      '[plant]\nkind = "ppr"\n[initial]\nq = [-0.05, 0.02, 0.0]\n'
                      '[gains]\nk10 = 1\nk11 = 2\nk20 = 1\nk21 = 2\nk30 = 1\nk31 = 2\n'
                      '[reference]\np_x = "0.3 + 0.01*t**2"\np_y = "0.1*sin(0.5*t)"\n')
    out = tmp_path / "rob"
    code = main(["robustness", str(path), "--out", str(out), "--model-errors", "-10,10", "--parameters", "m3",
                 "--noise", "1e-4", "--force-fractions", "50"])
    assert code == 0, capsys.readouterr().err
    text = capsys.readouterr().out
    assert "Model error:" in text and "Force limits:" in text
    rows = list(csv.DictReader((out / "robustness.csv").open()))
    assert [r["family"] for r in rows] == ["nominal", "model_error", "model_error", "noise", "noise",
                                           "force_limit", "force_limit", "force_limit"]
    payload = json.loads((out / "robustness.json").read_text())
    assert payload["rows"][0]["status"] == "completed" and payload["levels"]["parameters"] == ["m3"]
    md = (out / "robustness.md").read_text()
    assert "## Model error" in md and "## Measurement noise" in md and "## Force limits" in md
    assert "labc robustness" in md and "figures/robustness.png" in md
    assert (out / "figures" / "robustness.png").stat().st_size > 20_000


@pytest.mark.parametrize("args, needle", [
    (["paper-tracking"], "machine scenario"),
    (["{ppr}", "--model-errors", "-150"], "--model-errors"),
    (["{ppr}", "--model-errors", "ten"], "--model-errors"),
    (["{ppr}", "--parameters", "m9"], "--parameters"),
    (["{ppr}", "--noise", "-1e-3"], "--noise"),
    (["{ppr}", "--force-fractions", "0"], "--force-fractions"),
    (["{ppr}", "--format", "gif"], "--format"),
])
def test_cli_bad_input_is_one_line(tmp_path, write_toml, capsys, args, needle):
    ppr = write_toml('task = "tracking"\nduration = 1.0\n[plant]\nkind = "ppr"\n[initial]\nq = [0.0, 0.0, 0.0]\n'
                     '[gains]\nk10 = 1\nk11 = 2\nk20 = 1\nk21 = 2\nk30 = 1\nk31 = 2\n'
                     '[reference]\np_x = "0.3 + 0.01*t**2"\np_y = "0.0"\n')
    code = main(["robustness", *[a.format(ppr=ppr) for a in args], "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_BAD_INPUT and len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "o").exists()


def test_the_docs_scenario_is_the_issues_example():
    from pathlib import Path

    sc = labc.load_scenario(Path(__file__).parents[1] / "docs" / "robustness-ppr-path.toml")
    assert sc.build_plant().lam == pytest.approx(0.3, rel=1e-14) and sc.duration == 20.0
    assert model_parameters(sc, None) == ("m3", "I3", "l")
