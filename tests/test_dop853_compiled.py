"""The Numba port of DOP853 (labc.compiled.dop853) against SciPy's DOP853 and closed forms.

Truth used here: ``scipy.integrate.DOP853`` stepped by hand and ``solve_ivp(method="DOP853")``
on the same right-hand sides (the Numba functions below, called from Python, so that both
integrators see the same floats from the right-hand side), and closed-form solutions.

The right-hand sides are module-level and cached: the integrator itself is compiled once
(its callbacks are first-class functions), so a new problem costs only its own small
function.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numba
import numpy as np
import pytest
from scipy.integrate import DOP853, solve_ivp
from scipy.integrate._ivp import dop853_coefficients as scipy_coefficients

from labc.compiled import dop853 as dop

JIT = dict(cache=True, error_model="numpy")
NO_INTS = np.zeros(1, dtype=np.int64)
EMPTY = np.empty(0)


# --- right-hand sides: rhs(t, y, fparams, iparams, out) ------------------------------------

@numba.njit(**JIT)
def oscillator(t, y, fp, ip, out):
    """x'' = -w^2 x, w = fp[0]."""
    out[0] = y[1]
    out[1] = -fp[0] * fp[0] * y[0]


@numba.njit(**JIT)
def van_der_pol(t, y, fp, ip, out):
    """x'' = mu (1 - x^2) x' - x, mu = fp[0]."""
    out[0] = y[1]
    out[1] = fp[0] * (1.0 - y[0] * y[0]) * y[1] - y[0]


@numba.njit(**JIT)
def pendulums(t, y, fp, ip, out):
    """Three pendulums coupled by springs (k = fp[0]), forced by cos(t): 6 states."""
    k = fp[0]
    q0, q1, q2 = y[0], y[1], y[2]
    out[0] = y[3]
    out[1] = y[4]
    out[2] = y[5]
    out[3] = -math.sin(q0) + k * (q1 - q0) + 0.1 * math.cos(t)
    out[4] = -math.sin(q1) + k * (q0 - 2.0 * q1 + q2)
    out[5] = -math.sin(q2) + k * (q1 - q2)


@numba.njit(**JIT)
def lorenz(t, y, fp, ip, out):
    out[0] = fp[0] * (y[1] - y[0])
    out[1] = y[0] * (fp[1] - y[2]) - y[1]
    out[2] = y[0] * y[1] - fp[2] * y[2]


@numba.njit(**JIT)
def riccati(t, y, fp, ip, out):
    """y' = y^2: from y(0) = 1, y = 1 / (1 - t) blows up at t = 1."""
    out[0] = y[0] * y[0]


# --- checks: check(t, y, f, fparams, iparams) -> int ---------------------------------------

@numba.njit(**JIT)
def never(t, y, f, fp, ip):
    return 0


@numba.njit(**JIT)
def past_time(t, y, f, fp, ip):
    """Code ip[0] once t >= fp[-1]."""
    if t >= fp[fp.size - 1]:
        return ip[0]
    return 0


@dataclass(frozen=True)
class Problem:
    name: str
    rhs: object
    fparams: np.ndarray
    y0: tuple
    t_end: float
    rtol: float
    atol: float
    max_step: float = np.inf

    def scipy_fun(self):
        """The same Numba right-hand side as a SciPy ``fun(t, y)``."""
        rhs, fp, n = self.rhs, self.fparams, len(self.y0)

        def fun(t, y):
            out = np.empty(n)
            rhs(float(t), np.ascontiguousarray(y, dtype=float), fp, NO_INTS, out)
            return out

        return fun


PROBLEMS = [
    Problem("oscillator", oscillator, np.array([2.0]), (1.0, 0.0), 10.0, 1e-10, 1e-12),
    Problem("van-der-pol", van_der_pol, np.array([5.0]), (2.0, 0.0), 20.0, 1e-8, 1e-10),
    Problem("van-der-pol-loose", van_der_pol, np.array([5.0]), (2.0, 0.0), 20.0, 1e-3, 1e-6),
    Problem("pendulums", pendulums, np.array([0.3]), (1.0, -0.5, 0.2, 0.0, 0.3, -0.1), 15.0, 1e-9, 1e-11),
    Problem("lorenz", lorenz, np.array([10.0, 28.0, 8.0 / 3.0]), (1.0, 1.0, 1.0), 3.0, 1e-10, 1e-12),
    Problem("max-step", oscillator, np.array([2.0]), (1.0, 0.0), 10.0, 1e-6, 1e-9, max_step=0.05),
]
IDS = [p.name for p in PROBLEMS]


