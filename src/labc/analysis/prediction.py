"""Predicting the singularity before any simulation (``labc analyze``).

With u1 = D (eq. (18)) the xi1 error obeys the linear ODE (19) exactly, so

    D(t) = xi1_ref''(t) + k11 e1'(t) + k10 e1(t)

is known in closed form from the initial state, the gains and xi1_ref alone: its zeros are
found by the shared crossing analysis (:mod:`labc.analysis.crossings`), the very zeros the
engines stop at. Likewise e2 = xi2_ez - xi2 obeys (21) from its initial values, and e3 the
linear cascade e3'' + k31 e3' + k30 e3 = e2 u1 with a known forcing, so
N = xi3_ref'' + k31 e3' + k30 e3 at each zero of D is known too, and each zero gets the
verdict a run would give it (singular, removable, undetermined) at the run's tolerance.
The prediction of N holds for the paper's law until its first singular crossing (after
which the closed loop has no solution), and for any law while the errors stay at zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from labc.analysis.closed_form import error_solution, pole_ordering_holds
from labc.analysis.crossings import SCAN_POINTS, Zero, first_stop
from labc.controllers import LabcController, sacrificed_variable
from labc.scenario import Scenario


@dataclass
class Prediction:
    """What :func:`predict` finds for a scenario, without simulating it.

    Attributes
    ----------
    zeros : list of Zero
        Every zero of D on [0, duration], judged with the predicted N.
    bounded : bool
        The law keeps xi2_ez bounded (damped, planned): no zero stops a run.
    rtol, atol : float
        The tolerances the verdicts are for (the scenario's; 0 for a sampled run's exact flow).
    """

    scenario: str
    task: str
    law: str
    duration: float
    zeros: list[Zero]
    bounded: bool
    min_abs_D: float
    min_abs_D_time: float
    poles: dict[str, list[complex]]
    ordering_holds: bool
    rest_to_rest: bool
    rtol: float
    atol: float
    notes: list[str] = field(default_factory=list)
    stops_at_start: bool = False

    @property
    def d_zero_crossings(self) -> list[float]:
        """Times of the sign changes of D on [0, duration], ascending (seconds)."""
        return [z.time for z in self.zeros if z.kind == "crossing"]

    @property
    def crossings(self) -> list[Zero]:
        """Alias of :attr:`zeros`."""
        return self.zeros

    @property
    def stop(self) -> Zero | None:
        """The zero where a continuous run of this scenario stops (None: it passes them all).

        D = 0 at t = 0 with the paper's ratio stops a run at once whatever N is: xi2_ez = N/D
        has no value to start from.
        """
        if self.stops_at_start and self.zeros:
            return self.zeros[0]
        return first_stop(self.zeros, self.bounded)

    @property
    def doubtful(self) -> Zero | None:
        """The first undetermined zero before :attr:`stop` (a run may stop there), if any."""
        stop = self.stop
        if self.bounded or self.stops_at_start:
            return None
        return next((z for z in self.zeros if z.verdict == "undetermined" and (stop is None or z.time < stop.time)),
                    None)

    @property
    def first_singular(self) -> Zero | None:
        """The first zero judged singular (N bounded away from zero there)."""
        return next((z for z in self.zeros if z.verdict == "singular"), None)

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``labc analyze --json``."""
        stop = self.stop
        first = self.first_singular
        return {
            "scenario": self.scenario,
            "task": self.task,
            "law": self.law,
            "duration": self.duration,
            "d_zero_crossings": self.d_zero_crossings,
            "zeros": [z.to_dict() for z in self.zeros],
            "crossings": [z.to_dict() for z in self.zeros],
            "first_singular_crossing": None if first is None else first.time,
            "run_stops_at": None if stop is None else stop.time,
            "run_may_stop_at": None if self.doubtful is None else self.doubtful.time,
            "singular": stop is not None,
            "bounded_law": self.bounded,
            "verdict_tolerances": {"rtol": self.rtol, "atol": self.atol},
            "min_abs_D": self.min_abs_D,
            "min_abs_D_time": self.min_abs_D_time,
            "poles": {k: [[z.real, z.imag] for z in v] for k, v in self.poles.items()},
            "ordering_holds": self.ordering_holds,
            "rest_to_rest": self.rest_to_rest,
            "notes": self.notes,
        }


def denominator_closed_form(scenario: Scenario, t: np.ndarray) -> np.ndarray:
    """D(t) along the closed loop of a scenario, known before simulating.

    Parameters
    ----------
    scenario : Scenario
        The scenario (initial state, gains, xi1_ref, limits).
    t : array_like
        Times, seconds.

    Returns
    -------
    ndarray
        D at ``t``.
    """
    return _trajectory(scenario).value(np.asarray(t, dtype=float))


