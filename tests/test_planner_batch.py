"""The batched rest-to-rest planner equals the member-by-member algorithm bit for bit.

The reference below is a copy of the per-member planner that ``plan_rest_to_rest`` replaced
(numpy.polynomial, one member and one candidate excursion at a time), kept here only as the
independent truth: every coefficient of xi1, xi2, xi3, every excursion and epsilon, each
feasibility decision and each error must be the same, compared as bytes (so -0.0 != 0.0 and
NaN == NaN of the same payload).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.polynomial.polynomial as npoly
import pytest

from labc.analysis.study import sample_initial_states, study_settings
from labc.plants.chained_form import ChainedForm
from labc.references import planner
from labc.references.planner import (EXCURSION_FACTORS, MIN_EPSILON, PLAN_EPSILON_FRACTION, TruncatedPolynomial,
                                     plan_rest_to_rest)
from labc.scenario import load_scenario

# --- the per-member reference (the former implementation, verbatim in its arithmetic) ------------


def _ref_P(T: float, power: int) -> np.ndarray:
    return npoly.polypow([T, -1.0], power)


def _ref_integral(c: np.ndarray, T: float) -> float:
    return float(npoly.polyval(T, npoly.polyint(c)))


def _ref_plan_one(x: np.ndarray, v: np.ndarray, T: float, A: float) -> tuple[np.ndarray, ...] | None:
    P5, P3 = _ref_P(T, 5), _ref_P(T, 3)
    c0 = x[0] / T**5
    c1 = (v[0] + 5.0 * x[0] / T) / T**5
    b_max = (2 * T / 7) ** 2 * (5 * T / 7) ** 5
    r1 = npoly.polyadd(npoly.polymul(P5, [c0, c1]), npoly.polymul(P5, [0.0, 0.0, A / b_max]))
    w = npoly.polyder(r1, 2)
    d0 = x[1] / T**3
    d1 = (v[1] + 3.0 * x[1] / T) / T**3
    q_p = npoly.polymul(P3, [d0, d1])
    phi2, phi3 = npoly.polymul(P3, [0, 0, 1.0]), npoly.polymul(P3, [0, 0, 0, 1.0])
    weight = [T, -1.0]

    def functionals(q: np.ndarray) -> tuple[float, float]:
        f = npoly.polymul(q, w)
        return _ref_integral(f, T), _ref_integral(npoly.polymul(weight, f), T)

    i_p, j_p = functionals(q_p)
    i2, j2 = functionals(phi2)
    i3, j3 = functionals(phi3)
    matrix = np.array([[i2, i3], [j2, j3]])
    rhs = np.array([-v[2] - i_p, -x[2] - v[2] * T - j_p])
    scale = np.abs(matrix).max()
    if scale == 0.0:
        if np.abs(rhs).max() > 0.0:
            return None
        d2 = d3 = 0.0
    else:
        if np.linalg.cond(matrix) > 1e12:
            return None
        d2, d3 = np.linalg.solve(matrix, rhs)
    q = npoly.polyadd(q_p, npoly.polyadd(d2 * phi2, d3 * phi3))
    r3 = npoly.polyadd([x[2], v[2]], npoly.polyint(npoly.polymul(q, w), 2))
    return r1, q, r3


def reference_plan(xi0: Any, xi_dot0: Any, horizon: float, excursion: float | None = None) -> dict[str, Any]:
    """The former per-member ``plan_rest_to_rest``: its coefficients, excursions and epsilons."""
    T = float(horizon)
    x_all = np.asarray(xi0, dtype=float)
    v_all = np.asarray(xi_dot0, dtype=float)
    batch = np.broadcast_shapes(x_all.shape, v_all.shape)[:-1]
    x_all = np.broadcast_to(x_all, batch + (3,)).reshape(-1, 3)
    v_all = np.broadcast_to(v_all, batch + (3,)).reshape(-1, 3)
    grid = np.linspace(0.0, 1.0, 401)
    coeffs: list[list[np.ndarray]] = [[], [], []]
    chosen, eps = [], []
    for x, v in zip(x_all, v_all):
        scale = np.sqrt(abs(x[2]) + T * abs(v[2]))
        amplitudes = [excursion] if excursion is not None else [f * scale for f in EXCURSION_FACTORS]
        best = None
        for A in amplitudes:
            plan = _ref_plan_one(x, v * T, 1.0, float(A))
            if plan is None:
                continue
            cost = max(abs(float(A)), float(np.abs(npoly.polyval(grid, plan[1])).max()))
            if best is None or cost < best[0] * (1 - 1e-9):
                best = (cost, float(A), plan)
        if best is None:
            raise ValueError(
                f"no rest-to-rest plan from xi = {x.tolist()}, xi_dot = {v.tolist()} with excursion = {excursion}; "
                "leave plan.excursion unset (automatic) or give a non-zero one"
            )
        _, A, plan = best
        for store, c in zip(coeffs, plan):
            store.append(c)
        chosen.append(A)
        peak_u1 = float(np.abs(npoly.polyval(grid, npoly.polyder(plan[0], 2))).max()) / T**2
        eps.append(max(PLAN_EPSILON_FRACTION * peak_u1, MIN_EPSILON))

    def stack(items: list[np.ndarray]) -> np.ndarray:
        width = max(len(c) for c in items)
        out = np.zeros((len(items), width))
        for i, c in enumerate(items):
            out[i, : len(c)] = c
        return out.reshape(batch + (width,))

    refs = [TruncatedPolynomial(stack(c), T, scale=T) for c in coeffs]
    return {"xi1": refs[0].coefficients, "xi2": refs[1].coefficients, "xi3": refs[2].coefficients,
            "excursion": np.array(chosen).reshape(batch), "epsilon": np.array(eps).reshape(batch)}


# --- comparison ---------------------------------------------------------------------------------


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def outcome(fn: Any, *args: Any) -> Any:
    """The plan's arrays, or the type and message of what it raised."""
    try:
        got = fn(*args)
    except Exception as err:  # noqa: BLE001 - the exception itself is what is compared
        return (type(err), str(err))
    if isinstance(got, dict):
        return got
    return {"xi1": got.xi1.coefficients, "xi2": got.xi2.coefficients, "xi3": got.xi3.coefficients,
            "excursion": got.excursion, "epsilon": got.epsilon}