@dataclass
class Run:
    status: int
    t: np.ndarray  # step ends, t0 first
    y: np.ndarray  # states there, rows
    y_out: np.ndarray
    i_out: int
    n_accepted: int
    n_rejected: int
    codes: list
    last: tuple  # the last advance() result
    work: np.ndarray


def run_compiled(p: Problem, t_eval=None, stop_times=EMPTY, first_step=0.0, max_steps=1, check=never,
                 iparams=NO_INTS, fparams=None, stop_at_status=(-1, 0, 2, 3)):
    """Drive initial_state/advance as a caller does, recording every step end."""
    fp = p.fparams if fparams is None else fparams
    y = np.array(p.y0, dtype=float)
    t = 0.0
    f, h = dop.initial_state(p.rhs, fp, iparams, t, y, p.t_end, p.rtol, p.atol, p.max_step, first_step)
    work = dop.work_array(y.size)
    t_out = EMPTY if t_eval is None else np.asarray(t_eval, dtype=float)
    y_out = np.full((t_out.size, y.size), np.nan)
    ts, ys, codes = [t], [y.copy()], []
    i_out = n_acc = n_rej = 0
    while True:
        res = dop.advance(p.rhs, check, fp, iparams, t, y, f, h, p.t_end, p.rtol, p.atol, p.max_step, max_steps,
                          t_out, i_out, y_out, stop_times, 0, work, -1, 0, dop.component)
        status, t, t_old, h, i_out, na, nr, nfev, code = res
        n_acc += na
        n_rej += nr
        codes.append(code)
        if na:
            ts.append(t)
            ys.append(y.copy())
        if status in stop_at_status:
            break
    return Run(status, np.array(ts), np.array(ys), y_out, i_out, n_acc, n_rej, codes, res, work)


def run_scipy(p: Problem, **kwargs):
    """SciPy's DOP853 stepped by hand: step ends, states, counts, final status."""
    solver = DOP853(p.scipy_fun(), 0.0, np.array(p.y0, dtype=float), p.t_end, rtol=p.rtol, atol=p.atol,
                    max_step=p.max_step, **kwargs)
    ts, ys = [solver.t], [solver.y.copy()]
    message = None
    while solver.status == "running":
        message = solver.step()
        if solver.status == "failed":
            break
        ts.append(solver.t)
        ys.append(solver.y.copy())
    return solver, np.array(ts), np.array(ys), message


def rel(a, b):
    return np.max(np.abs(a - b) / (1.0 + np.abs(b)))


# --- the tests ------------------------------------------------------------------------------

def test_coefficients_are_scipys():
    for name in ("A", "B", "C", "E3", "E5", "D", "A_EXTRA", "C_EXTRA"):
        assert np.array_equal(getattr(dop, name), getattr(DOP853, name)), name
    assert np.array_equal(dop.A_FULL, scipy_coefficients.A)
    assert np.array_equal(dop.C_FULL, scipy_coefficients.C)
    assert (dop.N_STAGES, dop.N_STAGES_EXTENDED, dop.INTERPOLATOR_POWER) == (
        scipy_coefficients.N_STAGES, scipy_coefficients.N_STAGES_EXTENDED, scipy_coefficients.INTERPOLATOR_POWER)


@pytest.mark.parametrize("p", PROBLEMS, ids=IDS)
def test_initial_step_is_scipys(p):
    y = np.array(p.y0, dtype=float)
    f0, h0 = dop.initial_state(p.rhs, p.fparams, NO_INTS, 0.0, y, p.t_end, p.rtol, p.atol, p.max_step, 0.0)
    solver = DOP853(p.scipy_fun(), 0.0, y, p.t_end, rtol=p.rtol, atol=p.atol, max_step=p.max_step)
    assert h0 == solver.h_abs
    assert np.array_equal(f0, solver.f)


