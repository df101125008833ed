"""The planar machines (the PPR arm with a passive joint, the hovercraft) against physics derived here.

Truth used here, written in this file from first principles (never the plants' formulas):

* the PPR arm's Lagrangian, built in SymPy from the positions of its three bodies (the
  carriage m1 moving along x only, the carriage m2 at the joint (x, y), the link's centre of
  mass at (x + l cos theta, y + l sin theta)) and the link's rotation; the Euler-Lagrange
  equations with generalised forces (F1, F2, 0), solved for the accelerations;
* the hovercraft's Newton-Euler equations: the resultant force over the mass, the moment
  about the centre of mass (of the lateral force applied at (x, y) - d e, or a torque)
  over the inertia;
* the chained coordinates as SymPy expressions of x(t), y(t), theta(t) (the definition
  xi1 = x + lam (cos theta - 1), xi2 = tan theta, xi3 = y + lam sin theta), differentiated
  by SymPy;
* kinetic energies and the power of each force (force dotted with the velocity of the
  point it is applied at), written here;
* SciPy's solve_ivp integrating those equations, and finite differences.

The one labc function used as truth is ``zero_order_hold_step``, the closed-form flow of
the chained form under held inputs, itself checked against the chained form typed from
the paper in ``test_plant.py``.
"""

from __future__ import annotations

import math
import tomllib
from types import SimpleNamespace

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

import labc
from labc.plants import Hovercraft, PPRManipulator, zero_order_hold_step
from tests.conftest import SMALL_TRACKING

#: Parameter sets: the defaults and corners (a point-mass link, where lam = l; a massless
#: carriage; a short heavy link whose centre of percussion lies far beyond its centre of mass).
PPR_PARAMS = [
    {},
    {"m1": 0.3, "m2": 2.0, "m3": 1.7, "I3": 0.0, "l": 0.5},
    {"m1": 0.0, "m2": 0.4, "m3": 0.2, "I3": 0.05, "l": 1.3},
    {"m1": 4.0, "m2": 0.1, "m3": 3.0, "I3": 0.8, "l": 0.05},
]
#: Hovercraft parameter sets: torque steering (d = 0) and lateral thrusters (d > 0).
HOVER_PARAMS = [
    {},
    {"m": 3.0, "J": 2.0, "d": 0.0},
    {"m": 5.0, "J": 0.7, "d": 0.3},
    {"m": 0.8, "J": 0.05, "d": 1.2},
]
RTOL = 1e-12


def _ids(params):
    return [",".join(f"{k}={v}" for k, v in p.items()) or "defaults" for p in params]


def assert_close(actual, desired, rtol=RTOL, what=""):
    """Equal to ``rtol`` relative to the size of ``desired`` (its largest entry, so that zeros compare too)."""
    actual, desired = np.asarray(actual, dtype=float), np.asarray(desired, dtype=float)
    assert actual.shape == desired.shape, (what, actual.shape, desired.shape)
    scale = max(1.0, float(np.max(np.abs(desired))))
    np.testing.assert_allclose(actual, desired, rtol=rtol, atol=rtol * scale, err_msg=what)


# ---------------------------------------------------------------------------
# Independent truth: the symbolic derivations (once per module)
# ---------------------------------------------------------------------------

t = sp.Symbol("t", real=True)
Xf, Yf, THf = (sp.Function(name, real=True)(t) for name in ("x", "y", "theta"))
QF = (Xf, Yf, THf)
#: Plain symbols standing for the state (q, q') and the accelerations q''.
QS = sp.symbols("x y theta", real=True)
VS = sp.symbols("x_d y_d theta_d", real=True)
AS = sp.symbols("x_dd y_dd theta_dd", real=True)
LAM = sp.Symbol("lam", real=True)


def plain(expr):
    """An expression in x(t), y(t), theta(t) and their derivatives, in the plain symbols (q, q', q'')."""
    expr = sp.sympify(expr)
    for order, syms in ((2, AS), (1, VS)):
        expr = expr.subs({f.diff(t, order): s for f, s in zip(QF, syms)})
    return expr.subs(dict(zip(QF, QS)))


