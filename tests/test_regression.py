"""The shipped scenarios give the numbers they gave before the interfaces: the engines against the
plain loops they replaced (solve_ivp on the law; the sample-and-hold loop written out), and the
published tables of docs/paper-reproduction.md."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import labc
from labc.controllers import labc_control, sacrificed_variable, second_input
from labc.plants import chained_form_rhs, zero_order_hold_step

STATES = ("xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot")
DOCS = Path(__file__).resolve().parents[1] / "docs"


def _plain_continuous(sc, t_eval, t_end=None):
    """The first implementation's loop: solve_ivp on labc_control, the same method and tolerances."""
    refs = sc.references()
    sim = sc.simulation

    def rhs(t, y):
        r1, r3 = refs.xi1.derivatives(t, 4), refs.xi3.derivatives(t, 4)
        r2 = refs.xi2.derivatives(t, 2) if sc.law.sacrificed == "planned" else None
        out = labc_control(y, r1, r3, sc.gains, sc.law, r2)
        return chained_form_rhs(y, out.u1, out.u2)

    return solve_ivp(rhs, (0.0, sc.duration if t_end is None else t_end), list(sc.initial_state), method=sim.method,
                     rtol=sim.rtol, atol=sim.atol, t_eval=t_eval)


@pytest.mark.parametrize("name, duration", [("paper-tracking", 30.0), ("paper-positioning-planned", 40.0)])
def test_the_continuous_engine_is_solve_ivp_on_the_law(name, duration):
    data = labc.load_scenario(name).to_dict()
    data["duration"] = duration
    sc = labc.scenario_from_dict(data)
    res = labc.simulate(sc, engine="python")  # this engine against the loop it replaced
    plain = _plain_continuous(sc, res.t)
    assert res.status == "completed" and plain.status == 0
    np.testing.assert_allclose(np.column_stack([res[s] for s in STATES]), plain.y.T, rtol=1e-12, atol=1e-15)


def test_the_singular_continuous_run_stops_where_the_plain_loop_cannot_go_on():
    sc = labc.load_scenario("paper-positioning")
    res = labc.simulate(sc, engine="python")
    plain = _plain_continuous(sc, res.t[:-2], t_end=res.t[-2])  # the plain loop, up to the last row before the pole
    n = len(res.t) - 2
    assert len(plain.t) == n
    np.testing.assert_allclose(np.column_stack([res[s][:n] for s in STATES]), plain.y.T[:n], rtol=1e-11,
                               atol=1e-14)
    assert res.stop.time == pytest.approx(3.6211449530594, abs=1e-12)


def test_the_sampled_engine_is_the_sample_and_hold_loop():
    sc = labc.load_scenario("paper-positioning-sampled")
    res = labc.simulate(sc)
    T0, n = 0.1, len(res.t)
    zero = np.zeros(5)
    x = np.array(sc.initial_state, dtype=float)
    history: list[float] = []
    for k in range(n):
        sv = sacrificed_variable(x, zero, zero, sc.gains)
        z = float(sv.xi2_ez)
        zd = (z - history[-1]) / T0 if history else 0.0
        zdd = (z - 2 * history[-1] + history[-2]) / T0**2 if len(history) >= 2 else 0.0
        history = (history + [z])[-2:]
        u2 = float(second_input(x, z, zd, zdd, sc.gains))
        assert res["u2"][k] == u2 and res["u1"][k] == float(sv.u1)
        np.testing.assert_array_equal([res[s][k] for s in STATES], x)
        if k + 1 < n:
            x = zero_order_hold_step(x, float(sv.u1), u2, res.t[k + 1] - res.t[k])


def _published_sweep() -> dict[float, tuple[float, float]]:
    """T0 -> (backward spike, exact spike) from the table in docs/paper-reproduction.md."""
    text = (DOCS / "paper-reproduction.md").read_text(encoding="utf-8")
    rows = {}
    for line in text.splitlines():
        m = re.match(r"\|\s*([0-9.]+)\s*\|\s*([0-9.e+-]+)\s*\|[^|]*\|[^|]*\|\s*([0-9.e+-]+)\s*\|", line)
        if m:
            rows[float(m.group(1))] = (float(m.group(2)), float(m.group(3)))
    return rows


def test_the_published_spike_heights_recompute():
    from labc.report.reproduce import SPIKE_WINDOW

    published = _published_sweep()
    assert {0.1, 0.01} <= set(published)
    sc = labc.load_scenario("paper-positioning-sampled")
    first = labc.simulate(sc).crossings[0]["time"]
    for T0 in (0.1, 0.01):
        for column, mode in ((0, "backward"), (1, "exact")):
            run = labc.simulate(sc, sample_time=T0, derivatives=mode)
            near = np.abs(run.t - first) <= SPIKE_WINDOW
            spike = float(np.nanmax(np.abs(run["u2"][near])))
            assert spike == pytest.approx(published[T0][column], rel=5e-4), (T0, mode)