@pytest.mark.parametrize("p", PROBLEMS, ids=IDS)
def test_same_steps_as_scipy(p):
    ours = run_compiled(p)
    solver, ts, ys, _ = run_scipy(p)
    assert ours.status == 0 and solver.status == "finished"
    assert ours.n_accepted == len(ts) - 1
    assert ours.t.shape == ts.shape
    assert rel(ours.t, ts) < 1e-12
    assert rel(ours.y, ys) < 1e-10
    assert ours.t[-1] == p.t_end
    # Resuming after every step changes nothing: the proposed step is carried over exactly.
    whole = run_compiled(p, max_steps=10**9)
    assert whole.last[0] == 0 and whole.n_accepted == ours.n_accepted and whole.n_rejected == ours.n_rejected
    assert np.array_equal(whole.y[-1], ours.y[-1])


@pytest.mark.parametrize("p", PROBLEMS, ids=IDS)
def test_bit_for_bit(p):
    """Every step time and state equal to SciPy's, to the last bit.

    This holds while NumPy's and SciPy's BLAS (both OpenBLAS builds here) sum small
    matrix-vector products in the same order: the port hands them the same products.
    """
    ours = run_compiled(p)
    solver, ts, ys, _ = run_scipy(p)
    assert np.array_equal(ours.t, ts)
    assert np.array_equal(ours.y, ys)
    assert ours.last[3] == solver.h_abs  # the next proposed step too
    # The counts: rejected steps, and evaluations (ours adds 3 per call for the interpolant).
    whole = run_compiled(p, max_steps=10**9)
    n_trials = whole.n_accepted + whole.n_rejected
    assert solver.nfev == 2 + 12 * n_trials
    assert whole.last[7] == 12 * n_trials + 3


@pytest.mark.parametrize("p", PROBLEMS, ids=IDS)
def test_outputs_match_solve_ivp(p):
    t_eval = np.linspace(0.0, p.t_end, 157)
    ref = solve_ivp(p.scipy_fun(), (0.0, p.t_end), p.y0, method="DOP853", t_eval=t_eval, rtol=p.rtol,
                    atol=p.atol, max_step=p.max_step)
    assert ref.status == 0
    for max_steps in (10**9, 7):  # one call, and a call every 7 steps
        ours = run_compiled(p, t_eval=t_eval, max_steps=max_steps)
        assert ours.i_out == t_eval.size
        assert rel(ours.y_out, ref.y.T) < 1e-10
        assert np.array_equal(ours.y_out, ref.y.T)  # in fact bit for bit
        assert np.array_equal(ours.y_out[0], np.array(p.y0))


def test_closed_form_oscillator():
    """Independent truth: x = cos(w t), x' = -w sin(w t)."""
    p = PROBLEMS[0]
    w = p.fparams[0]
    t_eval = np.linspace(0.0, p.t_end, 101)
    ours = run_compiled(p, t_eval=t_eval, max_steps=10**9)
    exact = np.column_stack([np.cos(w * t_eval), -w * np.sin(w * t_eval)])
    assert np.max(np.abs(ours.y_out - exact)) < 1e-8
    # and at the step ends themselves
    steps = run_compiled(p)
    exact_steps = np.column_stack([np.cos(w * steps.t), -w * np.sin(w * steps.t)])
    assert np.max(np.abs(steps.y - exact_steps)) < 1e-8


def test_closed_form_riccati_before_blowup():
    p = Problem("riccati", riccati, np.zeros(1), (1.0,), 0.9, 1e-10, 1e-12)
    t_eval = np.linspace(0.0, 0.9, 10)
    ours = run_compiled(p, t_eval=t_eval, max_steps=10**9)
    exact = 1.0 / (1.0 - t_eval)
    assert np.max(np.abs(ours.y_out[:, 0] - exact) / exact) < 1e-8


def test_blowup_fails_as_scipy():
    """y' = y^2 from y(0) = 1 to t = 2: the step size collapses at t = 1."""
    p = Problem("riccati", riccati, np.zeros(1), (1.0,), 2.0, 1e-8, 1e-10)
    t_eval = np.array([0.0, 0.5, 1.5])
    ours = run_compiled(p, t_eval=t_eval)
    solver, ts, ys, message = run_scipy(p)
    assert solver.status == "failed" and message == "Required step size is less than spacing between numbers."
    assert ours.status == -1
    assert ours.t[-1] == ts[-1] and 1.0 < ours.t[-1] < 1.0 + 1e-6
    assert ours.n_accepted == len(ts) - 1
    assert np.array_equal(ours.y, ys)
    assert ours.i_out == 2  # 0.0 and 0.5 written, 1.5 never reached
    ref = solve_ivp(p.scipy_fun(), (0.0, 2.0), p.y0, method="DOP853", rtol=p.rtol, atol=p.atol)
    assert ref.status == -1 and ref.t[-1] == ours.t[-1]


