"""Predicting the singularity before any simulation.

With u1 = D (eq. (18)) the xi1 error obeys the linear ODE (19) exactly, so

    D(t) = xi1_ref''(t) + k11 e1'(t) + k10 e1(t)

is known in closed form from the initial state, the gains and xi1_ref alone. Likewise
e2 = xi2_ez - xi2 obeys (21) from its initial values, and e3 obeys the linear cascade
e3'' + k31 e3' + k30 e3 = e2 u1 with a known forcing, so N = xi3_ref'' + k31 e3' + k30 e3 at
each zero of D is known too: a crossing is singular when N does not vanish there.
Everything here holds for the paper's law until its first singular crossing (after which
the closed loop has no solution), and for any law while the errors stay at zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from labc.analysis.closed_form import error_solution, pole_ordering_holds
from labc.controllers import Gains
from labc.scenario import Scenario
from labc.simulate.common import ClosedLoop

#: Points of the scan of D for sign changes (each bracket is then refined by brentq).
SCAN_POINTS = 40001
#: |D| below this fraction of its peak on the horizon is rounding noise, not a sign.
NOISE_FLOOR = 1e-12
#: |N| below this (relative to the scale of N on the horizon) counts as vanishing with D.
REMOVABLE_TOLERANCE = 1e-9


@dataclass
class Crossing:
    """A zero crossing of D and the predicted N there."""

    time: float
    N: float | None
    singular: bool | None

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return {"time": self.time, "N": self.N, "singular": self.singular}


@dataclass
class Prediction:
    """What :func:`predict` finds for a scenario, without simulating it."""

    scenario: str
    controller: str
    law: str
    duration: float
    crossings: list[Crossing]
    min_abs_D: float
    min_abs_D_time: float
    poles: dict[str, list[complex]]
    ordering_holds: bool
    rest_to_rest: bool
    notes: list[str] = field(default_factory=list)

    @property
    def d_zero_crossings(self) -> list[float]:
        """All crossing times of D on [0, duration], ascending (seconds)."""
        return [c.time for c in self.crossings]

    @property
    def first_singular(self) -> Crossing | None:
        """The first crossing at which N does not vanish (where the paper's law breaks)."""
        return next((c for c in self.crossings if c.singular), None)

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``labc analyze --json``."""
        first = self.first_singular
        return {
            "scenario": self.scenario,
            "controller": self.controller,
            "law": self.law,
            "duration": self.duration,
            "d_zero_crossings": self.d_zero_crossings,
            "crossings": [c.to_dict() for c in self.crossings],
            "first_singular_crossing": None if first is None else first.time,
            "singular": first is not None and self.law == "ratio",
            "min_abs_D": self.min_abs_D,
            "min_abs_D_time": self.min_abs_D_time,
            "poles": {k: [[z.real, z.imag] for z in v] for k, v in self.poles.items()},
            "ordering_holds": self.ordering_holds,
            "rest_to_rest": self.rest_to_rest,
            "notes": self.notes,
        }


def denominator_closed_form(scenario: Scenario, t: np.ndarray) -> np.ndarray:
    """D(t) from the closed-form solution of (19) (valid without a limit on u1).

    Parameters
    ----------
    scenario : Scenario
        The scenario (initial state, gains, xi1_ref).
    t : array_like
        Times, seconds.

    Returns
    -------
    ndarray
        D at ``t``.
    """
    t = np.asarray(t, dtype=float)
    g = scenario.gains
    ref1 = ClosedLoop.of(scenario).ref1
    r0 = ref1.derivatives(0.0, 1)
    e = error_solution(g.k10, g.k11, r0[0] - scenario.xi0[0], r0[1] - scenario.xi_dot0[0], t)
    return ref1.derivatives(t, 2)[2] + g.k11 * e[1] + g.k10 * e[0]


def _roots(func, t: np.ndarray, values: np.ndarray) -> list[float]:
    """Sign changes of sampled values, refined on the exact function."""
    nonzero = np.flatnonzero(values != 0.0)
    roots = [float(t[i]) for i in np.flatnonzero(values == 0.0)
             if 0 < i < len(t) - 1 and values[i - 1] * values[i + 1] < 0]
    signs = np.sign(values[nonzero])
    for a, b in zip(nonzero[:-1][signs[:-1] != signs[1:]], nonzero[1:][signs[:-1] != signs[1:]]):
        roots.append(float(brentq(func, t[a], t[b], xtol=1e-14, rtol=4 * np.finfo(float).eps, maxiter=200)))
    return sorted(roots)


def _predicted_N(scenario: Scenario, loop: ClosedLoop, times: np.ndarray) -> np.ndarray:
    """N at the given (ascending) times from the closed-form e1, e2 and the linear e3 cascade.

    The cascade e3'' + k31 e3' + k30 e3 = e2 u1 is exact for the paper's ratio; the other
    rules add M eps^2 / (D^2 + eps^2), which is zero while the errors are (planned references).
    """
    g = scenario.gains
    y0 = np.array(scenario.initial_state, dtype=float)
    sv0 = loop.sacrificed_variable(0.0, y0)
    if not np.isfinite(sv0.xi2_ez):
        return np.full(len(times), np.nan)
    e2_0, e2d_0 = float(sv0.xi2_ez - y0[1]), float(sv0.xi2_ez_dot - y0[4])
    r3_0 = loop.ref3.derivatives(0.0, 1)
    e3_0, e3d_0 = r3_0[0] - y0[2], r3_0[1] - y0[5]

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        e2 = error_solution(g.k20, g.k21, e2_0, e2d_0, t)[0]
        D = denominator_closed_form(scenario, t)
        return np.array([y[1], -g.k31 * y[1] - g.k30 * y[0] + e2 * D])

    sol = solve_ivp(rhs, (0.0, float(times[-1])), [e3_0, e3d_0], method="DOP853", rtol=1e-12, atol=1e-15,
                    dense_output=True)
    e3 = sol.sol(times)
    return loop.ref3.derivatives(times, 2)[2] + g.k31 * e3[1] + g.k30 * e3[0]


def predict(scenario: Scenario, scan_points: int = SCAN_POINTS) -> Prediction:
    """Predict the zero crossings of D and the singularity of a scenario, without simulating.

    Parameters
    ----------
    scenario : Scenario
        Any scenario. The prediction of D is exact for every law without a limit on u1
        (with a limit it holds while abs(D) stays below it: a note says so).
    scan_points : int
        Points of the scan for sign changes of D over the horizon.

    Returns
    -------
    Prediction
    """
    loop = ClosedLoop.of(scenario)
    g: Gains = scenario.gains
    T = scenario.duration
    t = np.linspace(0.0, T, scan_points)
    D = denominator_closed_form(scenario, t)
    scale = float(np.max(np.abs(D))) if len(D) else 0.0
    # Values at rounding level (a plan at rest after its horizon) are zeros, not crossings.
    D_scan = np.where(np.abs(D) <= NOISE_FLOOR * scale, 0.0, D)
    times = _roots(lambda s: float(denominator_closed_form(scenario, np.array([s]))[0]), t, D_scan)
    notes: list[str] = []
    # N on a coarse grid gives its scale; N at each crossing says whether it is removable.
    N_at, n_scale = np.array([]), 0.0
    if times:  # only needed where D crosses zero, and only up to the last crossing
        grid = np.union1d(np.linspace(0.0, times[-1], 2001), times)
        N_grid = _predicted_N(scenario, loop, grid)
        n_scale = float(np.nanmax(np.abs(N_grid))) if np.any(np.isfinite(N_grid)) else 0.0
        N_at = N_grid[np.searchsorted(grid, times)]
    crossings = []
    for time, n in zip(times, N_at):
        removable = bool(np.isfinite(n) and abs(n) <= REMOVABLE_TOLERANCE * max(n_scale, 1e-300))
        crossings.append(Crossing(time=time, N=float(n) if np.isfinite(n) else None, singular=not removable))
    if scenario.law.sacrificed == "planned":
        notes.append("planned references start at the initial state: the errors stay zero, N = xi2_ref D, and "
                     "every zero of D is removable")
    if scenario.law.sacrificed == "damped":
        notes.append(f"damped sacrificed variable: xi2_ez stays bounded by abs(N)/(2 eps) with eps = "
                     f"{scenario.law.epsilon:g}; N at crossings is predicted without the damping term")
    elif len(crossings) > 1 and scenario.law.sacrificed == "ratio":
        notes.append("with the paper's law the closed loop ends at the first singular crossing; later crossings "
                     "are those of D alone (N is predicted only up to the first)")
    if scenario.law.u1_max is not None and scale > scenario.law.u1_max:
        notes.append(f"abs(D) reaches {scale:.3g} > limits.u1 = {scenario.law.u1_max:g}: u1 saturates and the "
                     "closed-form D no longer holds from then on")
    if scenario.simulation.sampled:
        notes.append("predictions are for the continuous closed loop; the sampled controller sees each crossing "
                     "between two samples")
    i_min = int(np.argmin(np.abs(D)))
    rest = (scenario.controller == "positioning" and scenario.plan is None and scenario.xi_dot0[0] == 0.0
            and scenario.xi0[0] != 0.0)
    if rest:
        notes.append("rest-to-rest positioning (xi1'(0) = 0, xi1(0) != 0): D = xi1'' must change sign, for any "
                     "gains (docs/singularity.md)")
    return Prediction(
        scenario=scenario.name, controller=scenario.controller, law=scenario.law.sacrificed, duration=T,
        crossings=crossings, min_abs_D=float(abs(D[i_min])), min_abs_D_time=float(t[i_min]),
        poles={f"e{i}": [complex(z) for z in g.poles(i)] for i in (1, 2, 3)},
        ordering_holds=pole_ordering_holds(g), rest_to_rest=rest, notes=notes,
    )