def vector_function(args, exprs):
    """Lambdify a list of scalar expressions into f(*args) -> array (..., len(exprs)), broadcasting constants."""
    fs = [sp.lambdify(args, e, "numpy") for e in exprs]

    def f(*values):
        cols = [np.asarray(g(*values), dtype=float) for g in fs]
        shape = np.broadcast_shapes(*(c.shape for c in cols))
        return np.stack([np.broadcast_to(c, shape) for c in cols], axis=-1)

    return f


def chained_coordinates(lam):
    """(xi1, xi2, xi3) as functions of t: the definition of the chained coordinates, typed here."""
    return (Xf + lam * (sp.cos(THf) - 1), sp.tan(THf), Yf + lam * sp.sin(THf))


def lateral_acceleration_of_point(lam):
    """n . P'' with P = (x, y) + lam e, e = (cos theta, sin theta), n = (-sin theta, cos theta)."""
    P = sp.Matrix([Xf + lam * sp.cos(THf), Yf + lam * sp.sin(THf)])
    n = sp.Matrix([-sp.sin(THf), sp.cos(THf)])
    return n.dot(P.diff(t, 2))


_S, _C = sp.symbols("s c", real=True)


def is_zero(expr) -> bool:
    """Exact zero test of a trigonometric rational expression in theta (and polynomial in everything else).

    With s = sin theta, c = cos theta, tan theta = s / c the expression is a quotient of
    polynomials; it is zero on the circle s^2 + c^2 = 1 exactly when the numerator's remainder
    by s^2 + c^2 - 1 (as a polynomial in s) is zero, and the denominator's is not. Much faster
    than ``sp.simplify`` on the PPR arm's solved accelerations (about 0.1 s instead of 10 s).
    """
    th = QS[2]
    expr = plain(expr).subs(sp.tan(th), _S / _C).subs({sp.sin(th): _S, sp.cos(th): _C})
    assert th not in expr.free_symbols, expr  # only sin, cos, tan of theta appear
    num, den = sp.fraction(sp.together(expr))
    circle = _S ** 2 + _C ** 2 - 1
    assert sp.expand(sp.rem(sp.expand(den), circle, _S)) != 0, "the expression is 0/0"
    return sp.expand(sp.rem(sp.expand(num), circle, _S)) == 0


@pytest.fixture(scope="module")
def chained_map():
    """The chained coordinates, their first and second time derivatives, in plain symbols; lambdified with lam."""
    xi = chained_coordinates(LAM)
    xi_d = [e.diff(t) for e in xi]
    xi_dd = [e.diff(t, 2) for e in xi]
    state = (*QS, *VS)
    return SimpleNamespace(
        xi=xi, xi_d=xi_d, xi_dd=xi_dd,
        positions=vector_function((state, LAM), [plain(e) for e in xi]),
        velocities=vector_function((state, LAM), [plain(e) for e in xi_d]),
        # chained inputs (u1, u2) = (xi1'', xi2'') of a state and its accelerations
        inputs=vector_function((state, AS, LAM), [plain(xi_dd[0]), plain(xi_dd[1])]),
    )


@pytest.fixture(scope="module")
def ppr_truth():
    """The PPR arm by Lagrange: T from the bodies' positions, Euler-Lagrange equations, accelerations solved."""
    m1, m2, m3, l = sp.symbols("m1 m2 m3 l", positive=True)
    I3 = sp.Symbol("I3", nonnegative=True)
    F1, F2 = sp.symbols("F1 F2", real=True)
    th = THf
    bodies = [
        (m1, sp.Matrix([Xf, 0])),  # carriage 1: joint 1 moves it along x only
        (m2, sp.Matrix([Xf, Yf])),  # carriage 2 carries the passive joint at (x, y)
        (m3, sp.Matrix([Xf + l * sp.cos(th), Yf + l * sp.sin(th)])),  # the link's centre of mass
    ]
    T = sum(m * p.diff(t).dot(p.diff(t)) / 2 for m, p in bodies) + I3 * th.diff(t) ** 2 / 2
    # Generalised forces by virtual work: joint 1 pushes carriage 1 along x (against the ground), joint 2
    # pushes carriage 2 along y and carriage 1 back (along y, where carriage 1 cannot move), the passive
    # joint transmits no moment: Q_i = F1 d(p1_x)/dq_i + F2 (d(p2_y)/dq_i - d(p1_y)/dq_i).
    p1, p2 = bodies[0][1], bodies[1][1]
    Q = [F1 * p1[0].diff(q) + F2 * (p2[1].diff(q) - p1[1].diff(q)) for q in QF]
    assert Q == [F1, F2, 0]
    lagrange = [sp.diff(T.diff(q.diff(t)), t) - T.diff(q) for q in QF]
    eqs = [plain(lhs - f) for lhs, f in zip(lagrange, Q)]
    A, b = sp.linear_eq_to_matrix(eqs, AS)
    acc = A.LUsolve(b)
    params = (m1, m2, m3, I3, l)
    state, forces = (*QS, *VS), (F1, F2)
    T_plain = plain(T)
    power = F1 * VS[0] + F2 * VS[1]  # the passive joint does no work
    # dT/dt along any motion, from the chain rule, with the accelerations left free
    dTdt = sum(T_plain.diff(q) * v for q, v in zip(QS, VS)) + sum(T_plain.diff(v) * a for v, a in zip(VS, AS))
    return SimpleNamespace(
        T=T, lagrange=lagrange, params=params, lam=(I3 + m3 * l ** 2) / (m3 * l), acc=acc,
        accelerations=vector_function((state, forces, params), list(acc)),
        kinetic=sp.lambdify((state, params), T_plain, "numpy"),
        power=sp.lambdify((state, forces), power, "numpy"),
        dTdt=sp.lambdify((state, AS, params), dTdt, "numpy"),
    )


