"""The plant (eqs (1)-(3)), its exact zero-order-hold step, and the sampled simulator.

Truth used here: the plant equations typed from the paper, scipy's solve_ivp as a second
integrator for the held-input flow, and the continuous closed-loop simulation (itself
checked against closed forms in test_theorems.py) as the limit of the sampled one.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import labc
from labc.plants import chained_form_rhs, zero_order_hold_step

STATE_COLS = ("xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot")


def plant_by_hand(y, u1, u2):
    # (1) xi1'' = u1, (2) xi2'' = u2, (3) xi3'' = xi2 u1; state (xi, xi')
    return np.array([y[3], y[4], y[5], u1, u2, y[1] * u1])


def held_flow(y0, u1, u2, h):
    sol = solve_ivp(lambda t, y: plant_by_hand(y, u1, u2), (0.0, h), np.asarray(y0, float), method="DOP853",
                    rtol=1e-12, atol=1e-14)
    assert sol.success
    return sol.y[:, -1]


# ---------------------------------------------------------------------------
# 6. chained_form_rhs and zero_order_hold_step
# ---------------------------------------------------------------------------


def test_chained_form_rhs_single_and_batch():
    rng = np.random.default_rng(1)
    y = rng.normal(size=6)
    out = chained_form_rhs(y, 0.7, -1.3)
    assert out.shape == (6,)
    np.testing.assert_array_equal(out, plant_by_hand(y, 0.7, -1.3))

    ys = rng.normal(size=(8, 6))
    u1, u2 = rng.normal(size=8), rng.normal(size=8)
    out = chained_form_rhs(ys, u1, u2)
    assert out.shape == (8, 6)
    for i in range(8):
        np.testing.assert_array_equal(out[i], plant_by_hand(ys[i], u1[i], u2[i]))

    y3 = rng.normal(size=(2, 3, 6))
    u1, u2 = rng.normal(size=(2, 3)), rng.normal(size=(2, 3))
    out = chained_form_rhs(y3, u1, u2)
    assert out.shape == (2, 3, 6)
    for i in range(2):
        for j in range(3):
            np.testing.assert_array_equal(out[i, j], plant_by_hand(y3[i, j], u1[i, j], u2[i, j]))
    # explicit components: positions' derivatives are the velocities, xi3'' = xi2 u1
    np.testing.assert_array_equal(out[..., :3], y3[..., 3:])
    np.testing.assert_array_equal(out[..., 3], u1)
    np.testing.assert_array_equal(out[..., 4], u2)
    np.testing.assert_array_equal(out[..., 5], y3[..., 1] * u1)


@pytest.mark.parametrize("h", [1e-3, 0.05, 0.4, 1.7, 5.0])
def test_zero_order_hold_step_matches_solve_ivp(h):
    rng = np.random.default_rng(int(h * 1000))
    y0 = rng.uniform(-2.0, 2.0, size=6)
    u1, u2 = rng.uniform(-1.5, 1.5, size=2)
    got = zero_order_hold_step(y0, u1, u2, h)
    want = held_flow(y0, u1, u2, h)
    assert got.shape == (6,)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-11 * max(1.0, np.max(np.abs(want))))


def test_zero_order_hold_step_batch_shapes():
    rng = np.random.default_rng(2)
    h = 0.3
    ys = rng.uniform(-2.0, 2.0, size=(5, 6))
    u1, u2 = rng.uniform(-1.0, 1.0, size=5), rng.uniform(-1.0, 1.0, size=5)
    got = zero_order_hold_step(ys, u1, u2, h)
    assert got.shape == (5, 6)
    for i in range(5):
        np.testing.assert_allclose(got[i], held_flow(ys[i], u1[i], u2[i], h), rtol=1e-10, atol=1e-12)
    y3 = rng.uniform(-2.0, 2.0, size=(2, 3, 6))
    v1, v2 = rng.uniform(-1.0, 1.0, size=(2, 3)), rng.uniform(-1.0, 1.0, size=(2, 3))
    got3 = zero_order_hold_step(y3, v1, v2, 1.1)
    assert got3.shape == (2, 3, 6)
    for i in range(2):
        for j in range(3):
            np.testing.assert_allclose(got3[i, j], held_flow(y3[i, j], v1[i, j], v2[i, j], 1.1), rtol=1e-10,
                                       atol=1e-12)


def test_zero_order_hold_step_is_a_flow():
    rng = np.random.default_rng(3)
    y0 = rng.uniform(-2.0, 2.0, size=6)
    u1, u2 = 0.8, -0.45
    np.testing.assert_allclose(zero_order_hold_step(y0, u1, u2, 0.0), y0, rtol=0, atol=0)
    # semigroup property for constant inputs
    a = zero_order_hold_step(zero_order_hold_step(y0, u1, u2, 0.37), u1, u2, 0.91)
    b = zero_order_hold_step(y0, u1, u2, 1.28)
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)
    # its time derivative at h = 0 is the vector field (central difference)
    eps = 1e-5
    fd = (zero_order_hold_step(y0, u1, u2, eps) - zero_order_hold_step(y0, u1, u2, -eps)) / (2 * eps)
    np.testing.assert_allclose(fd, plant_by_hand(y0, u1, u2), rtol=1e-8, atol=1e-9)


# ---------------------------------------------------------------------------
# 7. The sampled (digital) controller converges to the continuous one
# ---------------------------------------------------------------------------

BASE = {
    "name": "smooth",
    "controller": "tracking",
    "duration": 4.0,
    "initial": {"xi": [1.1, 0.0, 0.05], "xi_dot": [0.0, 0.1, 0.0]},
    "gains": dict(k10=2.0, k11=3.0, k20=5.0, k21=2.0, k30=9.0, k31=6.0),
    "reference": {"xi1": "0.5*t**2 + 1", "xi3": "0.1*t**2 + 0.2*sin(t)"},
    "simulation": {"method": "DOP853", "rtol": 1e-11, "atol": 1e-13, "output_step": 0.02},
}
SAMPLE_TIMES = (0.02, 0.01, 0.005)


@pytest.fixture(scope="module")
def continuous_run():
    res = labc.simulate(labc.scenario_from_dict(BASE))
    assert res.status == "completed"
    assert np.min(res["D"]) > 0.5  # smooth case, D far from zero
    return res


def _states(res):
    return np.column_stack([res[c] for c in STATE_COLS])


def _sampled_errors(continuous_run, mode):
    ref = _states(continuous_run)
    errs = []
    for T0 in SAMPLE_TIMES:
        res = labc.simulate(labc.scenario_from_dict(BASE), sample_time=T0, derivatives=mode)
        assert res.status == "completed"
        # output_step = 0.02 s is honoured by the sampled engine too: one row every 0.02 / T0 samples
        np.testing.assert_allclose(res["t"], continuous_run["t"], rtol=0, atol=1e-9)
        errs.append(np.max(np.abs(_states(res) - ref)))
    return np.array(errs), res


@pytest.mark.parametrize("mode", ["exact", "backward"])
def test_sampled_converges_linearly_to_continuous(continuous_run, mode):
    errs, finest = _sampled_errors(continuous_run, mode)
    assert np.all(np.diff(errs) < 0), errs
    ratios = errs[:-1] / errs[1:]
    assert np.all((ratios > 1.7) & (ratios < 2.4)), (errs, ratios)  # first order in T0
    assert errs[-1] < (0.02 if mode == "exact" else 0.05), errs
    # the sampled run itself, every sample: u1 = D at each, the plant advanced exactly with held inputs
    finest = labc.simulate(labc.scenario_from_dict(BASE), sample_time=SAMPLE_TIMES[-1], derivatives=mode,
                           output_step=SAMPLE_TIMES[-1])
    x = _states(finest)
    np.testing.assert_allclose(finest["u1"], finest["D"], rtol=1e-13, atol=0)
    T0 = SAMPLE_TIMES[-1]
    for k in (0, 1, 2, 57, 400):
        nxt = held_flow(x[k], finest["u1"][k], finest["u2"][k], T0)
        np.testing.assert_allclose(x[k + 1], nxt, rtol=1e-10, atol=1e-12)
    if mode == "backward":
        # u2 from eq (16) with the documented backward differences of the xi2_ez samples
        z = finest["xi2_ez"]
        zd = np.zeros_like(z)
        zdd = np.zeros_like(z)
        zd[1:] = (z[1:] - z[:-1]) / T0
        zdd[2:] = (z[2:] - 2 * z[1:-1] + z[:-2]) / T0**2
        g = BASE["gains"]
        u2 = zdd + g["k21"] * (zd - x[:, 4]) + g["k20"] * (z - x[:, 1])
        np.testing.assert_allclose(finest["u2"], u2, rtol=1e-9, atol=1e-9)
