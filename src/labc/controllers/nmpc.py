"""The NMPC baseline: nonlinear model predictive control of the second-order chained form.

This is the controller a practitioner would reach for instead of LABC: at every sample it
solves a finite-horizon optimal control problem from the measured state and applies the
first input of the optimal plan (receding horizon). The formulation is the standard one
of Rawlings, Mayne & Diehl, *Model Predictive Control: Theory, Computation, and Design*,
2nd ed., Nob Hill, 2017 (ch. 1-2 and 8: tracking stage cost, terminal weight, multiple
shooting); it is written in CasADi (Andersson, Gillis, Horn, Rawlings & Diehl, "CasADi: a
software framework for nonlinear optimization and optimal control", *Mathematical
Programming Computation* 11, 2019) and solved with IPOPT (Waechter & Biegler, *Math.
Prog.* 106, 2006), which ships in CasADi's wheel.

The problem solved at sample time t from the measured chained state x (T0 the sample
time, N the horizon, t_k = t + k T0)::

    minimise    sum_{k=0}^{N-1} [ |X_k - Xr_k|_Q^2 + r |U_k - Ur_k|^2 ] + w_N |X_N - Xr_N|_Q^2
    over        X_0 .. X_N (6 states each), U_0 .. U_{N-1} (u1, u2 each)
    subject to  X_0 = x,
                X_{k+1} = F(X_k, U_k)          k = 0 .. N-1,
                |U_k,1| <= u1_max, |U_k,2| <= u2_max   (when given)

* F is the **exact** zero-order-hold flow of xi1'' = u1, xi2'' = u2, xi3'' = xi2 u1 over
  T0 (the formula of :func:`labc.plants.chained_form.zero_order_hold_step`, written in
  CasADi symbols by :func:`zoh_flow`): without disturbances the prediction is the plant's
  sampled motion exactly, so the only mismatch is the finite horizon.
* Xr_k = (xi1_ref, xi2_ref, xi3_ref, xi1_ref', xi2_ref', xi3_ref') at t_k, from the
  scenario's :class:`~labc.references.References` (zero in plain positioning, a plan when
  the scenario has one). Q = diag(q_position (x3), q_velocity (x3)).
* Ur_k = (xi1_ref'', xi2_ref'') at t_k, the feed-forward inputs along the references.
  When only xi1 and xi3 are given, xi2_ref = xi3_ref'' / xi1_ref'' and its derivatives come
  from the chained identity xi3_ref'' = xi2_ref xi1_ref'' differentiated twice; where
  xi1_ref'' = 0 xi2_ref is undefined, and at those stages the xi2 and xi2' weights are 0
  and the u2 feed-forward is 0.
* w_N = terminal_weight: the terminal state weight is ``terminal_weight * Q``.

The problem is discretised by multiple shooting (states and inputs are both decision
variables, the flow is an equality constraint), built **once** per controller as a CasADi
``nlpsol`` parametrised by x and the reference samples, and solved per sample.

Options (the scenario's ``[controllers.nmpc]`` table, read with
:func:`labc.controllers.options.read_options`):

==================== ========= ===========================================================
key                  default   meaning
==================== ========= ===========================================================
``horizon``          20        N, the number of sample steps predicted (a count)
``sample_time``      0.1       T0, seconds; when absent it follows ``simulation.sample_time``
                               if that is set. Both set and different: a ScenarioError
``q_position``       10        weight of the squared position errors (xi1, xi2, xi3)
``q_velocity``       1         weight of the squared velocity errors (xi1', xi2', xi3')
``r_input``          0.1       weight of the squared input deviations from feed-forward
``terminal_weight``  10        multiplier of Q at the end of the horizon
``u1_max``           none      bound abs(u1) <= u1_max inside the optimisation (unbounded if
                               absent); a scenario's ``[limits] u1`` is merged in (smaller)
``u2_max``           none      the same for u2
``max_iterations``   100       IPOPT's ``max_iter`` per sample (a count)
``tolerance``        1e-8      IPOPT's ``tol`` (convergence tolerance)
==================== ========= ===========================================================

Memory and warm start: the memory carried from one sample to the next (the sampled
engine hands it back) is the previous solution shifted by one step (primal plan and the
multipliers of its constraints and bounds) and the count of failed solves so far;
:meth:`NmpcController.initial_memory` is the cold start (the feed-forward inputs rolled out
through F from the measured state, zero multipliers).

Signals: ``solve_time`` (wall seconds of the sample's solve), ``nmpc_cost`` (its optimal
cost), ``solver_ok`` (1.0 when IPOPT reported success, else 0.0) and ``failed_solves``
(failed solves so far in the run, cumulative). ``summary_signals`` puts
``peak_abs_solve_time`` (the slowest solve) and ``peak_abs_failed_solves`` (the number of
failed solves of the run) in a run's summary. A failed solve does not stop the run: the
controller applies IPOPT's last iterate when it is finite (clipped to the bounds), else
the shifted plan of the previous sample, else the feed-forward.

Batches: ``x`` of shape ``(6,)`` is one state; leading axes ``(..., 6)`` are solved
member by member (a loop, each member with its own references when they are batched and
its own memory when a list of memories is given; cold starts when the memory is None, as
in the batch engine, which is correct but slow).

CasADi is imported when the first problem is built, never when this module is imported,
so ``labc --help`` stays fast; without CasADi that raises a one-line ScenarioError that
says ``pip install casadi``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from labc.controllers.base import Controller, Evaluation, register_controller
from labc.controllers.options import Option, read_options
from labc.errors import ScenarioError

#: The keys of ``[controllers.nmpc]`` with their defaults (``sample_time``: None follows the simulation).
OPTIONS: dict[str, Option] = {
    "horizon": Option(20, "count", meaning="number of predicted sample steps N"),
    "sample_time": Option(None, "positive", meaning="sample time T0, seconds (default: simulation.sample_time or 0.1)"),
    "q_position": Option(10.0, "nonnegative", meaning="weight of squared position errors"),
    "q_velocity": Option(1.0, "nonnegative", meaning="weight of squared velocity errors"),
    "r_input": Option(0.1, "positive", meaning="weight of squared input deviations from the feed-forward"),
    "terminal_weight": Option(10.0, "nonnegative", meaning="multiplier of the stage state weight at the end"),
    "u1_max": Option(None, "positive", meaning="bound on |u1| (none: unbounded)"),
    "u2_max": Option(None, "positive", meaning="bound on |u2| (none: unbounded)"),
    "max_iterations": Option(100, "count", meaning="IPOPT iterations per sample"),
    "tolerance": Option(1e-8, "positive", meaning="IPOPT convergence tolerance"),
}

#: The sample time when neither ``[controllers.nmpc]`` nor ``[simulation]`` sets one.
DEFAULT_SAMPLE_TIME = 0.1


@dataclass(frozen=True)
class NmpcSettings:
    """The tuning of :class:`NmpcController` (see the module docstring for each key).

    Attributes
    ----------
    horizon : int
        N, predicted sample steps.
    sample_time : float
        T0, seconds.
    q_position, q_velocity, r_input, terminal_weight : float
        Cost weights.
    u1_max, u2_max : float or None
        Input bounds inside the optimisation (None: unbounded).
    max_iterations : int
        IPOPT's ``max_iter``.
    tolerance : float
        IPOPT's ``tol``.
    """

    horizon: int = 20
    sample_time: float = DEFAULT_SAMPLE_TIME
    q_position: float = 10.0
    q_velocity: float = 1.0
    r_input: float = 0.1
    terminal_weight: float = 10.0
    u1_max: float | None = None
    u2_max: float | None = None
    max_iterations: int = 100
    tolerance: float = 1e-8

    def __post_init__(self) -> None:
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            raise ValueError(f"horizon: {self.horizon!r} must be a whole number >= 1")
        for key in ("sample_time", "r_input", "tolerance"):
            value = getattr(self, key)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{key}: {value!r} must be a finite number > 0")
        for key in ("q_position", "q_velocity", "terminal_weight"):
            value = getattr(self, key)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{key}: {value!r} must be a finite number >= 0")
        for key in ("u1_max", "u2_max"):
            value = getattr(self, key)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(f"{key}: {value!r} must be a finite number > 0 or None")
        if isinstance(self.max_iterations, bool) or self.max_iterations < 1:
            raise ValueError(f"max_iterations: {self.max_iterations!r} must be a whole number >= 1")


@dataclass(frozen=True)
class NmpcMemory:
    """What one sample hands the next: the shifted solution (the warm start) and the failure count.

    Attributes
    ----------
    w : ndarray or None
        Decision vector guess ``(vec(X), vec(U))``; None: cold start.
    lam_x, lam_g : ndarray or None
        Multipliers of the bounds and of the constraints (shifted), None for a cold start.
    failures : int
        Failed solves so far in the run.
    """

    w: np.ndarray | None = None
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None
    failures: int = 0


@dataclass(frozen=True)
class NmpcSolution:
    """One sample's optimal control problem, solved.

    Attributes
    ----------
    u : ndarray, shape (2,)
        The input applied (the plan's first input, or the fallback of a failed solve).
    states : ndarray, shape (N + 1, 6)
        Predicted states X_0 .. X_N.
    inputs : ndarray, shape (N, 2)
        Planned inputs U_0 .. U_{N-1}.
    cost : float
        The objective at the solution.
    success : bool
        IPOPT reported success.
    iterations : int
        IPOPT iterations.
    solve_time : float
        Wall seconds of the solve.
    status : str
        IPOPT's return status.
    memory : NmpcMemory
        The warm start of the next sample.
    """

    u: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    cost: float
    success: bool
    iterations: int
    solve_time: float
    status: str
    memory: NmpcMemory


def _casadi() -> Any:
    """CasADi, imported on first use (one-line error when it is missing)."""
    try:
        import casadi
    except ImportError:
        raise ScenarioError("controller 'nmpc' needs CasADi (with its bundled IPOPT), which is not installed; "
                            "pip install casadi") from None
    return casadi


def zoh_flow(x: Any, u: Any, h: float) -> Any:
    """The exact zero-order-hold flow of the chained form, in CasADi symbols.

    The same polynomial as :func:`labc.plants.chained_form.zero_order_hold_step`.

    Parameters
    ----------
    x : casadi.SX or casadi.MX or casadi.DM, shape (6, 1)
        ``(xi1, xi2, xi3, xi1', xi2', xi3')`` at the start of the interval.
    u : casadi.SX or casadi.MX or casadi.DM, shape (2, 1)
        ``(u1, u2)`` held over the interval.
    h : float
        Interval, seconds.

    Returns
    -------
    casadi expression, shape (6, 1)
        The state at the end of the interval.
    """
    ca = _casadi()
    xi1, xi2, xi3, v1, v2, v3 = (x[i] for i in range(6))
    u1, u2 = u[0], u[1]
    h2, h3, h4 = h * h, h**3, h**4
    return ca.vertcat(
        xi1 + v1 * h + u1 * h2 / 2,
        xi2 + v2 * h + u2 * h2 / 2,
        xi3 + v3 * h + u1 * (xi2 * h2 / 2 + v2 * h3 / 6 + u2 * h4 / 24),
        v1 + u1 * h,
        v2 + u2 * h,
        v3 + u1 * (xi2 * h + v2 * h2 / 2 + u2 * h3 / 6),
    )


def reference_samples(references: Any, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The state and input references of the stage cost at ``times``.

    Parameters
    ----------
    references : References
        xi1_ref, xi3_ref and (optionally) xi2_ref, not batched.
    times : ndarray, shape (M,)
        Sample instants.

    Returns
    -------
    states : ndarray, shape (M, 6)
        ``(xi1, xi2, xi3, xi1', xi2', xi3')`` references; xi2 entries are 0 where undefined.
    inputs : ndarray, shape (M, 2)
        Feed-forward ``(xi1_ref'', xi2_ref'')``; u2 is 0 where xi2_ref is undefined.
    xi2_defined : ndarray of bool, shape (M,)
        False where xi2_ref = xi3_ref'' / xi1_ref'' is undefined (xi1_ref'' = 0).
    """
    times = np.asarray(times, dtype=float).reshape(-1)
    m = times.shape[0]
    r1 = np.broadcast_to(references.xi1.derivatives(times, 4), (5, m))
    r3 = np.broadcast_to(references.xi3.derivatives(times, 4), (5, m))
    if references.xi2 is not None:
        r2 = np.broadcast_to(references.xi2.derivatives(times, 2), (3, m))
        defined = np.ones(m, dtype=bool)
    else:
        # xi3'' = xi2 xi1'' differentiated: b = a z, b' = a' z + a z', b'' = a'' z + 2 a' z' + a z''
        a, a1, a2 = r1[2], r1[3], r1[4]
        b, b1, b2 = r3[2], r3[3], r3[4]
        defined = a != 0
        with np.errstate(divide="ignore", invalid="ignore"):
            z = b / a
            z1 = (b1 - a1 * z) / a
            z2 = (b2 - a2 * z - 2 * a1 * z1) / a
        r2 = np.where(defined, np.stack([z, z1, z2]), 0.0)
        defined = defined & np.all(np.isfinite(r2), axis=0)
        r2 = np.where(defined, r2, 0.0)
    states = np.column_stack([r1[0], r2[0], r3[0], r1[1], r2[1], r3[1]])
    inputs = np.column_stack([r1[2], r2[2]])
    return states, inputs, defined


class _Problem:
    """The multiple-shooting NLP of one tuning, built once (CasADi ``nlpsol`` with IPOPT)."""

    def __init__(self, settings: NmpcSettings) -> None:
        ca = _casadi()
        s = settings
        N, T0 = int(s.horizon), float(s.sample_time)
        self.N = N
        xs, us = ca.SX.sym("x", 6), ca.SX.sym("u", 2)
        #: One step of the prediction model, F(x, u) = the exact zero-order-hold flow over T0.
        self.model = ca.Function("F", [xs, us], [zoh_flow(xs, us, T0)], ["x", "u"], ["x_next"])
        X = ca.SX.sym("X", 6, N + 1)
        U = ca.SX.sym("U", 2, N)
        x0 = ca.SX.sym("x0", 6)
        Xr = ca.SX.sym("Xr", 6, N + 1)
        Ur = ca.SX.sym("Ur", 2, N)
        w2 = ca.SX.sym("w2", N + 1)  # 1 where xi2_ref is defined, else 0
        q = [s.q_position] * 3 + [s.q_velocity] * 3
        cost = 0
        for k in range(N + 1):
            e = X[:, k] - Xr[:, k]
            weights = [q[0], q[1] * w2[k], q[2], q[3], q[4] * w2[k], q[5]]
            stage = sum(weights[i] * e[i] ** 2 for i in range(6))
            if k < N:
                du = U[:, k] - Ur[:, k]
                cost += stage + s.r_input * ca.sumsqr(du)
            else:
                cost += s.terminal_weight * stage
        g = [X[:, 0] - x0] + [X[:, k + 1] - self.model(X[:, k], U[:, k]) for k in range(N)]
        self.nx = 6 * (N + 1)
        self.nw = self.nx + 2 * N
        self.ng = 6 * (N + 1)
        nlp = {"x": ca.vertcat(ca.vec(X), ca.vec(U)), "p": ca.vertcat(x0, ca.vec(Xr), ca.vec(Ur), w2),
               "f": cost, "g": ca.vertcat(*g)}
        opts = {"print_time": 0, "error_on_fail": False,
                "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.max_iter": int(s.max_iterations),
                "ipopt.tol": float(s.tolerance), "ipopt.warm_start_init_point": "yes",
                "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9}
        self.solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
        bound = np.array([np.inf if s.u1_max is None else s.u1_max, np.inf if s.u2_max is None else s.u2_max])
        self.u_bound = bound
        self.lbw = np.concatenate([np.full(self.nx, -np.inf), np.tile(-bound, N)])
        self.ubw = np.concatenate([np.full(self.nx, np.inf), np.tile(bound, N)])
        self.zeros_g = np.zeros(self.ng)

    def rollout(self, x0: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """States X_0 .. X_N of ``inputs`` (N, 2) applied from ``x0`` through the model."""
        states = np.empty((self.N + 1, 6))
        states[0] = x0
        for k in range(self.N):
            states[k + 1] = np.asarray(self.model(states[k], inputs[k])).reshape(-1)
        return states

    def split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(X (N+1, 6), U (N, 2))`` of a decision vector."""
        return w[:self.nx].reshape(self.N + 1, 6), w[self.nx:].reshape(self.N, 2)

    def shifted(self, w: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray) -> tuple[np.ndarray, ...]:
        """The solution moved one step on: drop the first stage, repeat the last input."""
        X, U = self.split(w)
        U_new = np.vstack([U[1:], U[-1:]])
        last = np.asarray(self.model(X[-1], U[-1])).reshape(1, 6)
        X_new = np.vstack([X[1:], last])
        LX, LU = self.split(lam_x)
        lam_x_new = np.concatenate([np.vstack([LX[1:], LX[-1:]]).ravel(), np.vstack([LU[1:], LU[-1:]]).ravel()])
        G = lam_g.reshape(self.N + 1, 6)
        lam_g_new = np.vstack([G[1:], G[-1:]]).ravel()
        return np.concatenate([X_new.ravel(), U_new.ravel()]), lam_x_new, lam_g_new


class NmpcController(Controller):
    """Nonlinear MPC of the chained form (the module docstring states the problem).

    Parameters
    ----------
    references : References
        The scenario's references (read over the horizon, t + k T0 for k = 0..N).
    task : str
        ``"tracking"`` or ``"positioning"`` (the references are zero, or a plan to the origin).
    settings : NmpcSettings
        Horizon, sample time, weights, bounds, solver settings.
    """

    name = "nmpc"
    discrete = True
    signal_names = ("solve_time", "nmpc_cost", "solver_ok", "failed_solves")
    summary_signals: ClassVar[Mapping[str, str]] = MappingProxyType({"solve_time": "peak", "failed_solves": "peak"})
    #: None asked of the engine: it evaluates its references over the horizon itself.
    reference_orders: ClassVar[Mapping[str, int]] = MappingProxyType({})

    def __init__(self, references: Any, task: str = "tracking", settings: NmpcSettings | None = None) -> None:
        from labc.references import References

        if not isinstance(references, References):
            raise TypeError(f"references: expected labc.references.References, got {type(references).__name__}")
        if task not in ("tracking", "positioning"):
            raise ValueError(f"task: {task!r}; use 'tracking' or 'positioning'")
        self.references = references
        self.task = task
        self.settings = NmpcSettings() if settings is None else settings
        if not isinstance(self.settings, NmpcSettings):
            raise TypeError(f"settings: expected NmpcSettings, got {type(self.settings).__name__}")
        self.sample_time = float(self.settings.sample_time)
        self._problem: _Problem | None = None

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without its built problem (a process of a batch's pool builds its own: it is deterministic)."""
        return {**self.__dict__, "_problem": None}

    @property
    def problem(self) -> _Problem:
        """The NLP and its IPOPT solver, built on first use and kept."""
        if self._problem is None:
            self._problem = _Problem(self.settings)
        return self._problem

    def prediction_model(self) -> Any:
        """The one-step prediction model F(x, u) (a ``casadi.Function``: 6 states, 2 inputs in, 6 states out)."""
        return self.problem.model

    def initial_memory(self, t0: float, x0: np.ndarray) -> Any:
        """The cold start: no previous solution, no failed solve yet."""
        return NmpcMemory()

    def horizon_references(self, t: float, references: Any = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The reference samples of the problem at ``t``: see :func:`reference_samples` (times t + k T0, k = 0..N)."""
        refs = self.references if references is None else references
        times = float(t) + self.sample_time * np.arange(self.settings.horizon + 1)
        return reference_samples(refs, times)

    def solve(self, t: float, x: np.ndarray, memory: NmpcMemory | None = None, references: Any = None) -> NmpcSolution:
        """Solve the optimal control problem at ``(t, x)`` for one state.

        Parameters
        ----------
        t : float
            Sample time instant, seconds.
        x : ndarray, shape (6,)
            Measured chained state.
        memory : NmpcMemory, optional
            The previous sample's warm start (None or ``NmpcMemory()``: cold start).
        references : References, optional
            Instead of the controller's (one member's references in a batch).

        Returns
        -------
        NmpcSolution
        """
        P = self.problem
        N = P.N
        x = np.asarray(x, dtype=float).reshape(6)
        memory = NmpcMemory() if memory is None else memory
        Xr, Ur_all, defined = self.horizon_references(t, references)
        Ur = Ur_all[:N]
        p = np.concatenate([x, Xr.ravel(), Ur.ravel(), defined.astype(float)])
        if memory.w is not None:
            w0, lam_x0, lam_g0 = memory.w.copy(), memory.lam_x, memory.lam_g
            w0[:6] = x  # the plan starts where the plant is
        else:
            U0 = np.clip(Ur, -P.u_bound, P.u_bound)
            w0 = np.concatenate([P.rollout(x, U0).ravel(), U0.ravel()])
            lam_x0, lam_g0 = np.zeros(P.nw), np.zeros(P.ng)
        args = {"x0": w0, "p": p, "lbx": P.lbw, "ubx": P.ubw, "lbg": P.zeros_g, "ubg": P.zeros_g,
                "lam_x0": lam_x0, "lam_g0": lam_g0}
        start = time.perf_counter()
        try:
            sol = P.solver(**args)
            stats = P.solver.stats()
            w = np.asarray(sol["x"], dtype=float).reshape(-1)
            lam_x = np.asarray(sol["lam_x"], dtype=float).reshape(-1)
            lam_g = np.asarray(sol["lam_g"], dtype=float).reshape(-1)
            cost = float(sol["f"])
            success = bool(stats.get("success", False))
            iterations = int(stats.get("iter_count", -1))
            status = str(stats.get("return_status", "unknown"))
        except RuntimeError as exc:  # an evaluation error inside IPOPT: treat as a failed solve
            w, lam_x, lam_g = np.full(P.nw, np.nan), np.zeros(P.nw), np.zeros(P.ng)
            cost, success, iterations, status = np.nan, False, -1, f"error: {str(exc).splitlines()[0]}"
        elapsed = time.perf_counter() - start
        failures = memory.failures + (0 if success else 1)
        if not np.all(np.isfinite(w)):
            # no usable iterate: the previous plan moved on (it starts at this sample), else the cold guess
            w, lam_x, lam_g = w0, np.zeros(P.nw), np.zeros(P.ng)
        X, U = P.split(w)
        u = np.clip(U[0], -P.u_bound, P.u_bound)
        w_next, lam_x_next, lam_g_next = P.shifted(w, lam_x, lam_g)
        if not success:  # do not warm start from multipliers of a failed solve
            lam_x_next, lam_g_next = np.zeros(P.nw), np.zeros(P.ng)
        nxt = NmpcMemory(w=w_next, lam_x=lam_x_next, lam_g=lam_g_next, failures=failures)
        return NmpcSolution(u=u, states=X.copy(), inputs=U.copy(), cost=cost, success=success,
                            iterations=iterations, solve_time=elapsed, status=status, memory=nxt)

    def evaluate(self, t: float | np.ndarray, x: np.ndarray, refs: Mapping[str, np.ndarray | None],
                 memory: Any = None) -> Evaluation:
        """The first input of the optimal plan from ``(t, x)``; ``refs`` is not used (it reads its references).

        ``x`` of shape ``(6,)``: one solve. ``x`` of shape ``(..., 6)``: one solve per member
        (a loop); the memory is then a list with one :class:`NmpcMemory` per member (None:
        cold starts) and each member uses ``references.member(i)``.
        """
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (6,):
            raise ValueError(f"x: expected the chained state, shape (..., 6), got shape {x.shape}")
        if x.ndim == 1:
            sol = self.solve(float(np.asarray(t).reshape(-1)[0]), x, memory)
            return Evaluation(u=sol.u, signals=self._signals(sol), memory=sol.memory)
        shape = x.shape[:-1]
        flat = x.reshape(-1, 6)
        B = flat.shape[0]
        times = np.broadcast_to(np.asarray(t, dtype=float), shape).reshape(-1)
        memories = list(memory) if isinstance(memory, (list, tuple)) else [None] * B
        if len(memories) != B:
            raise ValueError(f"memory: {len(memories)} memories for a batch of {B} states")
        batched = any(getattr(r, "batch_shape", ()) != () for r in self.references if r is not None)
        u = np.empty((B, 2))
        signals = {name: np.empty(B) for name in self.signal_names}
        out_memory = []
        for i in range(B):
            refs_i = self.references.member(i) if batched else None
            sol = self.solve(float(times[i]), flat[i], memories[i], refs_i)
            u[i] = sol.u
            for name, value in self._signals(sol).items():
                signals[name][i] = value
            out_memory.append(sol.memory)
        return Evaluation(u=u.reshape(shape + (2,)), signals={k: v.reshape(shape) for k, v in signals.items()},
                          memory=out_memory)

    @staticmethod
    def _signals(sol: NmpcSolution) -> dict[str, np.ndarray]:
        return {"solve_time": np.asarray(sol.solve_time), "nmpc_cost": np.asarray(sol.cost),
                "solver_ok": np.asarray(1.0 if sol.success else 0.0),
                "failed_solves": np.asarray(float(sol.memory.failures))}

    def with_input_limits(self, limits: Mapping[str, float]) -> NmpcController:
        """The same controller with ``[limits]`` as bounds inside the optimisation (the smaller bound wins)."""
        unknown = [k for k in limits if k not in self.input_names]
        if unknown:
            raise ValueError(f"limits: no input named {', '.join(map(repr, unknown))}; the inputs are u1, u2")
        s = self.settings

        def merged(own: float | None, extra: float | None) -> float | None:
            return own if extra is None else (extra if own is None else min(own, extra))

        settings = replace(s, u1_max=merged(s.u1_max, limits.get("u1")), u2_max=merged(s.u2_max, limits.get("u2")))
        return NmpcController(self.references, self.task, settings)

    def describe(self) -> dict[str, Any]:
        import dataclasses

        return {**super().describe(), "task": self.task, "settings": dataclasses.asdict(self.settings),
                "formulation": "multiple shooting, exact zero-order-hold model, IPOPT (CasADi nlpsol)"}

    def __repr__(self) -> str:
        s = self.settings
        return f"NmpcController(horizon={s.horizon}, sample_time={s.sample_time:g}, task={self.task!r})"


def nmpc_from_scenario(scenario: Any) -> NmpcController:
    """The NMPC controller of a scenario: its references, task and ``[controllers.nmpc]`` table.

    Parameters
    ----------
    scenario : Scenario
        The validated scenario.

    Returns
    -------
    NmpcController

    Raises
    ------
    ScenarioError
        A key of ``[controllers.nmpc]`` is wrong, or its ``sample_time`` differs from
        ``simulation.sample_time``.
    """
    values = read_options(scenario, "nmpc", OPTIONS)
    source = getattr(scenario, "source", "<dict>")
    sim_T0 = getattr(getattr(scenario, "simulation", None), "sample_time", None)
    T0 = values["sample_time"]
    if T0 is None:
        T0 = sim_T0 if sim_T0 is not None else DEFAULT_SAMPLE_TIME
    elif sim_T0 is not None and abs(T0 - sim_T0) > 1e-12 * T0:
        raise ScenarioError(f"{source}: controllers.nmpc.sample_time: {T0:g} s differs from simulation.sample_time "
                            f"= {sim_T0:g} s; use the same sample time (or leave controllers.nmpc.sample_time out)")
    values["sample_time"] = float(T0)
    settings = NmpcSettings(**values)
    return NmpcController(scenario.references(), scenario.task, settings)


register_controller("nmpc", nmpc_from_scenario, options=OPTIONS)