def assert_identical(*args: Any) -> None:
    want = outcome(reference_plan, *args)
    got = outcome(plan_rest_to_rest, *args)
    if isinstance(want, tuple) or isinstance(got, tuple):
        assert got == want
        return
    for key in ("xi1", "xi2", "xi3", "excursion", "epsilon"):
        assert same_bits(got[key], want[key]), key


@pytest.fixture(scope="module")
def study_states() -> tuple[np.ndarray, float]:
    settings = study_settings(load_scenario("study-positioning"))
    return sample_initial_states(settings, 300, 20240611), settings.plan_horizon


# --- the study's states ------------------------------------------------------------------------


def test_batch_of_study_states_equals_member_by_member(study_states):
    states, T = study_states
    assert_identical(states[:, :3], states[:, 3:], T)


def test_batch_through_the_chained_form_equals_member_by_member(study_states):
    states, T = study_states
    got = ChainedForm.plan_rest_to_rest(states[:100, :3], states[:100, 3:], T)
    want = reference_plan(states[:100, :3], states[:100, 3:], T)
    assert same_bits(got.xi1.coefficients, want["xi1"]) and same_bits(got.xi3.coefficients, want["xi3"])
    assert same_bits(got.epsilon, want["epsilon"])


def test_each_member_alone_equals_its_row_of_the_batch(study_states):
    states, T = study_states
    batch = plan_rest_to_rest(states[:, :3], states[:, 3:], T)
    for i in range(0, len(states), 15):
        alone = plan_rest_to_rest(states[i, :3], states[i, 3:], T)
        want = reference_plan(states[i, :3], states[i, 3:], T)
        assert same_bits(alone.xi2.coefficients, want["xi2"])
        assert same_bits(alone.epsilon, want["epsilon"]) and same_bits(alone.excursion, want["excursion"])
        n = alone.xi1.coefficients.shape[-1]
        assert same_bits(batch.xi1.coefficients[i, :n], alone.xi1.coefficients)


def test_study_states_with_other_horizons_and_given_excursions(study_states):
    states, _ = study_states
    for T in (1e-3, 1.0, 7.3, 1e4):
        assert_identical(states[:60, :3], states[:60, 3:], T)
    for A in (0.7, -2.0, 1):
        assert_identical(states[:60, :3], states[:60, 3:], 60.0, A)


# --- edge cases --------------------------------------------------------------------------------

EDGE = [
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),  # already at the origin: nothing moves
    ((-0.0, -0.0, -0.0), (-0.0, 0.0, -0.0)),  # the same with signed zeros
    ((0.0, 0.0, 1.0), (0.0, 0.0, 0.0)),  # xi1 at rest but xi3 must move: excursion needed
    ((0.0, 0.0, -1.0), (0.0, 0.0, 0.1)),
    ((1.0, 0.0, 0.0), (-0.25, 0.0, 0.0)),  # c1 = 0 for T = 20: a shorter xi1 series
    ((1.0, 2.0, 3.0), (-0.25, -0.3, 0.0)),  # and d1 = 0
    ((0.0, 1.0, 0.0), (0.0, 0.0, 0.0)),  # only xi2 moves: every excursion candidate is 0
    ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    ((1.0, 0.0, 1e-3), (0.0, 0.0, 0.0)),
    ((1e-310, 0.0, 0.0), (0.0, 0.0, 1e-300)),  # subnormal
    ((1e150, 1e150, 1e150), (0.0, 0.0, 0.0)),
    ((1e-200, 1e-200, 1e-200), (1e-200, 0.0, 0.0)),
]


# The 1e150 member's xi3 has coefficients near 1e300: TruncatedPolynomial's derivative tables
# overflow (to inf, in both planners alike).
OVERFLOW = pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")


@OVERFLOW
@pytest.mark.parametrize("xi, xi_dot", EDGE)
@pytest.mark.parametrize("excursion", [None, 0.5, -2.0])
def test_edge_members_alone(xi, xi_dot, excursion):
    assert_identical(xi, xi_dot, 20.0, excursion)


