"""Scenario files: the shipped ones load; every kind of bad input gets a one-line error naming the key."""

from __future__ import annotations

import pytest

import labc
from labc.errors import ScenarioError
from tests.conftest import SMALL_TRACKING


def test_shipped_scenarios_load_and_resolve():
    names = labc.shipped_scenarios()
    assert {"paper-tracking", "paper-positioning", "paper-positioning-sampled"} <= set(names)
    for name in names:
        sc = labc.load_scenario(name)
        data = sc.to_dict()
        again = labc.scenario_from_dict(data, source="again")
        assert again.to_dict() == data


def test_paper_values_in_shipped_scenarios():
    trk = labc.load_scenario("paper-tracking")
    assert trk.xi0 == (40.0, 0.0, 0.0)
    assert trk.gains.as_dict() == {"k10": 0.72, "k11": 0.72, "k20": 0.55, "k21": 0.55, "k30": 0.9, "k31": 0.9}
    pos = labc.load_scenario("paper-positioning")
    assert pos.xi0 == (1.0, 0.0, 1e-3)
    assert pos.gains.as_dict() == {"k10": 0.15, "k11": 0.15, "k20": 0.45, "k21": 0.45, "k30": 0.95, "k31": 0.95}


def test_admissible_reference_of_tracking_scenario_is_a_plant_trajectory():
    import numpy as np

    x1, x2, x3 = labc.load_scenario("paper-tracking").references()
    t = np.linspace(0, 100, 401)
    d1, d3 = x1.derivatives(t, 2), x3.derivatives(t, 2)
    np.testing.assert_allclose(d3[2], x2(t) * d1[2], rtol=0, atol=1e-15)
    assert x3(0.0) == pytest.approx(0.0, abs=1e-15)
    assert x3.derivatives(0.0, 1)[1] == pytest.approx(-1e-3, abs=1e-15)


BAD = [
    ("foo = 1", "foo", "unknown key"),
    ("[gains]\nk12 = 1.0", "gains.k12", "unknown key"),
    ("duration = \"long\"", "duration", "expected a number"),
    ("duration = -1.0", "duration", "must be > 0"),
    ("controller = \"pid\"", "controller", "not a registered controller"),
    ("[simulation]\nmethod = \"Euler\"", "simulation.method", "not allowed"),
    ("[simulation]\nrtol = 0.0", "simulation.rtol", "must be > 0"),
    ("[simulation]\nderivatives = \"backward\"", "simulation.derivatives", "sample_time"),
    ("[simulation]\non_singularity = \"continue\"", "simulation.on_singularity", "sample_time"),
    ("[simulation]\nsample_time = \"fast\"", "simulation.sample_time", "expected a number"),
]


def _with_override(extra: str) -> str:
    """The small scenario with one key replaced or added (TOML tables merged by hand)."""
    lines = SMALL_TRACKING.strip().splitlines()
    if extra.startswith("["):
        table, body = extra.split("\n", 1)
        key = body.split("=")[0].strip()
        i = lines.index(table)
        j = i + 1
        while j < len(lines) and not lines[j].startswith("["):
            if lines[j].split("=")[0].strip() == key:
                del lines[j]
                continue
            j += 1
        lines.insert(i + 1, body)
    else:
        key = extra.split("=")[0].strip()
        lines = [ln for ln in lines if ln.split("=")[0].strip() != key]
        lines.insert(0, extra)
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("extra, key, words", BAD)
def test_bad_values_name_the_key(write_toml, extra, key, words):
    path = write_toml(_with_override(extra))
    with pytest.raises(ScenarioError) as info:
        labc.load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert key in msg and words in msg
    assert msg.startswith("scenario.toml:")


def test_negative_gain_is_refused(write_toml):
    path = write_toml(SMALL_TRACKING.replace("k20 = 4.0", "k20 = -4.0"))
    with pytest.raises(ScenarioError, match=r"gains\.k20: -4\.0 must be > 0"):
        labc.load_scenario(path)


def test_missing_gain_and_missing_keys(write_toml):
    with pytest.raises(ScenarioError, match=r"gains\.k31: missing"):
        labc.load_scenario(write_toml(SMALL_TRACKING.replace("k31 = 6.0", "")))
    with pytest.raises(ScenarioError, match=r"duration: missing"):
        labc.load_scenario(write_toml(SMALL_TRACKING.replace("duration = 4.0", "")))
    with pytest.raises(ScenarioError, match=r"initial\.xi\[2\]"):
        labc.load_scenario(write_toml(SMALL_TRACKING.replace("xi = [1.1, 0.0, 0.05]", 'xi = [1.1, 0.0, "a"]')))
    with pytest.raises(ScenarioError, match=r"initial\.xi: expected a list of 3"):
        labc.load_scenario(write_toml(SMALL_TRACKING.replace("xi = [1.1, 0.0, 0.05]", "xi = [1.1, 0.0]")))