def _hovercraft_newton_euler(lateral: bool):
    """Accelerations and input power of the hovercraft by Newton-Euler; ``lateral``: F_lat at d behind the CoM."""
    m, J, d = sp.symbols("m J d", positive=True)
    F, G = sp.symbols("F G", real=True)  # G: the torque tau, or the lateral force F_lat
    th, w = QS[2], VS[2]
    e = sp.Matrix([sp.cos(th), sp.sin(th)])
    n = sp.Matrix([-sp.sin(th), sp.cos(th)])
    v = sp.Matrix([VS[0], VS[1]])
    if lateral:
        r = -d * e  # where F_lat acts, from the centre of mass
        f_lat = G * n
        force = F * e + f_lat
        moment = r[0] * f_lat[1] - r[1] * f_lat[0]  # the surge force through the CoM has none
        v_at_r = v + w * sp.Matrix([-r[1], r[0]])  # v + omega k x r
        power = F * e.dot(v) + f_lat.dot(v_at_r)
    else:
        force, moment = F * e, G
        power = F * e.dot(v) + G * w
    acc = [force[0] / m, force[1] / m, moment / J]
    return m, J, d, F, G, acc, power


@pytest.fixture(scope="module")
def hover_truth():
    """Newton-Euler for both steering kinds, lambdified with the parameters (m, J, d)."""
    out = {}
    state = (*QS, *VS)
    for lateral in (False, True):
        m, J, d, F, G, acc, power = _hovercraft_newton_euler(lateral)
        params = (m, J, d)
        T = m * (VS[0] ** 2 + VS[1] ** 2) / 2 + J * VS[2] ** 2 / 2
        dTdt = sum(T.diff(vv) * a for vv, a in zip(VS, AS))  # T has no q in it
        out[lateral] = SimpleNamespace(
            symbols=(m, J, d, F, G), acc_exprs=acc, lam=J / (m * d) if lateral else sp.Integer(0),
            accelerations=vector_function((state, (F, G), params), acc),
            kinetic=sp.lambdify((state, params), T, "numpy"),
            power=sp.lambdify((state, (F, G), params), power, "numpy"),
            dTdt=sp.lambdify((state, AS, params), dTdt, "numpy"),
        )
    return out


# -- the machines and their truth, one interface -------------------------------------------


def ppr_case(truth, params):
    """A PPR arm and this file's truth for it, as functions of state arrays (..., 6) and input arrays (..., 2)."""
    plant = PPRManipulator(**params)
    p = (plant.m1, plant.m2, plant.m3, plant.I3, plant.l)
    return SimpleNamespace(
        plant=plant,
        acc=lambda x, u: truth.accelerations(np.moveaxis(x, -1, 0), np.moveaxis(u, -1, 0), p),
        kinetic=lambda x: truth.kinetic(np.moveaxis(x, -1, 0), p),
        power=lambda x, u: truth.power(np.moveaxis(x, -1, 0), np.moveaxis(u, -1, 0)),
        dTdt=lambda x, a: truth.dTdt(np.moveaxis(x, -1, 0), np.moveaxis(a, -1, 0), p),
        lam=float(truth.lam.subs(dict(zip(truth.params, p)))),
        force_scale=np.array([3.0, 3.0]),
    )


