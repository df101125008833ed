"""Result export: CSV and JSON round-trip, exact header, metadata present."""

from __future__ import annotations

import json

import numpy as np
import pytest

import labc
from labc.simulate.result import COLUMNS


def test_csv_and_json_round_trip(tmp_path, small_tracking_file):
    res = labc.simulate(labc.load_scenario(small_tracking_file))
    csv_path, json_path = res.to_csv(tmp_path / "timeseries.csv"), res.to_json(tmp_path / "result.json")
    header = csv_path.read_text().splitlines()[0]
    assert header == "t,xi1,xi2,xi3,xi1_dot,xi2_dot,xi3_dot,xi1_ref,xi2_ref,xi3_ref,xi2_ez,D,N,u1,u2,e1,e2,e3"
    back = labc.Result.read(csv_path, json_path)
    for name in COLUMNS:
        np.testing.assert_array_equal(back[name], res[name])  # %.17g keeps every bit
    assert back.scenario == json.loads(json.dumps(res.scenario))
    assert back.status == res.status and back.summary == json.loads(json.dumps(res.summary))
    payload = json.loads(json_path.read_text())
    assert set(payload) == {"scenario", "metadata", "summary", "diagnosis", "columns"}
    assert payload["metadata"]["labc_version"] == labc.__version__
    # the folder form reads the same result
    again = labc.Result.read(tmp_path)
    for name in COLUMNS:
        np.testing.assert_array_equal(again[name], res[name])
    assert "git_revision" in payload["metadata"]


def test_errors_follow_eq4_and_pandas_frame(small_tracking_file):
    res = labc.simulate(labc.load_scenario(small_tracking_file))
    s = res.signals
    np.testing.assert_array_equal(s["e1"], s["xi1_ref"] - s["xi1"])
    np.testing.assert_array_equal(s["e3"], s["xi3_ref"] - s["xi3"])
    frame = res.to_pandas()
    assert list(frame.columns) == list(COLUMNS)
    assert len(frame) == len(res.t) == 81


def test_singular_result_round_trips_with_its_diagnosis(tmp_path):
    res = labc.simulate(labc.load_scenario("paper-positioning"), rtol=1e-9, atol=1e-11)
    assert res.status == "singular"
    res.to_csv(tmp_path / "ts.csv")
    res.to_json(tmp_path / "r.json")
    back = labc.Result.read(tmp_path / "ts.csv", tmp_path / "r.json")
    assert back.singularity == res.singularity
    assert json.loads((tmp_path / "r.json").read_text())["diagnosis"]["singularity"]["message"].startswith(
        "singularity at t = 3.6211 s")


def test_output_at_requested_times(small_tracking_file):
    sc = labc.load_scenario(small_tracking_file)
    times = np.array([0.0, 0.3, 1.7, 4.0])
    res = labc.simulate(sc, times=times)
    np.testing.assert_array_equal(res.t, times)
    dense = labc.simulate(sc, output_step=0.1)
    i = int(np.argmin(np.abs(dense.t - 1.7)))
    assert abs(dense.t[i] - 1.7) < 1e-12
    assert res["xi3"][2] == pytest.approx(dense["xi3"][i], rel=1e-8)
    with pytest.raises(labc.ScenarioError, match="times"):
        labc.simulate(sc, times=[0.0, 5.0])