@pytest.mark.parametrize("expr, piece", [
    ("__import__('os').system('echo hacked')", "__import__"),
    ("t.real", "real"),
    ("lambda: 1", "lambda"),
    ("0.5*t**2 + x", "x"),
])
def test_malicious_or_unknown_expressions_are_refused(write_toml, expr, piece):
    text = SMALL_TRACKING.replace('xi1 = "0.5*t**2 + 1"', f'xi1 = "{expr}"')
    with pytest.raises(ScenarioError) as info:
        labc.load_scenario(write_toml(text))
    msg = str(info.value)
    assert "reference.xi1" in msg and piece in msg and "\n" not in msg


def test_reference_table_rules(write_toml):
    positioning = SMALL_TRACKING.replace('controller = "tracking"', 'controller = "positioning"')
    with pytest.raises(ScenarioError, match=r"reference: not used with task = 'positioning'"):
        labc.load_scenario(write_toml(positioning))
    no_ref = SMALL_TRACKING.split("[reference]")[0] + "[simulation]\nrtol = 1e-8\n"
    with pytest.raises(ScenarioError, match=r"reference: missing"):
        labc.load_scenario(write_toml(no_ref))
    only_xi1 = SMALL_TRACKING.replace('xi3 = "0.1*t**2 + 0.2*sin(t)"', "")
    with pytest.raises(ScenarioError, match=r"needs xi2 or xi3"):
        labc.load_scenario(write_toml(only_xi1))
    both = SMALL_TRACKING.replace('xi3 = "0.1*t**2 + 0.2*sin(t)"', 'xi3 = "t"\nxi3_initial = [0.0, 0.0]')
    with pytest.raises(ScenarioError, match=r"reference\.xi3_initial"):
        labc.load_scenario(write_toml(both))


def test_file_problems(tmp_path, write_toml):
    with pytest.raises(ScenarioError, match=r"no such file"):
        labc.load_scenario(tmp_path / "absent.toml")
    with pytest.raises(ScenarioError, match=r"not valid TOML"):
        labc.load_scenario(write_toml("duration = = 3"))
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ScenarioError, match=r"cannot read"):
        labc.load_scenario(binary)


def test_simulate_options_are_validated_like_the_file(small_tracking_file):
    sc = labc.load_scenario(small_tracking_file)
    with pytest.raises(ScenarioError, match=r"simulation\.atol"):
        labc.simulate(sc, atol=-1.0)
    with pytest.raises(ScenarioError, match=r"simulation\.nonsense: unknown key"):
        labc.simulate(sc, nonsense=1)


def test_with_simulation_keeps_the_parsed_references_and_rechecks_what_the_bound_limits():
    sc = labc.load_scenario("paper-tracking")
    tighter = sc.with_simulation(rtol=1e-8, atol=1e-10)
    assert (tighter.simulation.rtol, tighter.simulation.atol) == (1e-8, 1e-10)
    assert tighter.references() is sc.references()  # not parsed and differentiated again
    assert tighter.to_dict() == {**sc.to_dict(), "simulation": {**sc.to_dict()["simulation"], "rtol": 1e-8,
                                                                "atol": 1e-10}}
    # The same scenario as one validated from the file with those settings, run for run.
    data = sc.to_dict()
    data["simulation"].update(rtol=1e-8, atol=1e-10)
    again = labc.scenario_from_dict(data)
    assert labc.simulate(tighter).summary == labc.simulate(again).summary
    with pytest.raises(ScenarioError, match=r"overrides \[simulation\]\): simulation\.rtol"):
        sc.with_simulation(rtol=-1.0)
    # xi2_ref derived from xi1 and xi3 is checked against the bound: lowering it re-runs the check.
    derived = labc.scenario_from_dict({"task": "tracking", "duration": 10.0, "initial": {"xi": [0.0, 0.0, 0.0]},
                                       "gains": sc.gains.as_dict(),
                                       "reference": {"xi1": "t**2", "xi3": "50*t**2"}})  # xi2_ref = 50
    with pytest.raises(ScenarioError, match=r"xi2_ref = xi3_ref''/xi1_ref'' reaches 50 .*divergence_bound = 10"):
        derived.with_simulation(divergence_bound=10.0)
    assert derived.with_simulation(divergence_bound=100.0).simulation.divergence_bound == 100.0