def hover_case(truth, params):
    """A hovercraft and this file's truth for it (torque or lateral-thruster equations, by its d)."""
    plant = Hovercraft(**params)
    tr = truth[plant.d > 0]
    p = (plant.m, plant.J, plant.d)
    m, J, d = tr.symbols[:3]
    return SimpleNamespace(
        plant=plant,
        acc=lambda x, u: tr.accelerations(np.moveaxis(x, -1, 0), np.moveaxis(u, -1, 0), p),
        kinetic=lambda x: tr.kinetic(np.moveaxis(x, -1, 0), p),
        power=lambda x, u: tr.power(np.moveaxis(x, -1, 0), np.moveaxis(u, -1, 0), p),
        dTdt=lambda x, a: tr.dTdt(np.moveaxis(x, -1, 0), np.moveaxis(a, -1, 0), p),
        lam=float(tr.lam.subs({m: plant.m, J: plant.J, d: plant.d})),
        # the steering input scaled so that it turns the body at about 1 rad/s^2
        force_scale=np.array([2.0 * plant.m, plant.J / plant.d if plant.d > 0 else plant.J]),
    )


CASES = [("ppr", p) for p in PPR_PARAMS] + [("hovercraft", p) for p in HOVER_PARAMS]
CASE_IDS = [f"ppr[{i}]" for i in _ids(PPR_PARAMS)] + [f"hovercraft[{i}]" for i in _ids(HOVER_PARAMS)]


@pytest.fixture(params=CASES, ids=CASE_IDS)
def case(request, ppr_truth, hover_truth):
    kind, params = request.param
    return ppr_case(ppr_truth, params) if kind == "ppr" else hover_case(hover_truth, params)


def random_states(rng, n, theta_max=1.5):
    """States with |theta| < theta_max < pi/2 and velocities of order one (some large)."""
    x = np.empty((n, 6))
    x[:, 0:2] = rng.normal(scale=2.0, size=(n, 2))
    x[:, 2] = rng.uniform(-theta_max, theta_max, size=n)
    x[:, 3:6] = rng.normal(scale=1.5, size=(n, 3))
    return x


# ---------------------------------------------------------------------------
# 1. Forward dynamics: rhs against Lagrange / Newton-Euler
# ---------------------------------------------------------------------------


def test_rhs_matches_independent_equations_of_motion(case):
    """The plant's rhs is (q', q'') with q'' from the equations derived here, batched and for one state."""
    rng = np.random.default_rng(11)
    x = random_states(rng, 400)
    u = rng.normal(size=(400, 2)) * case.force_scale
    expected = np.concatenate([x[:, 3:6], case.acc(x, u)], axis=-1)
    assert_close(case.plant.rhs(0.0, x, u), expected, what="batched rhs")
    assert_close(case.plant.rhs(0.0, x[7], u[7]), expected[7], what="rhs of one state")


def test_ppr_mass_matrix_is_the_hessian_of_the_lagrangian(ppr_truth):
    """PPRManipulator.mass_matrix = d^2 T / dq' dq' of the kinetic energy built from the bodies' positions."""
    T = plain(ppr_truth.T)
    H = sp.hessian(T, VS)
    rng = np.random.default_rng(3)
    for params in PPR_PARAMS:
        plant = PPRManipulator(**params)
        p = (plant.m1, plant.m2, plant.m3, plant.I3, plant.l)
        Hf = sp.lambdify((QS[2], ppr_truth.params), H, "numpy")
        for th in rng.uniform(-1.5, 1.5, size=5):
            assert_close(plant.mass_matrix(th), np.array(Hf(th, p), dtype=float), what=f"M({th}) {params}")


# ---------------------------------------------------------------------------
# 2. The chained-form map
# ---------------------------------------------------------------------------


def test_chained_residual_is_the_lateral_acceleration_of_the_point(chained_map):
    """Geometry alone: cos(theta) (xi3'' - tan(theta) xi1'') = n . P'' for P = (x, y) + lam e, any motion.

    So xi3'' = xi2 xi1'' (the chained form's third equation) holds exactly when P has no
    acceleration across the heading, whatever the machine.
    """
    xi1_dd, _, xi3_dd = chained_map.xi_dd
    residual = xi3_dd - sp.tan(THf) * xi1_dd
    assert is_zero(sp.cos(THf) * residual - lateral_acceleration_of_point(LAM))
    # and the identity is not vacuous: for another point (lam + 1) it fails
    assert not is_zero(sp.cos(THf) * residual - lateral_acceleration_of_point(LAM + 1))


