"""The reproduction report: every verdict is a rule on measured numbers (each flips when the
numbers do), and the report made from a fresh run states what that run measured."""

from __future__ import annotations

import numpy as np
import pytest

from labc.report import reproduce as rp


def test_each_verdict_follows_its_measurements():
    assert rp.verdict_xi1_transient(1e-14, 1.4744).startswith("differs: xi1 is on its reference")
    assert "singular at t = 1.4744 s" in rp.verdict_xi1_transient(1e-14, 1.4744)
    assert rp.verdict_xi1_transient(0.5, None).startswith("agrees in kind")

    assert rp.verdict_xi2_follows(55.0, 58.0) == "agrees"
    assert rp.verdict_xi2_follows(30.0, 34.6).startswith("agrees in kind: both settle, at 34.6 s")
    assert rp.verdict_xi2_follows(None, 34.6).startswith("differs")

    assert rp.verdict_no_oscillation(1) == "agrees"
    assert rp.verdict_no_oscillation(4) == "partly: e3 changes sign 4 times while it decays"

    assert rp.verdict_initial_inputs(0.0, 1e-12) == "agrees"
    assert rp.verdict_initial_inputs(1e-4, -4.97).startswith("differs: u1(0) = 0.0001, u2(0) = -4.97")

    assert rp.verdict_u1_level(np.full(10, 1e-4)).startswith("agrees on the level, constant")
    assert rp.verdict_u1_level(np.linspace(0.0, 1e-4, 10)) == "agrees: u1 settles on 1e-4"
    assert rp.verdict_u1_level(np.full(10, 2e-4)).startswith("differs")

    assert rp.verdict_u2_sine(0.8, 1 / (8 * np.pi)) == "agrees"
    assert rp.verdict_u2_sine(0.9, 1 / (8 * np.pi)) == "differs"
    assert rp.verdict_u2_sine(0.8, 0.05) == "differs"

    assert rp.verdict_remark3(True, 0, 29.2).startswith("agrees for this scenario")
    assert rp.verdict_remark3(True, 2, 29.2).startswith("differs: D has 2 zero(s)")

    assert rp.verdict_theorem2("singular", True).startswith("contradicted in continuous time, although the pole "
                                                            "ordering holds")
    assert rp.verdict_theorem2("completed", True) == "agrees"
    assert rp.verdict_theorem2("diverged", True) == "differs: the continuous run ended diverged"

    assert rp.verdict_positioning_converges(1e-5, True, "singular").startswith("agrees for the sampled controller only")
    assert rp.verdict_positioning_converges(1e-5, True, "completed") == "agrees"
    assert rp.verdict_positioning_converges(0.1, True, "singular").startswith("differs")

    assert rp.verdict_xi3_faster(60.1, 13.0) == "agrees"
    assert rp.verdict_xi3_faster(13.0, 60.1) == "differs"
    assert rp.verdict_xi3_faster(None, 13.0) == "differs"

    T0 = [0.5, 0.1, 0.01, 0.002]
    assert rp.verdict_spike(T0, [1.3, 46.0, 2.6e4, 8.5e6]).startswith("the spike height is set by the sample time")
    assert "not monotonically" not in rp.verdict_spike(T0, [1.3, 46.0, 2.6e4, 8.5e6])
    assert "not monotonically" in rp.verdict_spike(T0, [1.3, 2e4, 2.6e3, 8.5e6])
    assert rp.verdict_spike(T0, [10.0, 11.0, 10.5, 12.0]).startswith("the spike height depends little on T0")
    assert rp.verdict_spike(T0, [1.3, 46.0, 2.6e4, 8.5e6], [False, True, True, False]) == "no sweep to judge"
    sweep = {"sample_time": T0, "backward_converged": [False, True, True, True],
             "exact_converged": [False] * 4}
    text = rp.verdict_positioning_converges(1e-5, True, "singular", sweep)
    assert "backward differences and T0 from 0.002 to 0.1 s (3 of the 4" in text
    assert text.endswith("with exact derivatives every sampled run diverges")


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    return rp.reproduce(out, formats=("svg",), sample_times=(0.3, 0.1, 0.03, 0.01)), out


def test_the_report_states_what_its_runs_measured(reproduction):
    rep, out = reproduction
    assert [r.status.value for r in rep.runs.values()] == ["completed", "singular", "completed"]
    verdicts = {c.paper[:32]: c.verdict for c in rep.claims}
    assert verdicts["u2 is a sine of mean 0, amplitude"[:32]] == "agrees"
    assert verdicts["Remark 6 / Theorem 2: with these gains"[:32]].startswith("contradicted")
    text = (out / "report.md").read_text()
    stop = rep.runs["positioning-continuous"].stop.time
    assert f"singular at t = {stop:.4f} s" in text
    # SVG only: the report embeds the SVG figures (Markdown cannot show PDF)
    assert "![fig01_tracking_xi1](figures/fig01_tracking_xi1.svg)" in text
    assert (out / "figures" / "fig12_continuous_singularity.svg").exists()
    # the sweep table has one row per sample time with the run's outcome
    for T0 in ("0.3", "0.1", "0.03", "0.01"):
        assert any(line.startswith(f"| {T0} |") and ("converged" in line or "diverged at" in line)
                   for line in text.splitlines())
