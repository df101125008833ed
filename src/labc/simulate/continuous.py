"""Continuous-time closed loop: the plant and the LABC law integrated by ``solve_ivp``."""

from __future__ import annotations

from collections.abc import Callable


import numpy as np
from scipy.integrate import solve_ivp

from labc.errors import SimulationError
from labc.plants import chained_form_rhs
from labc.scenario import Scenario
from labc.simulate.common import ClosedLoop, crossings_on_grid, finish_result, output_signals
from labc.simulate.result import Result, Singularity
from labc.simulate.singularity import locate_d_crossing

DEFAULT_OUTPUT_STEP = 0.01


def output_grid(duration: float, step: float) -> np.ndarray:
    """Evenly spaced output times from 0 to ``duration`` inclusive, about ``step`` apart."""
    n = max(1, int(round(duration / step)))
    return np.linspace(0.0, duration, n + 1)


def simulate_continuous(scenario: Scenario, times: np.ndarray | None = None,
                        progress: Callable[[float], None] | None = None) -> Result:
    """Integrate the continuous closed loop of a scenario.

    The run stops (status ``"singular"``) when ``|xi2_ez|`` reaches
    ``simulation.max_xi2_ez``: xi2_ez = N/D has a pole at a zero crossing of D where N does
    not vanish, and u2 grows like 1/D^3 before D reaches zero, so waiting for D = 0 would
    leave the integrator stalled. D -> 0 with N/D -> 0 (convergence) keeps xi2_ez bounded
    and is not reported. The crossing time itself is then located on the xi1 subsystem
    (:func:`labc.simulate.singularity.locate_d_crossing`).

    Parameters
    ----------
    scenario : Scenario
        Validated scenario; its ``simulation`` settings choose method and tolerances.
    times : array_like, optional
        Output times (ascending, within [0, duration]); default: every ``output_step``.
    progress : callable, optional
        Called with the integrator's current time now and then (for a progress bar).

    Returns
    -------
    Result
    """
    sim = scenario.simulation
    loop = ClosedLoop.of(scenario)
    y0 = np.array(scenario.initial_state, dtype=float)
    limit = sim.max_xi2_ez

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        if progress is not None:
            progress(t)
        out = loop.control(t, y)
        return chained_form_rhs(y, out.u1, out.u2)

    def blow_up(t: float, y: np.ndarray) -> float:
        # Turns positive when |xi2_ez| passes the limit (for the ratio N/D: |N| = limit |D|).
        sv = loop.sacrificed_variable(t, y)
        if scenario.law.sacrificed == "ratio":
            return float(abs(sv.N) - limit * abs(sv.D))
        return float(abs(sv.xi2_ez) - limit)

    blow_up.terminal = True  # type: ignore[attr-defined]
    blow_up.direction = 1  # type: ignore[attr-defined]

    t_grid = output_grid(scenario.duration, sim.output_step or DEFAULT_OUTPUT_STEP) if times is None else times
    singularity = None
    if blow_up(0.0, y0) >= 0:
        t_out, states = np.array([0.0]), y0[None, :]
        singularity = _singularity(loop, scenario, 0.0, y0)
    else:
        options = {"max_step": sim.max_step} if sim.max_step else {}
        sol = solve_ivp(rhs, (0.0, scenario.duration), y0, method=sim.method, t_eval=t_grid, rtol=sim.rtol,
                        atol=sim.atol, events=blow_up, **options)
        t_out, states = sol.t, sol.y.T
        if sol.status == 1:
            t_stop, y_stop = float(sol.t_events[0][0]), sol.y_events[0][0]
            t_out, states = np.append(t_out, t_stop), np.vstack([states, y_stop])
            singularity = _singularity(loop, scenario, t_stop, y_stop)
        elif sol.status == -1:
            if len(t_out) == 0:
                raise SimulationError(f"integrator failed at t = 0: {sol.message}; try method = 'Radau'")
            y_last = states[-1]
            z = loop.control(t_out[-1], y_last).xi2_ez
            if not np.isfinite(z) or abs(z) > 1e3:
                singularity = _singularity(loop, scenario, float(t_out[-1]), y_last)
            else:
                raise SimulationError(
                    f"integrator stopped at t = {t_out[-1]:.4f} s: {sol.message}; "
                    "try simulation.method = 'Radau' or looser rtol/atol"
                )

    r1, r3 = loop.reference_derivatives(t_out)
    law = loop.control(t_out, states)
    signals = output_signals(loop, t_out, states, u1=law.u1, u2=law.u2, D=law.D, N=law.N, xi2_ez=law.xi2_ez,
                             r1=r1, r3=r3)
    stop = len(t_out) - 1 if singularity is not None else len(t_out)  # the stop row is not a crossing
    crossings = crossings_on_grid(t_out[:stop], law.D[:stop], law.N[:stop])
    if singularity is not None:
        crossings.append({"time": singularity.time, "N": singularity.N, "singular": True})
    return finish_result(scenario, signals, {"kind": "continuous", "method": sim.method, "rtol": sim.rtol,
                                             "atol": sim.atol}, singularity, crossings)


def _singularity(loop: ClosedLoop, scenario: Scenario, t: float, y: np.ndarray) -> Singularity:
    law = loop.control(t, y)
    crossing = locate_d_crossing(loop, t, float(y[0]), float(y[3]), scenario.duration + 10.0)
    return Singularity(time=t if crossing is None else crossing, detected_at=t, state=[float(v) for v in y],
                       D=float(law.D), N=float(law.N))