def test_ppr_passive_joint_equation_is_the_chained_constraint(ppr_truth, chained_map):
    """The passive joint's Euler-Lagrange equation is m3 l cos(theta) (xi3'' - tan(theta) xi1'') at
    lam = (I3 + m3 l^2) / (m3 l), identically in x(t), y(t), theta(t): where it holds (always, the
    joint is free), the chained residual vanishes. Checked also with the solved accelerations put in."""
    m3, l = ppr_truth.params[2], ppr_truth.params[4]
    lam = ppr_truth.lam
    xi1_dd, _, xi3_dd = (e.subs(LAM, lam) for e in chained_map.xi_dd)
    residual = xi3_dd - sp.tan(THf) * xi1_dd
    passive = ppr_truth.lagrange[2]  # its generalised force is zero
    assert is_zero(m3 * l * sp.cos(THf) * residual - passive)
    # the residual under the machine's own accelerations (any forces) is zero
    on_motion = dict(zip(AS, ppr_truth.acc))
    assert is_zero(plain(residual).subs(on_motion))
    # not vacuous: the centre of mass of the link (lam = l) is pushed sideways
    xi1_dd, _, xi3_dd = (e.subs(LAM, l) for e in chained_map.xi_dd)
    assert not is_zero(plain(xi3_dd - sp.tan(THf) * xi1_dd).subs(on_motion))


def test_hovercraft_chained_point_has_no_lateral_acceleration(hover_truth, chained_map):
    """Newton-Euler: P at lam = J / (m d) ahead of the CoM (the CoM for a torque) has n . P'' = 0 under any
    inputs; so the chained residual xi3'' - tan(theta) xi1'' vanishes on every motion."""
    for lateral, tr in hover_truth.items():
        onto = dict(zip(AS, tr.acc_exprs))
        assert is_zero(plain(lateral_acceleration_of_point(tr.lam)).subs(onto)), lateral
        xi1_dd, _, xi3_dd = (e.subs(LAM, tr.lam) for e in chained_map.xi_dd)
        assert is_zero(plain(xi3_dd - sp.tan(THf) * xi1_dd).subs(onto)), lateral
    # with thrusters, the centre of mass is not such a point (the lateral force pushes it sideways)
    tr = hover_truth[True]
    assert not is_zero(plain(lateral_acceleration_of_point(0)).subs(dict(zip(AS, tr.acc_exprs))))


def test_chained_point_distance(case):
    """lam of the plant = the distance derived here: (I3 + m3 l^2)/(m3 l), J/(m d), or 0 for a torque."""
    assert case.plant.lam == pytest.approx(case.lam, rel=1e-14, abs=0.0)


def test_to_chained_matches_symbolic_coordinates_and_derivatives(case, chained_map):
    """to_chained = (xi, d xi/dt) with xi typed here and its derivative taken by SymPy."""
    rng = np.random.default_rng(5)
    x = random_states(rng, 300)
    xi = case.plant.to_chained(x)
    cols = np.moveaxis(x, -1, 0)
    assert_close(xi[:, :3], chained_map.positions(cols, case.lam), what="positions")
    assert_close(xi[:, 3:], chained_map.velocities(cols, case.lam), what="velocities")
    assert_close(case.plant.to_chained(x[3]), xi[3], what="one state")


