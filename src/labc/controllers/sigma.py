"""Discontinuous positioning by a sigma-process (baseline ``sigma``).

A positioning baseline whose law has no D = xi1'' in a denominator. It follows the
sigma-process of Astolfi, "Discontinuous control of nonholonomic systems", Systems &
Control Letters 27, 1996, 37-45 (one of the discontinuous stabilisers the paper cites),
written here for the second-order chained form. xi1 is steered to the origin without
ever crossing zero, and xi3 is replaced by the scaled coordinate ``z = xi3 / xi1``:

1. ``u1 = -(lam + gam) xi1' - lam gam xi1``: with ``s = xi1' + lam xi1`` this is
   ``s' = -gam s``, so ``xi1(t) = A e^{-lam t} + B e^{-gam t}`` with real rates. For
   ``gam > lam`` it vanishes at a t > 0 only where ``e^{(gam - lam) t} = -B / A``, so it
   keeps its sign for all t >= 0 when ``-B / A < 1`` (from rest, ``xi1'(0) = 0``:
   ``A = gam xi1(0) / (gam - lam)``, ``B = -lam xi1(0) / (gam - lam)``, ``-B / A = lam / gam < 1``:
   it never does).
2. On ``s = 0`` (``xi1' = -lam xi1``, ``u1 = lam^2 xi1``) the scaled coordinate obeys the
   linear time-invariant equation ``z'' = 2 lam z' - lam^2 z + lam^2 xi2`` (from
   ``xi3'' = xi2 u1`` and ``xi3 = xi1 z``). With ``xi2'' = u2`` the system of
   ``(z, z', xi2, xi2')`` is controllable, and the linear feedback
   ``u2 = -(g0 z + g1 z' + g2 xi2 + g3 xi2')`` places its poles. Off ``s = 0`` the same
   feedback acts on the exact z (measured from the state: ``z' = (xi3' - xi1' z) / xi1``),
   and s decays exponentially (a cascade).

Then ``xi1 = O(e^{-lam t})``, ``xi3 = xi1 z`` and ``xi2`` converge exponentially.

**Requirement:** ``xi1 != 0`` along the run (the law divides by xi1: the sigma-process is
discontinuous at xi1 = 0). A run that starts at xi1 = 0, or whose xi1 would cross zero,
is singular (the signal ``sigma_xi1``, with ``sigma_xi3`` as numerator). Near the end the
ratio xi3 / xi1 of two vanishing numbers magnifies the integration error of xi3 by
1 / abs(xi1): the run's tolerances bound how long the law can be followed (in the positioning
sample of ``docs/claims.md`` 2 % of the runs diverge so, and 9 % are singular where xi1
crosses zero).

**Default gains:** ``lam = sqrt(k10)`` (the natural frequency of LABC's xi1 error
equation), ``gam = 2 lam``, and ``g0..g3`` placing the poles of (z, z', xi2, xi2') at
the roots of LABC's ``(s^2 + k21 s + k20)(s^2 + k31 s + k30)``. The closed-loop
polynomial of the feedback is ``(s - lam)^2 (s^2 + g3 s + g2) + lam^2 (g1 s + g0)``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from labc.controllers.base import Controller, Evaluation, Requirement, SingularityInfo, register_controller
from labc.controllers.matching import is_hurwitz, quartic, scenario_gains
from labc.controllers.options import Option, read_options

#: The keys of ``[controllers.sigma]``.
SIGMA_OPTIONS: dict[str, Option] = {
    "lam": Option(None, meaning="rate of xi1's convergence (default sqrt(k10))"),
    "gam": Option(None, meaning="rate of s = xi1' + lam xi1 (default 2 lam)"),
    **{f"p{i}": Option(None, meaning=f"coefficient of s^{i} of the (z, xi2) closed-loop polynomial") for i in range(4)},
}


def sigma_gains(lam: float, p: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """Feedback ``(g0, g1, g2, g3)`` giving ``(s - lam)^2 (s^2 + g3 s + g2) + lam^2 (g1 s + g0)`` the coefficients ``p``.

    ``p = (p0, p1, p2, p3)`` of ``s^4 + p3 s^3 + p2 s^2 + p1 s + p0``.
    """
    p0, p1, p2, p3 = p
    g3 = p3 + 2.0 * lam
    g2 = p2 + 2.0 * lam * g3 - lam ** 2
    g1 = (p1 - lam ** 2 * g3 + 2.0 * lam * g2) / lam ** 2
    g0 = (p0 - lam ** 2 * g2) / lam ** 2
    return (g0, g1, g2, g3)


def sigma_core(x0, x1, x2, x3, x4, x5, lam, gam, g0, g1, g2, g3):
    """The sigma-process law's arithmetic, written once for every engine: ``(u1, u2, z, z')``.

    Plain arithmetic on numbers or NumPy arrays, so the python engines call it on arrays and
    the compiled engine (``labc.compiled``) ``numba.njit``-compiles this very function, as for
    LABC (:mod:`labc.controllers.labc_core`). It divides by ``x0 = xi1`` (inf or NaN at zero).

    Parameters
    ----------
    x0 .. x5 : float or ndarray
        The chained state (xi1, xi2, xi3, xi1', xi2', xi3').
    lam, gam, g0 .. g3 : float
        The rates and the feedback gains.
    """
    u1 = -(lam + gam) * x3 - lam * gam * x0
    z = x2 / x0
    zd = (x5 - x3 * z) / x0
    u2 = -(g0 * z + g1 * zd + g2 * x1 + g3 * x4)
    return u1, u2, z, zd


class SigmaController(Controller):
    """The sigma-process positioning law; see the module docstring.

    Parameters
    ----------
    lam, gam : float
        Rates of xi1 and of s = xi1' + lam xi1 (both > 0, distinct or equal).
    g : sequence of 4 floats
        ``(g0, g1, g2, g3)`` of ``u2 = -(g0 z + g1 z' + g2 xi2 + g3 xi2')``.
    """

    name = "sigma"
    signal_names = ("sigma_xi1", "sigma_xi3", "sigma_z", "sigma_z_dot")
    reference_orders: dict[str, int] = {}
    singularity = SingularityInfo(
        denominator="sigma_xi1", numerator="sigma_xi3", ratio="sigma_z",
        meaning="z = xi3 / xi1 of the sigma-process is unbounded where xi1 crosses zero with xi3 != 0",
    )
    summary_signals = {"sigma_xi1": "min"}

    def __init__(self, lam: float, gam: float, g: tuple[float, ...]) -> None:
        self.lam, self.gam = float(lam), float(gam)
        self.g = tuple(float(v) for v in g)

    def evaluate(self, t, x, refs, memory=None) -> Evaluation:
        x = np.asarray(x, dtype=float)
        xi1, xi3 = x[..., 0], x[..., 2]
        u1, u2, z, zd = sigma_core(*(x[..., i] for i in range(6)), self.lam, self.gam, *self.g)
        return Evaluation(u=np.stack(np.broadcast_arrays(u1, u2), axis=-1),
                          signals={"sigma_xi1": xi1, "sigma_xi3": xi3, "sigma_z": z, "sigma_z_dot": zd})

    def requirements(self, references: Any, t0: float, t1: float) -> list[Requirement]:
        """The sigma-process regulates to the origin: references other than zero are not followed."""
        t = np.linspace(t0, t1, 201)
        moving = any(np.any(np.asarray(references.evaluate(t, {n: 0})[n]) != 0) for n in ("xi1", "xi3"))
        return [Requirement("positioning to the origin (no references)", not moving,
                            "the references are not zero: the sigma-process ignores them" if moving else
                            "the task's references are zero")]

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "lam": self.lam, "gam": self.gam, "g": list(self.g)}

    def __repr__(self) -> str:
        return f"SigmaController(lam={self.lam}, gam={self.gam}, g={self.g})"


def sigma_from_scenario(scenario: Any) -> SigmaController:
    """The sigma-process law of a scenario: ``[controllers.sigma]``, defaults matched to ``[gains]``."""
    given = read_options(scenario, "sigma", SIGMA_OPTIONS)
    needs_gains = given["lam"] is None or any(given[f"p{i}"] is None for i in range(4))
    g = scenario_gains(scenario, "sigma") if needs_gains else {}
    lam = given["lam"] if given["lam"] is not None else math.sqrt(g["k10"])
    gam = given["gam"] if given["gam"] is not None else 2.0 * lam
    defaults = quartic(g.get("k20", 1.0), g.get("k21", 1.0), g.get("k30", 1.0), g.get("k31", 1.0))
    p = tuple(given[f"p{i}"] if given[f"p{i}"] is not None else defaults[i] for i in range(4))
    if not is_hurwitz(p):
        from labc.errors import ScenarioError

        raise ScenarioError(f"{scenario.source}: controllers.sigma.p0..p3: {p} do not make s^4 + p3 s^3 + p2 s^2 + "
                            "p1 s + p0 stable (Hurwitz); choose them from stable poles (or leave them out: the "
                            "defaults match [gains])")
    return SigmaController(lam, gam, sigma_gains(lam, p))  # type: ignore[arg-type]


register_controller("sigma", sigma_from_scenario, options=SIGMA_OPTIONS)
