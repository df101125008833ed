"""The LABC law (eqs (13), (14), (16), positioning (29)-(31)) against an own SymPy derivation.

Truth used here:

* a SymPy derivation written in this file: D, N, z = N/D, u1 from the least-squares
  formula (14) simplified symbolically, and the total time derivatives z', z'' along the
  closed-loop vector field xi1'' = u1, xi2'' = u2 (a free symbol), xi3'' = xi2 u1;
* finite differences of z along a closed loop integrated by an RK4 written here;
* the paper's formulas typed by hand from the paper text.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

import labc
from labc.controllers import Gains, labc_control, sacrificed_variable

t_s = sp.Symbol("t", real=True)
X_S = sp.symbols("x1 x2 x3 v1 v2 v3", real=True)
K_S = sp.symbols("k10 k11 k20 k21 k30 k31", positive=True)
U2_S = sp.Symbol("U2", real=True)
GAIN_ORDER = ("k10", "k11", "k20", "k21", "k30", "k31")

GAIN_SETS = [
    Gains(0.72, 0.72, 0.55, 0.55, 0.90, 0.90),  # paper sec 3.1
    Gains(0.15, 0.15, 0.45, 0.45, 0.95, 0.95),  # paper sec 3.2
    Gains(2.0, 3.0, 5.0, 2.0, 9.0, 6.0),
    Gains(1.3, 0.4, 7.0, 4.5, 2.2, 3.1),
]

REFERENCES = {
    "tracking": (
        1 + t_s / 2 + sp.Rational(3, 10) * t_s**2 + sp.Rational(1, 5) * sp.sin(sp.Rational(13, 10) * t_s),
        sp.Rational(1, 10) * t_s**2 + sp.Rational(1, 5) * sp.sin(t_s) + sp.Rational(1, 20) * sp.cos(2 * t_s)
        + sp.exp(-t_s / 3),
    ),
    "positioning": (sp.Integer(0), sp.Integer(0)),
}


class Derivation:
    """Own symbolic derivation of the closed loop for one pair of references."""

    def __init__(self, r1: sp.Expr, r3: sp.Expr):
        x1, x2, x3, v1, v2, v3 = X_S
        k10, k11, k20, k21, k30, k31 = K_S
        e1, e1d = r1 - x1, sp.diff(r1, t_s) - v1
        e3, e3d = r3 - x3, sp.diff(r3, t_s) - v3
        D = sp.diff(r1, t_s, 2) + k11 * e1d + k10 * e1
        N = sp.diff(r3, t_s, 2) + k31 * e3d + k30 * e3
        z = N / D  # eq (13)
        # eq (14) with xi2_ez = N/D substituted, simplified as in (17)-(18); the algebra is done
        # on placeholder symbols for D and N (cancelling the full expressions is very slow)
        Dp, Np = sp.symbols("Dp Np", real=True, nonzero=True)
        u1_ls = (Dp + (Np / Dp) * Np) / (1 + (Np / Dp) ** 2)
        u1 = sp.cancel(u1_ls).subs({Dp: D, Np: N})
        self.u1_minus_D = sp.expand(u1 - D)
        field = {x1: v1, x2: v2, x3: v3, v1: u1, v2: U2_S, v3: x2 * u1}

        def ddt(expr):
            return sp.diff(expr, t_s) + sum(sp.diff(expr, s) * field[s] for s in X_S)

        zd = ddt(z)
        zdd = ddt(zd)
        self.zd_free = zd.free_symbols
        self.zdd_free = zdd.free_symbols
        args = (t_s, *X_S, *K_S)
        self.f = {name: sp.lambdify(args, ex, "numpy") for name, ex in
                  (("D", D), ("N", N), ("z", z), ("zd", zd), ("zdd", zdd), ("u1", u1))}
        self.ref = [
            [sp.lambdify(t_s, sp.diff(r, t_s, n), "numpy") for n in range(5)] for r in (r1, r3)
        ]

    def eval(self, name, t, state, g: Gains):
        state = np.asarray(state, dtype=float)
        k = [getattr(g, n) for n in GAIN_ORDER]
        out = self.f[name](t, *np.moveaxis(state, -1, 0), *k)
        return np.broadcast_to(np.asarray(out, dtype=float), np.broadcast_shapes(np.shape(t), state.shape[:-1]))

    def refs(self, t):
        t = np.asarray(t, dtype=float)
        return tuple(np.stack([np.broadcast_to(np.asarray(f(t), dtype=float), t.shape) for f in fs]) for fs in self.ref)

    def u2(self, t, state, g: Gains):
        state = np.asarray(state, dtype=float)
        z, zd, zdd = (self.eval(n, t, state, g) for n in ("z", "zd", "zdd"))
        return zdd + g.k21 * (zd - state[..., 4]) + g.k20 * (z - state[..., 1])  # eq (16)

    def closed_loop_rhs(self, t, y, g: Gains):
        u1 = self.eval("u1", t, y, g)
        u2 = self.u2(t, y, g)
        return np.array([y[3], y[4], y[5], u1, u2, y[1] * u1])


@pytest.fixture(scope="module")
def derivations():
    return {name: Derivation(*refs) for name, refs in REFERENCES.items()}


def random_states(rng, n, deriv, kind, g, t):
    """States (n, 6) with |D| >= 0.2 at the given times."""
    out = []
    while len(out) < n:
        x = rng.uniform(-1.5, 1.5, size=6)
        ti = t[len(out)]
        if abs(float(deriv.eval("D", ti, x, g))) >= 0.2:
            out.append(x)
    return np.array(out)


# ---------------------------------------------------------------------------
# 4. Exact derivatives of the sacrificed variable
# ---------------------------------------------------------------------------


def test_own_derivation_structure(derivations):
    for d in derivations.values():
        assert d.u1_minus_D == 0  # (17)-(18): least squares gives u1 = D
        assert U2_S not in d.zd_free and U2_S not in d.zdd_free  # u2 is never needed
        assert X_S[4] not in d.zd_free  # z' does not depend on xi2'
    tr = derivations["tracking"]
    assert X_S[1] in tr.zd_free  # z' depends on xi2 (through xi3'' = xi2 u1)
    assert X_S[4] in tr.zdd_free  # z'' depends on xi2'


@pytest.mark.parametrize("kind", ["tracking", "positioning"])
@pytest.mark.parametrize("g", GAIN_SETS, ids=lambda g: f"k10={g.k10},k30={g.k30}")
def test_xi2_ez_derivatives_match_sympy(derivations, kind, g):
    d = derivations[kind]
    rng = np.random.default_rng(100 + 2 * GAIN_SETS.index(g) + (kind == "tracking"))
    n = 40
    t = rng.uniform(0.0, 6.0, size=n)
    states = random_states(rng, n, d, kind, g, t)
    r1, r3 = d.refs(t)
    out = labc_control(states, r1, r3, g)
    for field, name in (("D", "D"), ("N", "N"), ("xi2_ez", "z"), ("xi2_ez_dot", "zd"), ("xi2_ez_ddot", "zdd")):
        want = d.eval(name, t, states, g)
        got = getattr(out, field)
        assert got.shape == (n,)
        scale = np.max(np.abs(want))
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-13 * scale, err_msg=f"{kind} {field}")
    # one evaluation per state as well (no batch)
    for i in range(0, n, 13):
        o = labc_control(states[i], r1[:, i], r3[:, i], g)
        assert float(o.xi2_ez_ddot) == pytest.approx(float(d.eval("zdd", t[i], states[i], g)), rel=1e-9)


def rk4(f, t0, y0, h, steps):
    ys, y, t = [np.array(y0, dtype=float)], np.array(y0, dtype=float), t0
    for _ in range(steps):
        k1 = f(t, y)
        k2 = f(t + h / 2, y + h / 2 * k1)
        k3 = f(t + h / 2, y + h / 2 * k2)
        k4 = f(t + h, y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t = t + h
        ys.append(y)
    return ys


@pytest.mark.parametrize("kind", ["tracking", "positioning"])
@pytest.mark.parametrize("g", [GAIN_SETS[0], GAIN_SETS[3]], ids=["paper-tracking-gains", "mixed-gains"])
def test_xi2_ez_derivatives_match_finite_differences(derivations, kind, g):
    d = derivations[kind]
    rng = np.random.default_rng(7 if kind == "tracking" else 11)
    h = 2e-3
    for _ in range(3):
        t0 = float(rng.uniform(0.0, 5.0))
        x0 = random_states(rng, 1, d, kind, g, [t0])[0]
        f = lambda t, y: d.closed_loop_rhs(t, y, g)  # noqa: E731
        fwd = rk4(f, t0, x0, h, 2)
        bwd = rk4(f, t0, x0, -h, 2)
        traj = [bwd[2], bwd[1], x0, fwd[1], fwd[2]]
        times = [t0 - 2 * h, t0 - h, t0, t0 + h, t0 + 2 * h]
        z = np.array([float(d.eval("z", ti, yi, g)) for ti, yi in zip(times, traj)])
        zd_fd = (z[0] - 8 * z[1] + 8 * z[3] - z[4]) / (12 * h)
        zdd_fd = (-z[0] + 16 * z[1] - 30 * z[2] + 16 * z[3] - z[4]) / (12 * h * h)
        r1, r3 = d.refs(t0)
        out = labc_control(x0, r1, r3, g)
        assert float(out.xi2_ez) == pytest.approx(z[2], rel=1e-12)
        assert float(out.xi2_ez_dot) == pytest.approx(zd_fd, rel=1e-7, abs=1e-9)
        assert float(out.xi2_ez_ddot) == pytest.approx(zdd_fd, rel=1e-6, abs=1e-8)


# ---------------------------------------------------------------------------
# 5. u1 = D, positioning = tracking with zero references, batches, eq (16)
# ---------------------------------------------------------------------------


def test_u1_equals_D_and_hand_formulas(derivations):
    d = derivations["tracking"]
    rng = np.random.default_rng(3)
    for g in GAIN_SETS:
        t = rng.uniform(0.0, 6.0, size=50)
        states = random_states(rng, 50, d, "tracking", g, t)
        r1, r3 = d.refs(t)
        out = labc_control(states, r1, r3, g)
        x1, x2, x3, v1, v2, v3 = states.T
        e1, e1d = r1[0] - x1, r1[1] - v1
        e3, e3d = r3[0] - x3, r3[1] - v3
        D = r1[2] + g.k11 * e1d + g.k10 * e1
        N = r3[2] + g.k31 * e3d + g.k30 * e3
        np.testing.assert_allclose(out.D, D, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(out.N, N, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(out.xi2_ez, N / D, rtol=1e-14)
        np.testing.assert_allclose(out.u1, out.D, rtol=1e-13, atol=0)
        # eq (14) literally, evaluated here in floating point
        z = N / D
        np.testing.assert_allclose(out.u1, (D + z * N) / (1 + z * z), rtol=1e-13)
        # eq (16) by hand from the returned fields and from the own derivation
        u2_fields = out.xi2_ez_ddot + g.k21 * (out.xi2_ez_dot - v2) + g.k20 * (out.xi2_ez - x2)
        np.testing.assert_allclose(out.u2, u2_fields, rtol=1e-13, atol=1e-13)
        u2_own = d.u2(t, states, g)
        np.testing.assert_allclose(out.u2, u2_own, rtol=1e-9, atol=1e-13 * np.max(np.abs(u2_own)))


def test_positioning_law_is_tracking_with_zero_references():
    rng = np.random.default_rng(5)
    zero = np.zeros(5)
    for g in GAIN_SETS:
        states = rng.uniform(-2.0, 2.0, size=(30, 6))
        x1, x2, x3, v1, v2, v3 = states.T
        out = labc_control(states, zero, zero, g)
        # eqs (29)-(30) with e1 = -xi1, e3 = -xi3
        D = -g.k11 * v1 - g.k10 * x1
        N = -g.k31 * v3 - g.k30 * x3
        np.testing.assert_allclose(out.D, D, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(out.N, N, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(out.u1, D, rtol=1e-13)
        # same as a tracking evaluation whose reference table is zero at a nonzero time
        ref0 = labc.references.Constant(0.0).derivatives(np.full(30, 3.7), 4)
        out2 = labc_control(states, ref0, ref0, g)
        for field in ("u1", "u2", "D", "N", "xi2_ez", "xi2_ez_dot", "xi2_ez_ddot"):
            np.testing.assert_array_equal(getattr(out, field), getattr(out2, field))


def test_positioning_scenario_equals_tracking_scenario_with_zero_references():
    common = {
        "duration": 3.0,
        "initial": {"xi": [1.0, 0.0, 1e-3], "xi_dot": [-0.5, 0.0, 0.0]},
        "gains": dict(k10=0.5, k11=1.5, k20=4.0, k21=4.0, k30=6.0, k31=5.0),
        "simulation": {"method": "DOP853", "rtol": 1e-11, "atol": 1e-13, "output_step": 0.05},
    }
    pos = labc.simulate(labc.scenario_from_dict({"name": "p", "controller": "positioning", **common}))
    trk = labc.simulate(labc.scenario_from_dict(
        {"name": "q", "controller": "tracking", "reference": {"xi1": "0", "xi2": "0", "xi3": "0"}, **common}))
    assert pos.status == trk.status == "completed"
    np.testing.assert_array_equal(pos["t"], trk["t"])
    for name in ("xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot", "xi2_ez", "D", "N", "u1", "u2"):
        np.testing.assert_allclose(pos[name], trk[name], rtol=1e-10, atol=1e-13, err_msg=name)


def test_batch_equals_loop_of_single_evaluations(derivations):
    d = derivations["tracking"]
    g = GAIN_SETS[2]
    rng = np.random.default_rng(9)
    B = 17
    t = rng.uniform(0.0, 6.0, size=B)
    states = rng.uniform(-1.5, 1.5, size=(B, 6))
    r1, r3 = d.refs(t)
    batch = labc_control(states, r1, r3, g)
    fields = ("u1", "u2", "D", "N", "xi2_ez", "xi2_ez_dot", "xi2_ez_ddot")
    for i in range(B):
        single = labc_control(states[i], r1[:, i], r3[:, i], g)
        for f in fields:
            assert np.shape(getattr(single, f)) == ()
            np.testing.assert_allclose(getattr(batch, f)[i], getattr(single, f), rtol=1e-14, atol=0)
    # 2-D batch with one reference (shape (5,)) broadcast over all states
    states2 = rng.uniform(-1.5, 1.5, size=(3, 4, 6))
    r1s, r3s = d.refs(2.5)
    b2 = labc_control(states2, r1s, r3s, g)
    sv = sacrificed_variable(states2, r1s, r3s, g)
    for f in fields:
        assert getattr(b2, f).shape == (3, 4)
    for i in range(3):
        for j in range(4):
            single = labc_control(states2[i, j], r1s, r3s, g)
            for f in fields:
                np.testing.assert_allclose(getattr(b2, f)[i, j], getattr(single, f), rtol=1e-14, atol=0)
    for f in ("u1", "D", "N", "xi2_ez", "xi2_ez_dot", "xi2_ez_ddot"):
        np.testing.assert_array_equal(getattr(sv, f), getattr(b2, f))