def test_max_step_honoured():
    p = PROBLEMS[-1]
    ours = run_compiled(p)
    assert np.max(np.diff(ours.t)) <= p.max_step * (1 + 1e-12)  # t_new - t_old rounds
    free = run_compiled(Problem("free", p.rhs, p.fparams, p.y0, p.t_end, p.rtol, p.atol))
    assert np.max(np.diff(free.t)) > p.max_step  # the bound mattered
    y = np.array(p.y0)
    _, h0 = dop.initial_state(p.rhs, p.fparams, NO_INTS, 0.0, y, p.t_end, p.rtol, p.atol, 1e-4, 0.0)
    assert h0 == 1e-4


@pytest.mark.parametrize("first_step", [1e-3, 0.37])
def test_first_step_honoured(first_step):
    p = PROBLEMS[1]
    ours = run_compiled(p, first_step=first_step)
    solver, ts, ys, _ = run_scipy(p, first_step=first_step)
    if first_step == 1e-3:
        assert ours.t[1] == first_step  # tried and accepted
    else:
        # too long: tried, rejected, shortened
        first = run_compiled(p, first_step=first_step, max_steps=1, stop_at_status=(-1, 0, 1, 2, 3))
        assert first.n_accepted == 1 and first.n_rejected >= 1 and first.t[1] < first_step
    assert np.array_equal(ours.t, ts) and np.array_equal(ours.y, ys)
    y = np.array(p.y0)
    _, h0 = dop.initial_state(p.rhs, p.fparams, NO_INTS, 0.0, y, p.t_end, p.rtol, p.atol, 0.1, first_step)
    assert h0 == min(first_step, 0.1)


def test_stop_time():
    """A stop time inside a step: outputs strictly before it only, the state there by dense_eval."""
    p = PROBLEMS[1]
    t_eval = np.linspace(0.0, p.t_end, 201)
    t_stop = 7.3  # on the output grid too: it must not be written
    full = run_compiled(p, t_eval=t_eval, max_steps=10**9)
    stopped = run_compiled(p, t_eval=t_eval, stop_times=np.array([t_stop, 15.0]), max_steps=10**9)
    status, t, t_old, h, i_out, *_ = stopped.last
    assert status == 3 and t_old < t_stop <= t
    assert i_out == np.searchsorted(t_eval, t_stop, side="left")
    assert np.array_equal(stopped.y_out[:i_out], full.y_out[:i_out])
    assert np.all(np.isnan(stopped.y_out[i_out:]))
    # The step is SciPy's, and so is its interpolant at the stop time.
    solver, ts, ys, _ = run_scipy(p)
    k = np.searchsorted(ts, t_stop)
    assert (ts[k - 1], ts[k]) == (t_old, t)
    ref = solve_ivp(p.scipy_fun(), (0.0, p.t_end), p.y0, method="DOP853", rtol=p.rtol, atol=p.atol,
                    dense_output=True)
    y_stop = np.empty(2)
    dop.dense_eval(stopped.work, t_old, t - t_old, t_stop, y_stop)
    assert np.array_equal(y_stop, ref.sol(t_stop))


def test_stop_time_then_continue():
    """Handling a stop and calling again with i_stop past it gives the run without stops."""
    p = PROBLEMS[3]
    t_eval = np.linspace(0.0, p.t_end, 61)
    stops = np.array([1.0, 1.0001, 9.5])
    full = run_compiled(p, t_eval=t_eval, max_steps=10**9)
    y = np.array(p.y0, dtype=float)
    f, h = dop.initial_state(p.rhs, p.fparams, NO_INTS, 0.0, y, p.t_end, p.rtol, p.atol, p.max_step, 0.0)
    work = dop.work_array(y.size)
    y_out = np.full((t_eval.size, y.size), np.nan)
    t, i_out, i_stop, seen = 0.0, 0, 0, []
    while True:
        status, t, t_old, h, i_out, *_ = dop.advance(p.rhs, never, p.fparams, NO_INTS, t, y, f, h, p.t_end, p.rtol,
                                                     p.atol, p.max_step, 10**9, t_eval, i_out, y_out, stops,
                                                     i_stop, work, -1, 0, dop.component)
        if status != 3:
            break
        while i_stop < stops.size and stops[i_stop] <= t:  # two stops may fall in one step
            seen.append(stops[i_stop])
            i_stop += 1
    assert status == 0 and t == p.t_end and seen == list(stops)
    assert np.array_equal(y_out, full.y_out)
    assert np.array_equal(y, full.y[-1])