def test_to_chained_velocities_are_finite_differences_along_a_trajectory(case):
    """Along a simulated motion (smooth forces), the velocities of to_chained equal the 5-point central
    differences of its positions (error ~ h^4 xi^(5) + integration error / h, both far below 1e-7)."""
    plant = case.plant
    s = case.force_scale

    def forces(tt):
        return s * np.array([0.8 * np.sin(1.3 * tt) + 0.2, 0.6 * np.cos(2.1 * tt)])

    def near_border(tt, x):  # stop well inside |theta| < pi/2, where tan theta stays moderate
        return 1.2 - abs(x[2])

    near_border.terminal = True
    x0 = np.array([0.3, -0.2, 0.4, 0.5, -0.3, 0.8])
    sol = solve_ivp(lambda tt, x: plant.rhs(tt, x, forces(tt)), (0.0, 1.5), x0, method="DOP853",
                    rtol=1e-13, atol=1e-13, dense_output=True, events=near_border)
    assert sol.success and sol.t[-1] > 0.6
    h = 1e-3
    times = np.linspace(0.1, sol.t[-1] - 0.1, 9)
    xi = {k: plant.to_chained(sol.sol(times + k * h).T) for k in (-2, -1, 1, 2)}
    fd = (xi[-2][:, :3] - 8 * xi[-1][:, :3] + 8 * xi[1][:, :3] - xi[2][:, :3]) / (12 * h)
    np.testing.assert_allclose(plant.to_chained(sol.sol(times).T)[:, 3:], fd, rtol=0, atol=1e-7)


# ---------------------------------------------------------------------------
# 3. Inverses, the input maps and the chained form reached by the machine
# ---------------------------------------------------------------------------


def test_from_chained_inverts_to_chained(case):
    """from_chained(to_chained(x)) = x for |theta| < pi/2 (up to 1.55 rad, where tan theta = 48)."""
    rng = np.random.default_rng(7)
    x = random_states(rng, 500, theta_max=1.55)
    assert_close(case.plant.from_chained(case.plant.to_chained(x)), x, rtol=1e-11)
    xi = rng.normal(scale=2.0, size=(200, 6))  # and the other way round, on any chained state
    assert_close(case.plant.to_chained(case.plant.from_chained(xi)), xi, rtol=1e-11)


def test_input_maps_are_inverse_and_agree_with_the_independent_dynamics(case, chained_map):
    """inputs_to_chained(x, inputs_from_chained(x, v)) = v; and the forces of inputs_from_chained, put into
    the equations derived here, give (xi1'', xi2'') = v and xi3'' = xi2 xi1'' (SymPy's second derivatives)."""
    plant = case.plant
    rng = np.random.default_rng(9)
    x = random_states(rng, 400)
    v = rng.normal(scale=2.0, size=(400, 2))
    u = plant.inputs_from_chained(x, v)
    assert_close(plant.inputs_to_chained(x, u), v, rtol=1e-11, what="inputs_to_chained o inputs_from_chained")
    acc = case.acc(x, u)  # the machine's motion under u, by the physics of this file
    cols, acc_cols = np.moveaxis(x, -1, 0), np.moveaxis(acc, -1, 0)
    assert_close(chained_map.inputs(cols, acc_cols, case.lam), v, rtol=1e-11, what="(xi1'', xi2'')")
    xi1_dd, xi3_dd = (sp.lambdify(((*QS, *VS), AS, LAM), plain(chained_map.xi_dd[i]), "numpy") for i in (0, 2))
    assert_close(xi3_dd(cols, acc_cols, case.lam), np.tan(x[:, 2]) * xi1_dd(cols, acc_cols, case.lam),
                 rtol=1e-11, what="xi3'' = xi2 xi1''")


