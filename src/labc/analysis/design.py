"""Gain design: poles or (natural frequency, damping) to gains and back, and a search for
xi1 gains whose D = xi1'' has no zero crossing on the horizon.

Error equation i is ``e'' + k_i1 e' + k_i0 e = 0``, whose characteristic polynomial
``s^2 + k_i1 s + k_i0 = (s - p1)(s - p2) = s^2 + 2 zeta wn s + wn^2``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from labc.analysis.closed_form import pole_ordering_holds
from labc.controllers import Gains
from labc.scenario import Scenario

#: Tolerance of "converged on the horizon" in the search: abs(e1(T)) and abs(e1'(T)) below it.
CONVERGENCE_TOLERANCE = 1e-3


def gains_from_poles(p1: complex, p2: complex) -> tuple[float, float]:
    """(k0, k1) of the error equation with poles ``p1``, ``p2``.

    Parameters
    ----------
    p1, p2 : complex
        Two real poles, or a complex-conjugate pair, with negative real parts.

    Returns
    -------
    tuple of float
        ``(k0, k1) = (p1 p2, -(p1 + p2))``.

    Raises
    ------
    ValueError
        A pole is not in the open left half-plane, or complex poles are not conjugate.
    """
    p1, p2 = complex(p1), complex(p2)
    if p1.real >= 0 or p2.real >= 0:
        raise ValueError(f"poles {p1}, {p2}: both need a negative real part for a stable error equation")
    if abs(p1.imag + p2.imag) > 1e-12 * max(1.0, abs(p1)) or (p1.imag != 0 and abs(p1.real - p2.real) > 1e-12):
        raise ValueError(f"poles {p1}, {p2}: complex poles must come as a conjugate pair")
    return float((p1 * p2).real), float(-(p1 + p2).real)


def gains_from_frequency(wn: float, zeta: float) -> tuple[float, float]:
    """(k0, k1) = (wn^2, 2 zeta wn) from natural frequency (rad/s) and damping ratio."""
    if not wn > 0 or not zeta > 0:
        raise ValueError(f"wn = {wn}, zeta = {zeta}: both must be > 0")
    return float(wn * wn), float(2 * zeta * wn)


def poles_from_gains(k0: float, k1: float) -> tuple[complex, complex]:
    """Roots of ``s^2 + k1 s + k0`` (closed form: no rounding noise on repeated or real roots)."""
    from labc.controllers.labc import quadratic_roots

    r = quadratic_roots(float(k0), float(k1))
    return complex(r[0]), complex(r[1])


def frequency_from_gains(k0: float, k1: float) -> tuple[float, float]:
    """(wn, zeta) of ``s^2 + k1 s + k0`` (k0 > 0)."""
    if not k0 > 0:
        raise ValueError(f"k0 = {k0} must be > 0")
    wn = float(np.sqrt(k0))
    return wn, float(k1 / (2 * wn))


@dataclass
class GainSearch:
    """Outcome of :func:`search_crossing_free_gains`."""

    found: bool
    gains: Gains | None
    reason: str
    candidates: int

    def to_dict(self) -> dict:
        """Plain data."""
        return {"found": self.found, "gains": None if self.gains is None else self.gains.as_dict(),
                "reason": self.reason, "candidates": self.candidates}


def rest_to_rest(scenario: Scenario) -> bool:
    """True for positioning from rest in xi1 towards the origin (xi1'(0) = 0, xi1(0) != 0), without a plan."""
    return (scenario.task == "positioning" and scenario.plan is None and scenario.xi_dot0[0] == 0.0
            and scenario.xi0[0] != 0.0)


def search_crossing_free_gains(
    scenario: Scenario,
    wn_range: tuple[float, float] = (0.02, 20.0),
    zeta_range: tuple[float, float] = (0.3, 5.0),
    samples: int = 48,
    tolerance: float = CONVERGENCE_TOLERANCE,
) -> GainSearch:
    """Search xi1 gains (k10, k11) for which D has no zero crossing on [0, duration] and e1 converges.

    Only k10, k11 enter D (eq. (19) is closed by u1 = D alone), so the search is over the e1
    equation's (wn, zeta) on a log/linear grid. The scenario's own gains are returned when
    they qualify. Otherwise, among the gains whose min abs(D) is at least half the best
    (xi2_ez = N/D and u2 ~ 1/D^3 stay moderate), it returns the fastest e1, with e3 gains
    kept if the pole ordering of Remarks 3/6 holds and otherwise scaled to be twice as fast.

    Parameters
    ----------
    scenario : Scenario
        Initial state, xi1_ref, horizon.
    wn_range, zeta_range : tuple of float
        Search ranges of natural frequency (rad/s) and damping ratio.
    samples : int
        Grid points per axis.
    tolerance : float
        Converged means abs(e1(T)) < tolerance and abs(e1'(T)) < tolerance.

    Returns
    -------
    GainSearch
        ``found = False`` with the reason when no gains qualify; for rest-to-rest
        positioning this is proven impossible (docs/singularity.md).
    """
    from labc.analysis.closed_form import error_solution
    from labc.analysis.crossings import EPS, ERROR_FACTOR, find_zeros

    T = scenario.duration
    if rest_to_rest(scenario):
        bound = abs(scenario.xi0[0]) / (1.0 + T)
        if tolerance < bound:
            return GainSearch(False, None, (
                "rest-to-rest positioning: D = xi1'' must change sign before xi1 can come to rest, for any gains; "
                f"without a crossing, abs(xi1(T)) or abs(xi1'(T)) stays above abs(xi1(0))/(1 + T) = {bound:.3g} "
                "(proof in docs/singularity.md); use a [plan] instead"), 0)
    ref1 = scenario.references().xi1
    t = np.linspace(0.0, T, 4001)
    r1 = ref1.derivatives(t, 2)
    m1 = ref1.magnitudes(t, 2)
    r0 = ref1.derivatives(0.0, 1)
    e0, ed0 = r0[0] - scenario.xi0[0], r0[1] - scenario.xi_dot0[0]

    def margin(k0: float, k1: float) -> float | None:
        """min abs(D) on the horizon if D has no zero (the shared crossing analysis) and e1 converges, else None."""
        e = error_solution(k0, k1, e0, ed0, t, magnitudes=True)
        D = r1[2] + k1 * e[1] + k0 * e[0]
        noise = ERROR_FACTOR * EPS * (m1[2] + k1 * e[4] + k0 * e[3])
        if abs(e[0][-1]) >= tolerance or abs(e[1][-1]) >= tolerance or find_zeros(t, D, noise):
            return None
        return float(np.min(np.abs(D)))

    current = margin(scenario.gains.k10, scenario.gains.k11)
    if current is not None:
        return GainSearch(True, scenario.gains, "the scenario's own gains already qualify (no crossing of D, "
                          f"e1 converged; min abs(D) = {current:.3g})", 1)
    candidates = []
    for wn in np.geomspace(*wn_range, samples):
        for zeta in np.linspace(*zeta_range, samples):
            k0, k1 = gains_from_frequency(wn, zeta)
            m = margin(k0, k1)
            if m is not None:
                rate = min(-p.real for p in poles_from_gains(k0, k1))
                candidates.append((m, rate, k0, k1))
    count = len(candidates)
    if not candidates:
        return GainSearch(False, None, (
            f"no (wn, zeta) in [{wn_range[0]:g}, {wn_range[1]:g}] x [{zeta_range[0]:g}, {zeta_range[1]:g}] "
            f"gives a D without zero crossing on [0, {T:g}] s and abs(e1), abs(e1') < {tolerance:g} at the end"), 0)
    # The fastest e1 among the gains that keep D at least half as far from zero as the best do:
    # fast convergence without trading away the distance from the singularity.
    best_margin = max(c[0] for c in candidates)
    best = max((c for c in candidates if c[0] >= 0.5 * best_margin), key=lambda c: c[1])
    _, _, k10, k11 = best
    gains = dataclasses.replace(scenario.gains, k10=k10, k11=k11)
    trial = dataclasses.replace(scenario, gains=gains)
    zeros = trial.build_controller().denominator_trajectory(trial.references(), 0.0,
                                                            np.array(trial.initial_state), T).zeros()
    if zeros:  # the grid of the search missed a zero that the full analysis sees
        return GainSearch(False, None, f"the best grid gains (k10 = {k10:.4g}, k11 = {k11:.4g}) still have a zero of D "
                          f"at t = {zeros[0].time:.6g} s on the full scan; widen the search", count)
    if not pole_ordering_holds(gains):
        slow1 = max(p.real for p in gains.poles(1))
        factor = 2.0 * slow1 / max(p.real for p in scenario.gains.poles(3))
        gains = dataclasses.replace(gains, k30=scenario.gains.k30 * factor**2, k31=scenario.gains.k31 * factor)
    return GainSearch(True, gains, f"{count} of {samples * samples} grid gains qualify; returned: the fastest e1 "
                      f"(decay rate {best[1]:.3g} 1/s) with min abs(D) = {best[0]:.3g} (best {best_margin:.3g})", count)