def test_check_stops_with_its_code():
    p = PROBLEMS[1]
    t_eval = np.linspace(0.0, p.t_end, 41)
    fparams = np.array([5.0, 3.0])  # mu, then the check's time
    code = np.array([42], dtype=np.int64)
    full = run_compiled(p, t_eval=t_eval, max_steps=10**9)
    ours = run_compiled(p, t_eval=t_eval, max_steps=10**9, check=past_time, iparams=code, fparams=fparams)
    status, t, t_old, h, i_out, *_, last_code = ours.last
    assert status == 2 and last_code == 42
    assert t_old < 3.0 <= t  # the first step that ends at or past 3.0
    assert i_out == np.searchsorted(t_eval, t, side="right")  # outputs up to t are written
    assert np.array_equal(ours.y_out[:i_out], full.y_out[:i_out])
    # It is the step SciPy takes there.
    solver, ts, ys, _ = run_scipy(p)
    assert t == ts[np.searchsorted(ts, 3.0)]


def test_max_steps_status():
    p = PROBLEMS[1]
    y = np.array(p.y0, dtype=float)
    f, h = dop.initial_state(p.rhs, p.fparams, NO_INTS, 0.0, y, p.t_end, p.rtol, p.atol, p.max_step, 0.0)
    work = dop.work_array(2)
    res = dop.advance(p.rhs, never, p.fparams, NO_INTS, 0.0, y, f, h, p.t_end, p.rtol, p.atol, p.max_step, 5,
                      EMPTY, 0, np.empty((0, 2)), EMPTY, 0, work, -1, 0, dop.component)
    status, t, t_old, h, i_out, n_acc, n_rej, n_fev, code = res
    assert status == 1 and n_acc == 5 and n_fev == 12 * (n_acc + n_rej) + 3
    # the work array holds the last step's interpolant: it ends on y
    out = np.empty(2)
    dop.dense_eval(work, t_old, t - t_old, t, out)
    assert np.allclose(out, y, rtol=1e-14, atol=1e-14)
    dop.dense_eval(work, t_old, t - t_old, t_old, out)
    assert np.array_equal(out, work[dop.ROW_Y_OLD])


def test_empty_interval():
    p = PROBLEMS[0]
    y = np.array(p.y0, dtype=float)
    f, h = dop.initial_state(p.rhs, p.fparams, NO_INTS, 1.0, y, 1.0, p.rtol, p.atol, np.inf, 0.0)
    assert h == 0.0
    y_out = np.empty((2, 2))
    res = dop.advance(p.rhs, never, p.fparams, NO_INTS, 1.0, y, f, h, 1.0, p.rtol, p.atol, np.inf, 10,
                      np.array([1.0, 2.0]), 0, y_out, EMPTY, 0, dop.work_array(2), -1, 0, dop.component)
    assert res[0] == 0 and res[4] == 1 and res[5] == 0
    assert np.array_equal(y_out[0], y)


def test_tiny_rtol_raised_as_scipy():
    p = Problem("tiny-rtol", oscillator, np.array([2.0]), (1.0, 0.0), 1.0, 1e-20, 1e-20)
    ours = run_compiled(p)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        solver, ts, ys, _ = run_scipy(p)
    assert np.array_equal(ours.t, ts) and np.array_equal(ours.y, ys)


def test_libm_pow_is_pythons_pow():
    @numba.njit(error_model="numpy")
    def square(x):
        return dop.libm_pow(x, 2.0)

    x = np.random.default_rng(0).standard_normal(20000) * 1e3
    # (glibc's pow(v, 2) differs from the correctly rounded v * v for about 1 v in 1000.)
    assert all(square(v) == math.pow(v, 2.0) == np.float64(v) ** 2 for v in x)