def _closed_loop_case(case, x0, v, horizon):
    """Integrate the machine (equations of this file) under F(t) = inputs_from_chained(x(t), v)."""
    plant = case.plant

    def rhs(tt, x):
        return np.concatenate([x[3:6], case.acc(x, plant.inputs_from_chained(x, v))])

    sol = solve_ivp(rhs, (0.0, horizon), x0, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    assert sol.success
    return sol


@pytest.mark.parametrize("v", [(0.7, -0.4), (-1.2, 0.9)])
def test_machine_under_inputs_from_chained_follows_the_chained_flow(case, chained_map, v):
    """The machine driven continuously by inputs_from_chained(x(t), v) moves so that its chained
    coordinates (computed here from x(t)) follow the exact polynomial flow of xi'' = (u1, u2, xi2 u1)."""
    v = np.array(v)
    x0 = np.array([0.2, -0.5, 0.3, 0.4, 0.1, -0.6])
    horizon = 1.5
    sol = _closed_loop_case(case, x0, v, horizon)
    times = np.linspace(0.0, horizon, 16)
    xs = sol.sol(times).T
    assert np.max(np.abs(xs[:, 2])) < 1.3
    cols = np.moveaxis(xs, -1, 0)
    xi = np.concatenate([chained_map.positions(cols, case.lam), chained_map.velocities(cols, case.lam)], axis=-1)
    xi0 = xi[0]
    flow = np.stack([zero_order_hold_step(xi0, v[0], v[1], h) for h in times])
    np.testing.assert_allclose(xi, flow, rtol=0, atol=1e-8)
    # and the motion is not trivial: the chained state moved by order one
    assert np.max(np.abs(flow[-1] - flow[0])) > 0.5


# ---------------------------------------------------------------------------
# 4. Energy
# ---------------------------------------------------------------------------


def test_kinetic_energy_method_matches_the_bodies(case):
    """kinetic_energy = the sum of the bodies' translational and rotational energies written here."""
    rng = np.random.default_rng(13)
    x = random_states(rng, 300)
    assert_close(case.plant.kinetic_energy(x), case.kinetic(x))


def test_unforced_machine_keeps_its_kinetic_energy(case):
    """No force, no work: T (this file's expression) stays constant along the plant's own unforced motion.
    The motion is a genuine one (theta turns, the body or carriages move)."""
    plant = case.plant
    x0 = np.array([0.1, 0.2, -0.3, 0.7, -0.4, 1.1])
    sol = solve_ivp(lambda tt, x: plant.rhs(tt, x, np.zeros(2)), (0.0, 1.0), x0, method="DOP853",
                    rtol=1e-13, atol=1e-13)
    assert sol.success
    T = case.kinetic(sol.y.T)
    np.testing.assert_allclose(T, T[0], rtol=1e-10, atol=0)
    assert abs(sol.y[2, -1] - sol.y[2, 0]) > 0.1


def test_work_energy_theorem_pointwise(case):
    """dT/dt (chain rule on this file's T, with the plant's accelerations) = the inputs' power written here:
    F1 x' + F2 y' for the PPR (no work at the passive joint); F v_surge + tau theta', or
    F_lat times the lateral velocity of its point of application, for the hovercraft."""
    rng = np.random.default_rng(17)
    x = random_states(rng, 400)
    u = rng.normal(size=(400, 2)) * case.force_scale
    dTdt = case.dTdt(x, case.plant.accelerations(x, u))
    assert_close(dTdt, case.power(x, u))


def test_work_energy_theorem_along_a_forced_motion(case):
    """T(t) - T(0) = the work of the inputs, integrated with the motion (an extra state W' = power)."""
    plant = case.plant
    s = case.force_scale

    def forces(tt):
        return s * np.array([np.cos(1.7 * tt), 0.5 - np.sin(0.9 * tt)])

    def rhs(tt, z):
        u = forces(tt)
        return np.concatenate([plant.rhs(tt, z[:6], u), [case.power(z[:6], u)]])

    z0 = np.array([0.0, 0.1, 0.2, -0.3, 0.5, 0.4, 0.0])
    sol = solve_ivp(rhs, (0.0, 1.2), z0, method="DOP853", rtol=1e-13, atol=1e-13)
    assert sol.success
    T = case.kinetic(sol.y[:6].T)
    np.testing.assert_allclose(T - T[0], sol.y[6], rtol=0, atol=1e-10 * max(1.0, np.max(T)))
    assert np.max(np.abs(sol.y[6])) > 0.1  # the forces did work


# ---------------------------------------------------------------------------
# 5. Validity and parameter checks
# ---------------------------------------------------------------------------


def test_validity_margin_is_theta_max_minus_abs_theta(case):
    rng = np.random.default_rng(19)
    x = random_states(rng, 41)
    x[:, 2] = np.linspace(-1.56, 1.56, 41)  # on both sides of theta_max = 1.5 (two beyond), and across zero
    margin = case.plant.validity_margin(x)
    np.testing.assert_array_equal(margin, case.plant.theta_max - np.abs(x[:, 2]))
    assert np.sum(margin < 0) == 2 and np.sum(margin > 0) == 39
    plant = type(case.plant)(theta_max=0.9)
    assert plant.validity_margin(np.array([0, 0, -0.4, 0, 0, 0])) == pytest.approx(0.5, abs=1e-15)


@pytest.mark.parametrize("cls, name, value", [
    (PPRManipulator, "m3", 0.0), (PPRManipulator, "m3", -0.5), (PPRManipulator, "m3", math.nan),
    (PPRManipulator, "l", 0.0), (PPRManipulator, "l", -0.2), (PPRManipulator, "l", math.inf),
    (PPRManipulator, "m1", -1.0), (PPRManipulator, "m2", -1.0), (PPRManipulator, "I3", -0.01),
    (PPRManipulator, "theta_max", 0.0), (PPRManipulator, "theta_max", -0.3),
    (PPRManipulator, "theta_max", math.pi / 2), (PPRManipulator, "theta_max", 2.0),
    (PPRManipulator, "theta_max", math.nan),
    (Hovercraft, "m", 0.0), (Hovercraft, "J", -1.0), (Hovercraft, "d", -0.1),
    (Hovercraft, "theta_max", math.pi / 2), (Hovercraft, "theta_max", 0.0),
])
def test_bad_parameters_raise_naming_the_key(cls, name, value):
    """A bad physical parameter is refused with a ValueError that names it as a scenario key, plant.<name>."""
    with pytest.raises(ValueError, match=rf"plant\.{name}\b"):
        cls(**{name: value})


def test_ppr_refuses_exactly_the_singular_arm(ppr_truth):
    """det of the Lagrangian's mass matrix vanishes (at theta = 0, inside the region) only for m2 = I3 = 0;
    that arm is refused, naming both keys, and the neighbouring ones (m2 or I3 positive) run with finite,
    correct accelerations at theta = 0."""
    m1, m2, m3, I3, l = ppr_truth.params
    det = sp.hessian(plain(ppr_truth.T), VS).det()
    assert sp.expand(det.subs({m2: 0, I3: 0, QS[2]: 0})) == 0
    # with I3 > 0 or m2 > 0 the determinant is a sum of positive terms (cos^2 + sin^2 = 1 used)
    assert is_zero(det - (I3 * (m1 + m2 + m3) * (m2 + m3)
                          + m3 * l ** 2 * (m2 * (m1 + m2 + m3) + m1 * m3 * sp.sin(QS[2]) ** 2)))
    with pytest.raises(ValueError, match=r"plant\.m2 = 0 with plant\.I3 = 0"):
        PPRManipulator(m2=0.0, I3=0.0)
    x, u = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0]), np.array([1.0, 1.0])
    for params in ({"m2": 0.0, "I3": 0.01}, {"m2": 0.05, "I3": 0.0}):
        case = ppr_case(ppr_truth, params)
        acc = case.plant.accelerations(x, u)
        assert np.all(np.isfinite(acc))
        assert_close(acc, case.acc(x, u), what=str(params))