@OVERFLOW
def test_edge_members_in_one_batch():
    xi, xi_dot = np.array([e[0] for e in EDGE]), np.array([e[1] for e in EDGE])
    assert_identical(xi, xi_dot, 20.0)
    assert_identical(xi.reshape(2, 6, 3), xi_dot.reshape(2, 6, 3), 20.0)  # leading batch axes
    assert_identical(xi, xi_dot[0], 20.0)  # broadcast velocities


def test_infeasible_member_gives_the_same_error():
    # xi1 neither moves nor is allowed an excursion, but xi3 must move: no plan.
    assert_identical((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 20.0, 0.0)
    xi = np.array([(1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, -2.0)])
    assert_identical(xi, np.zeros(3), 20.0, 0.0)  # the first infeasible member is named
    assert_identical(xi, np.zeros(3), 20.0, 0)  # the excursion as given, in the message
    with pytest.raises(ValueError, match=r"xi = \[0.0, 0.0, 1.0\]"):
        plan_rest_to_rest(xi, np.zeros(3), 20.0, 0.0)


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")
@pytest.mark.parametrize("order", [[0, 1], [1, 0], [2, 0, 1], [0, 3], [3, 0], [4, 2]])
@pytest.mark.parametrize("excursion", [None, 0.0])
def test_non_finite_members_raise_what_the_member_loop_raised(order, excursion):
    # NaN/inf make numpy.linalg raise (or make the plan infeasible) at that member: a batch must
    # raise the error of the first member that fails, not the first error numpy meets.
    members = [((np.nan, 0.0, 0.0), (0.0, 0.0, 0.0)), ((0.0, 0.0, 1.0), (0.0, 0.0, 0.0)),
               ((0.0, 0.0, np.inf), (0.0, 0.0, 0.0)), ((1.0, 0.0, np.inf), (0.0, 0.0, 0.0)),
               ((0.0, 0.0, 0.0), (0.0, 0.0, np.inf))]
    xi = np.array([members[i][0] for i in order])
    xi_dot = np.array([members[i][1] for i in order])
    assert_identical(xi, xi_dot, 20.0, excursion)


def test_empty_batch_fails_as_before():
    assert_identical(np.zeros((0, 3)), np.zeros((0, 3)), 20.0)


# --- the batched numpy.polynomial helpers, on random series ----------------------------------------


def _random_series(rng: np.random.Generator, rows: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Series of random lengths with exact zeros, signed zeros and trailing zeros."""
    c = rng.standard_normal((rows, width)) * 10.0 ** rng.integers(-3, 4, (rows, 1))
    c[rng.random((rows, width)) < 0.15] = 0.0
    c[rng.random((rows, width)) < 0.1] = -0.0
    n = rng.integers(1, width + 1, rows)
    c[np.arange(width)[None, :] >= n[:, None]] = 0.0
    return c, n


def _rows_of(c: np.ndarray, n: np.ndarray) -> list[np.ndarray]:
    return [c[r, : n[r]] for r in range(len(n))]


def _check(got: tuple[np.ndarray, np.ndarray], want: list[np.ndarray]) -> None:
    c, n = got
    for r, w in enumerate(want):
        assert n[r] == len(w), r
        assert same_bits(c[r, : n[r]], np.asarray(w, dtype=float)), r
        assert same_bits(c[r, n[r]:], np.zeros(c.shape[1] - n[r])), r  # +0.0 padding


@pytest.mark.parametrize("wa, wb", [(1, 1), (2, 6), (6, 2), (7, 6), (12, 5), (3, 14), (13, 13)])
def test_batched_polymul_and_polyadd_equal_numpy(wa, wb):
    rng = np.random.default_rng(wa * 100 + wb)
    a, na = _random_series(rng, 400, wa)
    b, nb = _random_series(rng, 400, wb)
    A, Bs = _rows_of(a, na), _rows_of(b, nb)
    _check(planner._mul(a, na, b, nb), [npoly.polymul(x, y) for x, y in zip(A, Bs)])
    _check(planner._add(a, na, b, nb), [npoly.polyadd(x, y) for x, y in zip(A, Bs)])


@pytest.mark.parametrize("width", [1, 2, 3, 8, 13])
def test_batched_polyder_polyint_polyval_equal_numpy(width):
    rng = np.random.default_rng(width)
    c, n = _random_series(rng, 400, width)
    C = _rows_of(c, n)
    _check(planner._der2(c, n), [npoly.polyder(x, 2) for x in C])
    _check(planner._int(c, n), [npoly.polyint(x) for x in C])
    _check(planner._int(*planner._int(c, n)), [npoly.polyint(x, 2) for x in C])
    for x in (0.0, 1.0, 0.37, -2.5):
        got = planner._polyval(x, c)
        assert all(same_bits(got[r], npoly.polyval(x, C[r])) for r in range(len(C)))
    grid = np.linspace(0.0, 1.0, 401)
    got = planner._polyval(grid, c)
    assert all(same_bits(got[r], npoly.polyval(grid, C[r])) for r in range(len(C)))