def test_two_stop_times_in_one_step():
    """The second stop time of a step is reported at once, without a step, same t and t_old."""
    p = PROBLEMS[1]
    stops = np.array([4.0, 4.0 + 1e-9])
    y = np.array(p.y0, dtype=float)
    f, h = dop.initial_state(p.rhs, p.fparams, NO_INTS, 0.0, y, p.t_end, p.rtol, p.atol, p.max_step, 0.0)
    work = dop.work_array(2)
    args = (p.t_end, p.rtol, p.atol, p.max_step, 10**9, EMPTY, 0, np.empty((0, 2)), stops)
    first = dop.advance(p.rhs, never, p.fparams, NO_INTS, 0.0, y, f, h, *args, 0, work, -1, 0, dop.component)
    assert first[0] == 3 and first[2] < stops[1] <= first[1]
    y_at = y.copy()
    second = dop.advance(p.rhs, never, p.fparams, NO_INTS, first[1], y, f, first[3], *args, 1, work, -1, 0,
                         dop.component)
    assert second[0] == 3 and second[1:4] == first[1:4] and second[5:8] == (0, 0, 0)
    assert np.array_equal(y, y_at)
    a, b = np.empty(2), np.empty(2)
    dop.dense_eval(work, first[2], first[1] - first[2], stops[0], a)
    dop.dense_eval(work, second[2], second[1] - second[2], stops[1], b)
    assert np.max(np.abs(a - b)) < 1e-6


def test_stop_time_at_the_start():
    p = PROBLEMS[0]
    y = np.array(p.y0, dtype=float)
    f, h = dop.initial_state(p.rhs, p.fparams, NO_INTS, 0.0, y, p.t_end, p.rtol, p.atol, p.max_step, 0.0)
    res = dop.advance(p.rhs, never, p.fparams, NO_INTS, 0.0, y, f, h, p.t_end, p.rtol, p.atol, p.max_step, 10,
                      np.array([0.0]), 0, np.empty((1, 2)), np.array([0.0]), 0, dop.work_array(2), -1, 0, dop.component)
    status, t, t_old, h_next, i_out, n_acc, *_ = res
    assert (status, t, t_old, h_next, i_out, n_acc) == (3, 0.0, 0.0, h, 0, 0)


def test_continue_after_check():
    """A check stop is a pause: calling again goes on as if nothing happened."""
    p = PROBLEMS[1]
    t_eval = np.linspace(0.0, p.t_end, 41)
    full = run_compiled(p, t_eval=t_eval, max_steps=10**9)
    resumed = run_compiled(p, t_eval=t_eval, max_steps=10**9, check=past_time, iparams=np.array([1]),
                           fparams=np.array([5.0, 3.0]), stop_at_status=(-1, 0, 3))
    assert resumed.status == 0
    assert np.array_equal(resumed.y_out, full.y_out)


def test_scan_flags_the_steps_whose_dense_output_changes_sign():
    """scan >= 0: status 4 after exactly the steps where np.linspace points of SciPy's dense output change sign."""
    p = PROBLEMS[0]  # x = cos(2 t): zeros at pi/4 + k pi/2
    solver = DOP853(p.scipy_fun(), 0.0, np.array(p.y0, dtype=float), p.t_end, rtol=p.rtol, atol=p.atol)
    expected = []
    while solver.status == "running":
        solver.step()
        values = solver.dense_output()(np.linspace(solver.t_old, solver.t, 5))[0]
        if not (np.all(np.sign(values) == np.sign(values[0])) and np.all(values != 0)):
            expected.append(solver.t)
    y = np.array(p.y0, dtype=float)
    f, h = dop.initial_state(p.rhs, p.fparams, NO_INTS, 0.0, y, p.t_end, p.rtol, p.atol, np.inf, 0.0)
    work, t, i_out, flagged = dop.work_array(2), 0.0, 0, []
    while True:
        status, t, t_old, h, i_out, *_ = dop.advance(p.rhs, never, p.fparams, NO_INTS, t, y, f, h, p.t_end, p.rtol,
                                                     p.atol, np.inf, 10**9, EMPTY, i_out, np.empty((0, 2)), EMPTY,
                                                     0, work, 0, 5, dop.component)
        if status == 4:
            flagged.append(t)
        elif status == 0:
            break
    assert len(expected) == 6 and flagged == expected
