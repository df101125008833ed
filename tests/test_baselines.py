"""The baseline controllers (flatness, cascade, sigma) against independent truth.

* flatness: the closed-loop errors solve the chosen fourth-order linear error equations,
  computed here in closed form (matrix exponential of their companion matrices);
* cascade: the (xi2, xi3) errors obey the linear time-varying system the docstring
  states, integrated here on its own by SciPy; its known failure on a vanishing u1_ref;
* sigma: its gain formula places the poles it says (characteristic polynomial of the
  closed-loop matrix), and on s = 0 the scaled coordinate z = xi3 / xi1 follows the LTI
  closed loop in closed form;
* every baseline runs on the continuous, sampled and batch engines.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import labc
from labc.controllers.sigma import sigma_gains
from labc.errors import ScenarioError
from labc.scenario import scenario_from_dict
from labc.simulate import BatchOptions, closed_loop, run_batch

GAINS = {"k10": 1.0, "k11": 2.0, "k20": 4.0, "k21": 4.0, "k30": 9.0, "k31": 6.0}


def tracking(controller: str, xi1: str, xi2: str, xi0=(0.05, 0.1, -0.05), xi_dot0=(0.0, 0.0, 0.0), duration=10.0,
             **extra) -> labc.Scenario:
    data = {"name": "baseline-test", "task": "tracking", "controller": controller, "duration": duration,
            "initial": {"xi": list(xi0), "xi_dot": list(xi_dot0)}, "gains": dict(GAINS),
            "reference": {"xi1": xi1, "xi2": xi2},
            "simulation": {"rtol": 1e-11, "atol": 1e-13, "output_step": 0.05}, **extra}
    return scenario_from_dict(data, "baseline-test.toml")


def companion_solution(coefficients, initial, t):
    """Solution of y'''' + c3 y''' + c2 y'' + c1 y' + c0 y = 0 with (y, y', y'', y''')(0) = initial."""
    c0, c1, c2, c3 = coefficients
    A = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [-c0, -c1, -c2, -c3]], dtype=float)
    return np.array([(expm(A * ti) @ np.asarray(initial, dtype=float))[0] for ti in t])


# -- flatness ------------------------------------------------------------------------------
def test_flatness_errors_solve_their_linear_equations():
    sc = tracking("flatness", "t**2 + 0.5*t", "0.3*sin(t)")
    res = labc.simulate(sc)
    assert res.status == "completed"
    c = sc.build_controller()
    t = res.t
    refs = sc.references()
    r1 = refs.xi1.derivatives(0.0, 4)
    r3 = refs.xi3.derivatives(0.0, 4)
    x = np.array([*sc.initial_state])
    u1, u1d = c.initial_state(0.0, x, {"xi1": r1, "xi3": r3})
    xi2, xi2d = x[1], x[4]
    e1_0 = [r1[0] - x[0], r1[1] - x[3], r1[2] - u1, r1[3] - u1d]
    e3_0 = [r3[0] - x[2], r3[1] - x[5], r3[2] - xi2 * u1, r3[3] - xi2d * u1 - xi2 * u1d]
    e1 = companion_solution(c.a, e1_0, t)
    e3 = companion_solution(c.b, e3_0, t)
    assert np.max(np.abs(res.signals["e1"] - e1)) < 1e-7
    assert np.max(np.abs(res.signals["e3"] - e3)) < 1e-7
    assert abs(e3_0[0]) > 0.01  # the check is not of zero against zero


def test_flatness_default_polynomials_are_the_labc_poles():
    sc = tracking("flatness", "t**2", "0.3*sin(t)")
    c = sc.build_controller()
    p1 = np.poly1d([1, GAINS["k11"], GAINS["k10"]])
    p2 = np.poly1d([1, GAINS["k21"], GAINS["k20"]]) * np.poly1d([1, GAINS["k31"], GAINS["k30"]])
    assert np.allclose(np.poly1d([1, *c.a[::-1]]).coeffs, (p1 * p1).coeffs)
    assert np.allclose(np.poly1d([1, *c.b[::-1]]).coeffs, p2.coeffs)


def test_flatness_is_singular_where_u1_crosses_zero():
    # Positioning from rest at xi1 = 1: u1 must change sign to stop xi1 at the origin.
    data = {"name": "p", "task": "positioning", "controller": "flatness", "duration": 30.0,
            "initial": {"xi": [1.0, 0.0, 1e-3]}, "gains": dict(GAINS)}
    res = labc.simulate(scenario_from_dict(data, "p.toml"))
    assert res.status == "singular"
    assert res.stop.quantity == "flat_D"
    assert "Remark 2" not in res.message  # the paper's remark is about LABC's D
    # u1 = D(t) of the LABC xi1 error equation from the same start (it is a factor of a(s)):
    # e1'' + 2 e1' + e1 = 0 with e1(0) = -1, e1'(0) = 0 gives D = -e1'' = (1 - t) e^{-t}... = 0 at t = 1.
    assert res.stop.time == pytest.approx(1.0, abs=1e-7)


# -- cascade -------------------------------------------------------------------------------
def test_cascade_error_system_is_the_stated_linear_time_varying_one():
    xi1 = "t**2/2 - 0.5*sin(t)"  # u1_ref = 1 + 0.5 sin t: persistently exciting
    sc = tracking("cascade", xi1, "0.3*sin(0.5*t)", xi0=(0.0, 0.1, -0.05), xi_dot0=(-0.5, 0.0, 0.0))  # e1 = e1' = 0
    res = labc.simulate(sc)
    assert res.status == "completed"
    c = sc.build_controller()
    q0, q1, q2, q3 = c.q

    def w(t):
        return 1.0 + 0.5 * np.sin(t)

    def error_system(t, z):  # z = (e3, e3', e2, e2'): e3'' = w e2, e2'' = -(q3 e2' + q2 e2 + w (q1 e3' + q0 e3))
        return [z[1], w(t) * z[2], z[3], -(q3 * z[3] + q2 * z[2] + w(t) * (q1 * z[1] + q0 * z[0]))]

    refs = sc.references()
    z0 = [refs.xi3(0.0) - sc.xi0[2], refs.xi3.derivatives(0.0, 1)[1] - sc.xi_dot0[2],
          refs.xi2(0.0) - sc.xi0[1], refs.xi2.derivatives(0.0, 1)[1] - sc.xi_dot0[1]]
    sol = solve_ivp(error_system, (0.0, sc.duration), z0, method="Radau", t_eval=res.t, rtol=1e-11, atol=1e-13)
    assert np.max(np.abs(res.signals["e3"] - sol.y[0])) < 1e-7
    assert np.max(np.abs(res.signals["e2"] - sol.y[2])) < 1e-7
    assert np.max(np.abs(res.signals["e1"])) < 1e-9


def test_cascade_fails_on_a_vanishing_u1_ref_and_says_so():
    # u1_ref = exp(-t) vanishes: the (xi2, xi3) loop loses its gain and e3 stays.
    vanishing = labc.simulate(tracking("cascade", "exp(-t)", "0.0", xi0=(1.0, 0.0, 0.05),
                                       xi_dot0=(-1.0, 0.0, 0.0), duration=30.0))
    exciting = labc.simulate(tracking("cascade", "t**2/2", "0.0", xi0=(0.0, 0.0, 0.05), duration=30.0))
    assert vanishing.status == exciting.status == "completed"
    assert abs(vanishing.signals["e3"][-1]) > 0.5 * 0.05  # e3 kept most of its initial error
    assert abs(exciting.signals["e3"][-1]) < 1e-6
    unmet = [r for r in vanishing.metadata["requirements"] if not r["met"]]
    assert unmet and "persistently exciting" in unmet[0]["name"]
    assert any("not met" in n for n in vanishing.notes)
    assert all(r["met"] for r in exciting.metadata["requirements"])


def test_cascade_default_gains_place_the_labc_poles_at_u1_scale():
    sc = tracking("cascade", "t**2", "0.3*sin(t)")  # u1_ref = 2: u1_scale = 2
    c = sc.build_controller()
    q0, q1, q2, q3 = c.q
    W = 2.0
    frozen = np.poly1d([1, q3, q2, q1 * W ** 2, q0 * W ** 2])
    labc_poles = np.poly1d([1, GAINS["k21"], GAINS["k20"]]) * np.poly1d([1, GAINS["k31"], GAINS["k30"]])
    assert np.allclose(frozen.coeffs, labc_poles.coeffs)


def test_cascade_options_are_checked():
    with pytest.raises(ScenarioError, match=r"controllers\.cascade\.q9: unknown key"):
        tracking("cascade", "t**2", "0", controllers={"cascade": {"q9": 1.0}}).build_controller()
    with pytest.raises(ScenarioError, match=r"controllers\.cascade\.q0\.\.q3"):
        tracking("cascade", "t**2", "0", controllers={"cascade": {"q3": 0.01, "q2": 0.01}}).build_controller()
    with pytest.raises(ScenarioError, match=r"controllers\.cascad: not a registered controller; did you mean"):
        tracking("cascade", "t**2", "0", controllers={"cascad": {}})
    # The table of a controller the scenario does not run is checked too, when the file loads.
    with pytest.raises(ScenarioError, match=r"controllers\.flatness\.b5: unknown key"):
        tracking("labc", "t**2", "0", controllers={"flatness": {"b5": 1.0}})


# -- sigma ---------------------------------------------------------------------------------
def test_sigma_gains_place_the_poles_they_say():
    lam = 0.7
    p = (3.0, 7.0, 8.0, 4.0)
    g0, g1, g2, g3 = sigma_gains(lam, p)
    A = np.array([[0, 1, 0, 0], [-lam ** 2, 2 * lam, lam ** 2, 0], [0, 0, 0, 1], [-g0, -g1, -g2, -g3]])
    assert np.allclose(np.poly(A), [1.0, p[3], p[2], p[1], p[0]])


def test_sigma_on_s_zero_follows_the_closed_form():
    lam = 1.0  # sqrt(k10)
    x0 = [1.0, 0.05, 0.02, -lam * 1.0, 0.0, 0.0]  # xi1' = -lam xi1: s = 0 from the start
    data = {"name": "s", "task": "positioning", "controller": "sigma", "duration": 8.0,
            "initial": {"xi": x0[:3], "xi_dot": x0[3:]}, "gains": dict(GAINS),
            "simulation": {"rtol": 1e-11, "atol": 1e-14, "output_step": 0.05}}
    sc = scenario_from_dict(data, "s.toml")
    res = labc.simulate(sc)
    assert res.status == "completed"
    c = sc.build_controller()
    g0, g1, g2, g3 = c.g
    A = np.array([[0, 1, 0, 0], [-lam ** 2, 2 * lam, lam ** 2, 0], [0, 0, 0, 1], [-g0, -g1, -g2, -g3]])
    z0 = np.array([x0[2] / x0[0], (x0[5] - x0[3] * x0[2] / x0[0]) / x0[0], x0[1], x0[4]])
    t = res.t
    expected = np.array([expm(A * ti) @ z0 for ti in t])
    assert np.max(np.abs(res.signals["xi1"] - np.exp(-lam * t))) < 1e-9
    assert np.max(np.abs(res.signals["sigma_z"] - expected[:, 0])) < 1e-6
    assert np.max(np.abs(res.signals["xi2"] - expected[:, 2])) < 1e-8


def test_sigma_positions_the_paper_state_without_a_singularity():
    sc = labc.load_scenario("paper-positioning")
    data = sc.to_dict()
    data["controller"] = "sigma"
    res = labc.simulate(scenario_from_dict(data, "p.toml"))
    assert res.status == "completed"
    assert max(abs(res.signals[n][-1]) for n in ("xi1", "xi2", "xi3")) < 1e-9
    assert res.summary["converged"]


# -- every engine ----------------------------------------------------------------------------
@pytest.mark.parametrize("controller", ["flatness", "cascade"])
def test_baselines_run_on_the_sampled_and_batch_engines(controller):
    sc = tracking(controller, "t**2", "0.3*sin(t)", duration=6.0)
    continuous = labc.simulate(sc)
    sampled = labc.simulate(sc.with_simulation(sample_time=0.002))
    assert sampled.status == continuous.status == "completed"
    for name in ("e1", "e2", "e3"):  # a fine sample time approaches the continuous loop
        assert abs(sampled.signals[name][-1] - continuous.signals[name][-1]) < 5e-3
    loop = closed_loop(sc)
    x0 = loop.initial_state(0.0, np.array([sc.initial_state, [0.0, 0.1, 0.0, 0.0, 0.0, 0.0]]))
    batch = run_batch(loop, x0, (0.0, sc.duration), BatchOptions(step=0.005))
    assert list(batch.status) == ["completed", "completed"]
    final = np.array([continuous.signals[n][-1] for n in loop.state_names])
    assert np.max(np.abs(batch.final_state[0] - final)) < 1e-6


def test_cascade_with_xi2_derived_from_xi1_and_xi3_equals_xi2_given():
    # xi1_ref = t^2/2 (u1_ref = 1): xi2_ref = 0.3 sin t gives the admissible xi3_ref = 0.3 t - 0.3 sin t.
    given = labc.simulate(tracking("cascade", "t**2/2", "0.3*sin(t)", duration=6.0))
    data = tracking("cascade", "t**2/2", "0.3*sin(t)", duration=6.0).to_dict()
    data["reference"] = {"xi1": "t**2/2", "xi3": "0.3*t - 0.3*sin(t)"}
    derived = labc.simulate(scenario_from_dict(data, "derived.toml"))
    assert given.status == derived.status == "completed"
    for name in ("xi1", "xi2", "xi3", "u2"):
        assert np.max(np.abs(given.signals[name] - derived.signals[name])) < 1e-8, name


def test_sigma_refuses_an_unstable_pole_polynomial():
    data = {"name": "s", "task": "positioning", "controller": "sigma", "duration": 5.0,
            "initial": {"xi": [1.0, 0.0, 0.01]}, "gains": dict(GAINS),
            "controllers": {"sigma": {"p0": 10.0, "p1": 1.0, "p2": 1.0, "p3": 1.0}}}
    with pytest.raises(ScenarioError, match=r"controllers\.sigma\.p0\.\.p3: .* stable \(Hurwitz\)"):
        scenario_from_dict(data, "s.toml").build_controller()


def test_flatness_predicted_zeros_of_a_batch_are_each_members_and_exact():
    """u1's zeros for a batch equal each member's own, and match a 40-digit root of the closed form."""
    import mpmath

    data = {"name": "p", "task": "positioning", "controller": "flatness", "duration": 30.0,
            "initial": {"xi": [1.0, 0.0, 1e-3]}, "gains": dict(GAINS)}
    loop = closed_loop(scenario_from_dict(data, "p.toml"))
    rng = np.random.default_rng(3)
    chained = np.column_stack([rng.uniform(-1, 1, (12, 3)), rng.uniform(-0.5, 0.5, (12, 3))])
    x0 = loop.initial_state(0.0, chained)
    c = loop.controller
    together = c.denominator_trajectories(loop.references, 0.0, x0, 30.0).zeros()
    mpmath.mp.dps = 40
    a0, a1, a2, a3 = c.a
    A = mpmath.matrix([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [-a0, -a1, -a2, -a3]])
    checked = 0
    for i in range(len(x0)):
        assert c.denominator_trajectory(loop.references, 0.0, x0[i], 30.0).zeros() == together[i]
        e0 = mpmath.matrix([-x0[i, 0], -x0[i, 3], -x0[i, 6], -x0[i, 7]])  # xi1_ref = 0: e = -(xi1, xi1', u1, u1')
        for z in together[i]:
            root = mpmath.findroot(lambda t: (mpmath.expm(A * t) * e0)[2], z.time)
            assert abs(z.time - float(root)) < 1e-9
            checked += 1
    assert checked >= 6