def test_allowed_corner_parameters_build():
    """Zero masses of the carriages, a point-mass link, a torque-steered hovercraft are legitimate."""
    assert PPRManipulator(m1=0.0, m2=0.0, I3=0.01).lam > 0
    assert PPRManipulator(m1=0.0, m2=0.05, I3=0.0).lam == pytest.approx(0.2, rel=1e-15)
    assert PPRManipulator(I3=0.0, l=0.3).lam == pytest.approx(0.3, rel=1e-15)
    assert Hovercraft(d=0.0).lam == 0.0
    assert Hovercraft(theta_max=1.57).theta_max == 1.57


# ---------------------------------------------------------------------------
# 6. Registry
# ---------------------------------------------------------------------------


def test_plants_are_registered_and_build_from_a_scenario():
    """labc.PLANTS has both kinds; a scenario's [plant] table builds them with its parameters."""
    assert labc.PLANTS["ppr"] is PPRManipulator
    assert labc.PLANTS["hovercraft"] is Hovercraft
    assert PPRManipulator.kind == "ppr" and Hovercraft.kind == "hovercraft"
    assert Hovercraft(d=0.0).input_names == ("F", "tau")
    assert Hovercraft(d=0.5).input_names == ("F", "F_lat")
    data = tomllib.loads(SMALL_TRACKING)
    data["plant"] = {"kind": "ppr", "m3": 0.7, "l": 0.3, "theta_max": 1.2}
    plant = labc.scenario_from_dict(data).build_plant()
    assert isinstance(plant, PPRManipulator) and (plant.m3, plant.l, plant.theta_max) == (0.7, 0.3, 1.2)
    data["plant"] = {"kind": "hovercraft", "m": 4.0, "d": 0.25}
    plant = labc.scenario_from_dict(data).build_plant()
    assert isinstance(plant, Hovercraft) and (plant.m, plant.d) == (4.0, 0.25)
