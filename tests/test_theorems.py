"""Theorems 1 and 2 of the paper, checked on simulated closed loops.

Truth used here (never labc.analysis):

* hand-derived closed-form solutions of e'' + k1 e' + k0 e = 0 (eqs (19), (21), (34))
  for real distinct, repeated and complex poles;
* a SymPy derivation, written here, of xi2_ez = N/D (eq 13) and of its total time
  derivative along the closed-loop vector field (to get e2'(0) = xi2_ez'(0) - xi2'(0));
* the corrected cascade equation for e3 (eq 24 with the sign slips fixed), derived here:

      e3'' = xi3_ref'' - xi3'' = xi3_ref'' - xi2 u1,   u1 = D,  N = xi2_ez D,
      xi2 = xi2_ez - e2   =>   xi2 u1 = N - e2 D = xi3_ref'' + k31 e3' + k30 e3 - e2 u1
      =>   e3'' + k31 e3' + k30 e3 = e2 u1          (e2 = xi2_ez - xi2, eq (21))

  integrated with a second integrator (Radau) driven by the closed-form e2 and u1 = D;
* a root finder (brentq) on the closed-form D for the singularity time.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

import labc

# ---------------------------------------------------------------------------
# Independent truth
# ---------------------------------------------------------------------------


def free_response(k0: float, k1: float, a: float, b: float, t):
    """Closed-form solution of e'' + k1 e' + k0 e = 0, e(0) = a, e'(0) = b.

    Returns (e, e_dot) at the times t.  Written from the characteristic equation
    s^2 + k1 s + k0 = 0 for the three pole configurations.
    """
    t = np.asarray(t, dtype=float)
    disc = k1 * k1 - 4.0 * k0
    if disc > 0:  # real distinct poles s1 != s2
        r = math.sqrt(disc)
        s1, s2 = (-k1 + r) / 2.0, (-k1 - r) / 2.0
        c1 = (b - s2 * a) / (s1 - s2)
        c2 = (s1 * a - b) / (s1 - s2)
        e = c1 * np.exp(s1 * t) + c2 * np.exp(s2 * t)
        ed = c1 * s1 * np.exp(s1 * t) + c2 * s2 * np.exp(s2 * t)
    elif disc == 0:  # repeated pole s
        s = -k1 / 2.0
        c = b - s * a
        e = (a + c * t) * np.exp(s * t)
        ed = (c + s * (a + c * t)) * np.exp(s * t)
    else:  # complex pair sigma +- i omega
        sig, om = -k1 / 2.0, math.sqrt(-disc) / 2.0
        B = (b - sig * a) / om
        ex = np.exp(sig * t)
        e = ex * (a * np.cos(om * t) + B * np.sin(om * t))
        ed = sig * e + ex * om * (-a * np.sin(om * t) + B * np.cos(om * t))
    return e, ed


def pole_kind(k0: float, k1: float) -> str:
    disc = k1 * k1 - 4.0 * k0
    return "real" if disc > 0 else ("repeated" if disc == 0 else "complex")


_t = sp.Symbol("t", real=True)
_X = sp.symbols("x1 x2 x3 v1 v2 v3", real=True)
_U2 = sp.Symbol("U2", real=True)


def sympy_sacrificed(r1: sp.Expr, r3: sp.Expr, g: dict):
    """Return lambdified (D, N, z, z') of (t, x1, x2, x3, v1, v2, v3), own derivation.

    z = N/D (eq 13).  u1 is taken from the least-squares formula (14) and simplified
    symbolically; the total derivative uses xi1'' = u1, xi2'' = U2, xi3'' = xi2 u1.
    """
    x1, x2, x3, v1, v2, v3 = _X
    k = {name: sp.nsimplify(val) for name, val in g.items()}
    e1, e1d = r1 - x1, sp.diff(r1, _t) - v1
    e3, e3d = r3 - x3, sp.diff(r3, _t) - v3
    D = sp.diff(r1, _t, 2) + k["k11"] * e1d + k["k10"] * e1
    N = sp.diff(r3, _t, 2) + k["k31"] * e3d + k["k30"] * e3
    z = N / D
    Dp, Np = sp.symbols("Dp Np", real=True, nonzero=True)  # placeholders: (17)-(18) algebra
    u1 = sp.cancel((Dp + (Np / Dp) * Np) / (1 + (Np / Dp) ** 2)).subs({Dp: D, Np: N})
    assert sp.expand(u1 - D) == 0  # eqs (17)-(18)
    field = {x1: v1, x2: v2, x3: v3, v1: u1, v2: _U2, v3: x2 * u1}

    def ddt(expr):
        return sp.diff(expr, _t) + sum(sp.diff(expr, s) * field[s] for s in _X)

    zd = ddt(z)
    assert _U2 not in zd.free_symbols
    args = (_t, *_X)
    return tuple(sp.lambdify(args, ex, "numpy") for ex in (D, N, z, zd))


def scenario(controller, xi, xi_dot, gains, duration, reference=None, **sim):
    settings = {"method": "DOP853", "rtol": 1e-11, "atol": 1e-13, "output_step": 0.05}
    settings.update(sim)
    data = {
        "name": "test",
        "controller": controller,
        "duration": duration,
        "initial": {"xi": list(xi), "xi_dot": list(xi_dot)},
        "gains": gains,
        "simulation": settings,
    }
    if reference is not None:
        data["reference"] = reference
    return labc.scenario_from_dict(data)


# ---------------------------------------------------------------------------
# Theorem 1: trajectory tracking
# ---------------------------------------------------------------------------

XI0 = (1.1, 0.0, 0.05)
XID0 = (0.0, 0.1, 0.0)
R1_TEXT = "0.5*t**2 + 1"
R1_SYM = sp.Rational(1, 2) * _t**2 + 1

TRACKING_CASES = [
    pytest.param(  # e1 real distinct (-1, -2), e2 complex, xi3 reference given
        dict(k10=2.0, k11=3.0, k20=5.0, k21=2.0, k30=9.0, k31=6.0),
        {"xi1": R1_TEXT, "xi3": "0.1*t**2 + 0.2*sin(t)"},
        sp.Rational(1, 10) * _t**2 + sp.Rational(1, 5) * sp.sin(_t),
        ("real", "complex"),
        id="e1-real-e2-complex",
    ),
    pytest.param(  # e1 repeated (-1, -1), e2 real distinct (-2, -3)
        dict(k10=1.0, k11=2.0, k20=6.0, k21=5.0, k30=6.0, k31=5.0),
        {"xi1": R1_TEXT, "xi3": "0.1*t**2 + 0.2*sin(t)"},
        sp.Rational(1, 10) * _t**2 + sp.Rational(1, 5) * sp.sin(_t),
        ("repeated", "real"),
        id="e1-repeated-e2-real",
    ),
    pytest.param(  # e1 complex (-1 +- i sqrt 3), e2 repeated (-2), xi3 built admissibly from xi2
        dict(k10=4.0, k11=2.0, k20=4.0, k21=4.0, k30=9.0, k31=6.0),
        {"xi1": R1_TEXT, "xi2": "0.2 + 0.1*sin(t)", "xi3_initial": [0.05, 0.1]},
        None,  # xi3_ref = 0.05 + 0.1 t + double integral of xi2_ref * xi1_ref''
        ("complex", "repeated"),
        id="e1-complex-e2-repeated-admissible",
    ),
]


def _admissible_r3(xi2_ref: sp.Expr, r1: sp.Expr, c0, c1) -> sp.Expr:
    s, u = sp.symbols("s u", real=True)
    acc = sp.integrate((xi2_ref * sp.diff(r1, _t, 2)).subs(_t, u), (u, 0, s))
    return sp.nsimplify(c0) + sp.nsimplify(c1) * _t + sp.integrate(acc, (s, 0, _t))


@pytest.mark.parametrize("gains, reference, r3_sym, kinds", TRACKING_CASES)
def test_theorem1_tracking_error_dynamics(gains, reference, r3_sym, kinds):
    if r3_sym is None:
        r3_sym = _admissible_r3(sp.Rational(1, 5) + sp.sin(_t) / 10, R1_SYM, *reference["xi3_initial"])
    duration = 10.0
    res = labc.simulate(scenario("tracking", XI0, XID0, gains, duration, reference))
    assert res.status == "completed"
    s = res.signals
    t = s["t"]
    assert t[-1] == pytest.approx(duration)
    k10, k11, k20, k21, k30, k31 = (gains[k] for k in ("k10", "k11", "k20", "k21", "k30", "k31"))
    assert (pole_kind(k10, k11), pole_kind(k20, k21)) == kinds

    # --- e1: closed form of (19) ---
    f_r1 = [sp.lambdify(_t, sp.diff(R1_SYM, _t, n)) for n in range(3)]
    a1 = f_r1[0](0.0) - XI0[0]
    b1 = f_r1[1](0.0) - XID0[0]
    e1, e1d = free_response(k10, k11, a1, b1, t)
    assert np.max(np.abs(s["e1"] - e1)) <= 1e-7

    # D = xi1_ref'' + k11 e1' + k10 e1 stays away from zero (closed form on a dense grid and output)
    dense = np.linspace(0.0, duration, 5001)
    e1_dense, e1d_dense = free_response(k10, k11, a1, b1, dense)
    D_dense = f_r1[2](dense) + k11 * e1d_dense + k10 * e1_dense
    assert np.min(D_dense) > 0.1
    assert np.min(s["D"]) > 0.1
    D_closed = f_r1[2](t) + k11 * e1d + k10 * e1
    assert np.max(np.abs(s["D"] - D_closed)) <= 1e-7
    assert np.max(np.abs(s["u1"] - D_closed)) <= 1e-7

    # --- e2 = xi2_ez - xi2: closed form of (21), initial values from own SymPy derivation ---
    _, _, zf, zdf = sympy_sacrificed(R1_SYM, r3_sym, gains)
    x0 = (*XI0, *XID0)
    z0, zd0 = float(zf(0.0, *x0)), float(zdf(0.0, *x0))
    assert z0 == pytest.approx(s["xi2_ez"][0], rel=1e-12)
    a2, b2 = z0 - XI0[1], zd0 - XID0[1]
    e2, _ = free_response(k20, k21, a2, b2, t)
    e2_sim = s["xi2_ez"] - s["xi2"]
    assert np.max(np.abs(e2_sim - e2)) <= 1e-7
    assert np.max(np.abs(e2)) > 1e-2  # the check is not vacuous

    # --- e3: corrected (24), e3'' + k31 e3' + k30 e3 = e2 u1, second integrator ---
    f_r3 = [sp.lambdify(_t, sp.diff(r3_sym, _t, n)) for n in range(2)]
    a3 = f_r3[0](0.0) - XI0[2]
    b3 = f_r3[1](0.0) - XID0[2]

    def forcing(tt):
        e1_, e1d_ = free_response(k10, k11, a1, b1, tt)
        e2_, _ = free_response(k20, k21, a2, b2, tt)
        return float(e2_ * (f_r1[2](tt) + k11 * e1d_ + k10 * e1_))

    def e3_rhs(tt, y, sign):
        return [y[1], -k31 * y[1] - k30 * y[0] + sign * forcing(tt)]

    sol = solve_ivp(e3_rhs, (0.0, duration), [a3, b3], method="Radau", t_eval=t, rtol=1e-12, atol=1e-14,
                    args=(1.0,))
    assert sol.success
    scale = np.max(np.abs(sol.y[0]))
    assert np.max(np.abs(s["e3"] - sol.y[0])) <= 1e-6 * scale
    # e3 from the simulation also matches the error definition (4) on my own reference
    assert np.max(np.abs(s["e3"] - (f_r3[0](t) - s["xi3"]))) <= 1e-12 * max(1.0, np.max(np.abs(s["xi3"])))
    # the driving term matters: the literal sign of the typo'd (24) (forcing -e2 u1) does not fit
    wrong = solve_ivp(e3_rhs, (0.0, duration), [a3, b3], method="Radau", t_eval=t, rtol=1e-10, atol=1e-12,
                      args=(-1.0,))
    assert np.max(np.abs(s["e3"] - wrong.y[0])) > 1e3 * 1e-6 * scale


# ---------------------------------------------------------------------------
# Theorem 2: positioning, single real e1 mode so that D = -e1'' keeps its sign
# ---------------------------------------------------------------------------

POSITIONING_CASES = [
    # e1 poles -0.5, -1 (real); xi1'(0) = -0.5 xi1(0) excites only the slow mode.
    # e2 poles -2 (repeated), e3 poles -2, -3: faster than e1 (Remark 6).
    pytest.param((1.0, 0.0, 1e-3), (-0.5, 0.0, 0.0), dict(k10=0.5, k11=1.5, k20=4.0, k21=4.0, k30=6.0, k31=5.0),
                 -0.5, id="paper-xi0"),
    # e1 poles -0.4, -0.6; e2 complex -1 +- i; e3 repeated -2; D < 0 throughout.
    pytest.param((-2.0, 0.3, 0.5), (0.8, 0.0, 0.0), dict(k10=0.24, k11=1.0, k20=2.0, k21=2.0, k30=4.0, k31=4.0),
                 -0.4, id="negative-xi1"),
]


@pytest.mark.parametrize("xi0, xid0, gains, lam", POSITIONING_CASES)
def test_theorem2_positioning_converges_without_crossing(xi0, xid0, gains, lam):
    duration = 25.0
    res = labc.simulate(scenario("positioning", xi0, xid0, gains, duration))
    s = res.signals
    t = s["t"]
    # D -> 0 together with N/D -> 0 is convergence, not a singularity
    assert res.status == "completed"
    assert res.singularity is None
    assert t[-1] == pytest.approx(duration)
    k10, k11, k20, k21 = gains["k10"], gains["k11"], gains["k20"], gains["k21"]
    # e1 = -xi1 is the single mode e1(0) exp(lam t)
    a1, b1 = -xi0[0], -xid0[0]
    assert b1 == pytest.approx(lam * a1)
    assert lam ** 2 + k11 * lam + k10 == pytest.approx(0.0, abs=1e-15)
    e1, e1d = free_response(k10, k11, a1, b1, t)
    assert np.allclose(e1, a1 * np.exp(lam * t), rtol=1e-12, atol=1e-15)
    assert np.max(np.abs(s["e1"] - e1)) <= 1e-7
    assert np.allclose(s["e1"], -s["xi1"], rtol=0, atol=0)
    # D = k11 e1' + k10 e1 = -e1'' keeps the sign of D(0) and decays to zero
    D = k11 * e1d + k10 * e1
    sign = np.sign(D[0])
    assert np.all(np.sign(s["D"]) == sign)
    assert np.max(np.abs(s["D"] - D)) <= 1e-9
    assert abs(s["D"][-1]) < 1e-4 * abs(s["D"][0])
    # e2 = xi2_ez - xi2 obeys (34), initial derivative from own SymPy derivation
    _, _, zf, zdf = sympy_sacrificed(sp.Integer(0), sp.Integer(0), gains)
    x0 = (*xi0, *xid0)
    a2, b2 = float(zf(0.0, *x0)) - xi0[1], float(zdf(0.0, *x0)) - xid0[1]
    e2, _ = free_response(k20, k21, a2, b2, t)
    assert np.max(np.abs((s["xi2_ez"] - s["xi2"]) - e2)) <= 1e-7
    # xi -> 0 and xi2_ez -> 0 (Theorem 2)
    for name, x in (("xi1", xi0[0]), ("xi2", max(abs(xi0[1]), 1e-2)), ("xi3", xi0[2])):
        assert abs(s[name][-1]) < 1e-3 * abs(x), name
    assert abs(s["xi2_ez"][-1]) < 1e-6 * max(1.0, np.max(np.abs(s["xi2_ez"])))
    for name in ("xi1_dot", "xi2_dot", "xi3_dot"):
        assert abs(s[name][-1]) < 1e-3, name


# ---------------------------------------------------------------------------
# Singularity of the paper's positioning test
# ---------------------------------------------------------------------------

PAPER_POS_GAINS = dict(k10=0.15, k11=0.15, k20=0.45, k21=0.45, k30=0.95, k31=0.95)


def _first_zero_of_D(k10, k11, a, b, horizon=20.0):
    def D(tt):
        e, ed = free_response(k10, k11, a, b, tt)
        return float(k11 * ed + k10 * e)

    grid = np.linspace(0.0, horizon, 20001)
    vals = np.array([D(x) for x in grid])
    idx = np.nonzero(np.sign(vals[1:]) != np.sign(vals[:-1]))[0][0]
    return brentq(D, grid[idx], grid[idx + 1], xtol=1e-15, rtol=1e-15)


def test_paper_positioning_is_singular_at_closed_form_zero_of_D():
    res = labc.simulate(scenario("positioning", (1.0, 0.0, 1e-3), (0.0, 0.0, 0.0), PAPER_POS_GAINS, 150.0))
    assert res.status == "singular"
    sing = res.singularity
    assert sing is not None
    # positioning: e1 = -xi1, so e1(0) = -1, e1'(0) = 0, D = k11 e1' + k10 e1
    t_star = _first_zero_of_D(0.15, 0.15, -1.0, 0.0)
    assert 1.0 < t_star < 10.0
    assert abs(sing.time - t_star) <= 1e-6
    assert sing.detected_at <= sing.time + 1e-9
    assert abs(sing.detected_at - t_star) < 1e-2
    assert res.signals["t"][-1] <= sing.time + 1e-9
    # N does not vanish at the crossing (far above its error there) while D nearly does
    assert sing.details["verdict"] == "singular"
    assert abs(sing.N) > 1e3 * sing.details["N_error"]
    assert abs(sing.N) > abs(sing.D)
    msg = sing.message
    assert isinstance(msg, str) and "\n" not in msg and msg.strip()
    found = {float(x) for x in re.findall(r"\d+\.\d{4}(?!\d)", msg)}
    candidates = {round(t_star, 4), math.floor(t_star * 1e4) / 1e4, math.ceil(t_star * 1e4) / 1e4}
    assert found & candidates, (msg, t_star)


def test_removable_crossing_is_not_singular():
    """D crosses zero but N = c D identically (xi3 = c xi1, xi2 = c, k3* = k1*): N/D = c is bounded."""
    c = 0.7
    g = dict(k10=0.15, k11=0.15, k20=0.45, k21=0.45, k30=0.15, k31=0.15)
    res = labc.simulate(scenario("positioning", (1.0, c, c), (0.0, 0.0, 0.0), g, 8.0))
    t_star = _first_zero_of_D(0.15, 0.15, -1.0, 0.0)
    s = res.signals
    assert s["t"][-1] > t_star  # the horizon contains the zero of D
    assert np.min(s["D"]) < 0 < np.max(s["D"])  # D does change sign
    assert res.status == "completed"
    assert res.singularity is None
    assert np.allclose(s["xi2_ez"], c, rtol=0, atol=1e-8)
    assert np.allclose(s["xi3"], c * s["xi1"], rtol=0, atol=1e-9)