def _controller(scenario: Scenario) -> LabcController:
    controller = scenario.build_controller()
    if not isinstance(controller, LabcController):
        raise TypeError(f"predict: the prediction is for the LABC controller, not {scenario.controller!r}")
    return controller


def _trajectory(scenario: Scenario):
    return _controller(scenario).denominator_trajectory(scenario.references(), 0.0,
                                                        np.array(scenario.initial_state), scenario.duration)


def _predicted_errors(scenario: Scenario, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """e3 and e3' at the given (ascending) times from the closed-form e1, e2 and the linear e3 cascade.

    The cascade e3'' + k31 e3' + k30 e3 = e2 u1 is exact for the paper's ratio; the other
    rules add M eps^2 / (D^2 + eps^2), which is zero while the errors are (planned references).
    """
    g = scenario.gains
    refs = scenario.references()
    y0 = np.array(scenario.initial_state, dtype=float)
    r1, r3 = refs.xi1.derivatives(0.0, 4), refs.xi3.derivatives(0.0, 4)
    r2 = refs.xi2.derivatives(0.0, 2) if scenario.law.sacrificed == "planned" else None
    with np.errstate(all="ignore"):
        sv0 = sacrificed_variable(y0, r1, r3, g, scenario.law, r2)
    e3_0, e3d_0 = r3[0] - y0[2], r3[1] - y0[5]
    if not np.isfinite(sv0.xi2_ez):
        return np.full(len(times), np.nan), np.full(len(times), np.nan)
    e2_0, e2d_0 = float(sv0.xi2_ez - y0[1]), float(sv0.xi2_ez_dot - y0[4])
    D = _trajectory(scenario).value
    if e2_0 == 0.0 and e2d_0 == 0.0:
        forcing = None  # e2 stays zero: the cascade is homogeneous
    else:
        def forcing(t: float) -> float:
            return float(error_solution(g.k20, g.k21, e2_0, e2d_0, t)[0] * D(np.array([t]))[0])

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        drive = 0.0 if forcing is None else forcing(t)
        return np.array([y[1], -g.k31 * y[1] - g.k30 * y[0] + drive])

    if forcing is None and e3_0 == 0.0 and e3d_0 == 0.0:
        return np.zeros(len(times)), np.zeros(len(times))
    sol = solve_ivp(rhs, (0.0, max(float(times[-1]), 1e-12)), [e3_0, e3d_0], method="DOP853", rtol=1e-12,
                    atol=1e-15, dense_output=True)
    e3 = sol.sol(times)
    return e3[0], e3[1]


#: Zeros judged in one go; past this many, the N prediction stops after the first singular zero.
JUDGED_AT_ONCE = 100


def _batches(count: int, bounded: bool) -> list[tuple[int, int]]:
    """Index ranges of the zeros judged together: all at once when few (or when nothing stops a run)."""
    if count <= JUDGED_AT_ONCE or bounded:
        return [(0, count)] if count else []
    edges = list(range(0, count, JUDGED_AT_ONCE)) + [count]
    return list(zip(edges[:-1], edges[1:]))


def predict(scenario: Scenario, scan_points: int = SCAN_POINTS) -> Prediction:
    """Predict every zero of D and its verdict for a scenario, without simulating.

    Parameters
    ----------
    scenario : Scenario
        A scenario with the LABC controller. D is exact for every law (with a limit on u1
        the decoupled xi1 subsystem is integrated instead of solved in closed form).
    scan_points : int
        Points of the scan of D over the horizon (the engines use the default).

    Returns
    -------
    Prediction
    """
    controller = _controller(scenario)
    refs = scenario.references()
    g = scenario.gains
    T = scenario.duration
    sim = scenario.simulation
    rtol, atol = sim.rtol, sim.atol  # the prediction is for the continuous loop at the scenario's tolerances
    trajectory = _trajectory(scenario)
    zeros = trajectory.zeros(scan_points)
    t = np.linspace(0.0, T, scan_points)
    D = trajectory.value(t)
    notes: list[str] = []
    judged: list[Zero] = []
    bounded = bool(controller.singularity.bounded)
    structural = controller.structurally_removable(refs)
    unjudged = 0
    for first, last in _batches(len(zeros), bounded):
        batch = zeros[first:last]
        # N at every zero (intervals: at their ends and middle) from the predicted e3.
        probes = sorted({p for z in batch for p in ((z.time,) if z.kind != "interval"
                                                     else (z.time, 0.5 * (z.time + z.end), z.end))})
        probes_arr = np.array(probes)
        e3, e3d = _predicted_errors(scenario, probes_arr)
        r3 = refs.xi3.derivatives(probes_arr, 4)
        N = r3[2] + g.k31 * e3d + g.k30 * e3
        state = np.zeros((len(probes), 6))
        state[:, 2], state[:, 5] = r3[0] - e3, r3[1] - e3d
        err = controller.numerator_error(probes_arr, state, {"xi3": r3}, rtol, atol)
        at = {p: i for i, p in enumerate(probes)}
        for z in batch:
            keys = (z.time,) if z.kind != "interval" else (z.time, 0.5 * (z.time + z.end), z.end)
            i = max((at[k] for k in keys), key=lambda j: abs(N[j]) if np.isfinite(N[j]) else np.inf)
            n = float(N[i]) if np.isfinite(N[i]) else None
            judged.append(z.judged(n, float(err[i]), structural))
        if last < len(zeros) and first_stop(judged, bounded) is not None:
            unjudged = len(zeros) - last  # the loop ends at its first singular zero: the rest is not judged
            judged += zeros[last:]
            break
    if unjudged:
        notes.append(f"{unjudged} later zeros of D are not judged: the closed loop ends at the first singular one, "
                     f"and predicting N past it for {len(zeros)} zeros would cost more than it tells")
    bounded = bool(controller.singularity.bounded)
    if scenario.law.sacrificed == "planned":
        notes.append("planned references start at the initial state: the errors stay zero, N = xi2_ref D, and "
                     "every zero of D is removable by construction")
    if scenario.law.sacrificed == "damped":
        notes.append(f"damped sacrificed variable: xi2_ez stays bounded by abs(N)/(2 eps) with eps = "
                     f"{scenario.law.epsilon:g}; N at the zeros is predicted without the damping term")
    stop = first_stop(judged, bounded)
    if stop is not None and any(z.time > stop.time for z in judged) and not sim.sampled:
        notes.append("with the paper's law the closed loop ends at the first zero it cannot pass; the later zeros "
                     "are those of D alone (N there is predicted as if the loop went on)")
    if scenario.law.u1_max is not None and float(np.max(np.abs(D))) > scenario.law.u1_max:
        notes.append(f"abs(D) reaches {float(np.max(np.abs(D))):.3g} > limits.u1 = {scenario.law.u1_max:g}: u1 "
                     "saturates; D is that of the saturated xi1 subsystem")
    if sim.sampled:
        notes.append("predictions are for the continuous closed loop; the sampled controller sees each crossing "
                     "between two samples, and judges it against rounding only (its plant moves by the exact "
                     "flow), so more of its zeros come out singular than here")
    notes.append(f"verdicts at rtol = {rtol:g}, atol = {atol:g}: N is 'undetermined' where it is within its "
                 "rounding and integration error of zero")
    from labc.simulate import reference_notes

    notes += reference_notes(scenario)
    from labc.analysis.design import rest_to_rest

    if rest_to_rest(scenario):
        notes.append("rest-to-rest positioning without a plan (xi1'(0) = 0, xi1(0) != 0): D = xi1'' must change "
                     "sign before xi1 comes to rest, for any gains (docs/singularity.md)")
    i_min = int(np.argmin(np.abs(D)))
    min_abs_D, min_time = float(abs(D[i_min])), float(t[i_min])
    if zeros:  # D is zero somewhere: the grid's smallest sample would understate that
        min_abs_D, min_time = 0.0, float(zeros[0].time)
    at_start = bool(not bounded and D[0] == 0.0 and judged and judged[0].time == 0.0)
    if at_start:
        notes.append("D = 0 at t = 0: the paper's xi2_ez = N/D has no value to start from, so a run stops at once")
    meaning = scenario.build_plant().crossing_meaning()
    if meaning is not None and judged:
        notes.append(meaning)
    return Prediction(
        scenario=scenario.name, task=scenario.task, law=scenario.law.sacrificed, duration=T, zeros=judged,
        bounded=bounded, min_abs_D=min_abs_D, min_abs_D_time=min_time,
        poles={f"e{i}": [complex(z) for z in g.poles(i)] for i in (1, 2, 3)},
        ordering_holds=pole_ordering_holds(g), rest_to_rest=rest_to_rest(scenario), rtol=rtol, atol=atol,
        notes=notes, stops_at_start=at_start,
    )
