"""Sampled (digital) closed loop: controls computed every T0 and held in between.

Between samples the plant is advanced by its exact zero-order-hold flow
(:func:`labc.plants.zero_order_hold_step`), so the only approximation is the one a real
digital controller makes. xi2_ez' and xi2_ez'' are either the exact closed-loop
derivatives at the sample instant, or backward differences of past xi2_ez samples, as a
discrete derivative block would produce. Start-up of the backward differences:

* sample 0: xi2_ez' = 0 and xi2_ez'' = 0 (no history yet);
* sample 1: xi2_ez' = (z1 - z0)/T0, xi2_ez'' = 0;
* sample k >= 2: xi2_ez' = (z_k - z_{k-1})/T0, xi2_ez'' = (z_k - 2 z_{k-1} + z_{k-2})/T0^2.
"""

from __future__ import annotations


import numpy as np

from labc.controllers import second_input
from labc.plants import zero_order_hold_step
from labc.scenario import Scenario
from labc.simulate.common import ClosedLoop, crossing_between, finish_result, output_signals
from labc.simulate.result import Result, Singularity
from labc.simulate.singularity import locate_d_crossing


def sample_times(duration: float, sample_time: float) -> np.ndarray:
    """Sample instants 0, T0, 2 T0, ... up to ``duration`` (inclusive when it is a multiple)."""
    n = int(np.floor(duration / sample_time + 1e-9))
    return np.arange(n + 1) * sample_time


def simulate_sampled(scenario: Scenario) -> Result:
    """Simulate the digital LABC controller of a scenario (``simulation.sample_time`` = T0).

    A sign change of D between two samples is a zero crossing; it is singular when N does
    not change sign in the same interval. With ``on_singularity = "stop"`` the run ends at
    the first singular crossing; with ``"continue"`` it goes on and lists every crossing.
    Non-finite controls (D exactly zero at a sample) always stop the run.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario with ``simulation.sample_time`` set.

    Returns
    -------
    Result
        One row per sample instant; u1, u2 are the values held from that instant on.
    """
    sim = scenario.simulation
    T0 = float(sim.sample_time)
    loop = ClosedLoop.of(scenario)
    gains = scenario.gains
    t = sample_times(scenario.duration, T0)
    r1_all, r3_all = loop.reference_derivatives(t)
    n = len(t)
    states = np.empty((n, 6))
    cols = {name: np.full(n, np.nan) for name in ("u1", "u2", "D", "N", "xi2_ez")}
    states[0] = scenario.initial_state
    history: list[float] = []
    crossings: list[dict] = []
    singularity = None
    last = n - 1
    for k in range(n):
        x = states[k]
        sv = loop.sacrificed_variable(t[k], x)
        z = float(sv.xi2_ez)
        if sim.derivatives == "exact":
            zd, zdd = float(sv.xi2_ez_dot), float(sv.xi2_ez_ddot)
        else:
            zd = (z - history[-1]) / T0 if len(history) >= 1 else 0.0
            zdd = (z - 2 * history[-1] + history[-2]) / T0**2 if len(history) >= 2 else 0.0
        history = (history + [z])[-2:]
        u1 = float(sv.u1)
        u2 = float(second_input(x, z, zd, zdd, gains, scenario.law.u2_max))
        cols["u1"][k], cols["u2"][k], cols["D"][k], cols["N"][k], cols["xi2_ez"][k] = u1, u2, sv.D, sv.N, z
        if k > 0 and np.sign(cols["D"][k]) != np.sign(cols["D"][k - 1]):
            crossing = crossing_between(t[k - 1], t[k], cols["D"][k - 1], cols["D"][k], cols["N"][k - 1],
                                        cols["N"][k])
            crossings.append(crossing)
            if crossing["singular"] and sim.on_singularity == "stop" and singularity is None:
                singularity = _singularity(t[k - 1], states[k - 1], cols, k - 1, crossing["time"])
                last = k
                break
        if not (np.isfinite(u1) and np.isfinite(u2)):
            crossing_time = locate_d_crossing(loop, float(t[k]), float(x[0]), float(x[3]), scenario.duration + 10)
            singularity = _singularity(t[k], x, cols, k, float(t[k]) if crossing_time is None else crossing_time)
            last = k
            break
        if k + 1 < n:
            states[k + 1] = zero_order_hold_step(x, u1, u2, t[k + 1] - t[k])
    keep = slice(0, last + 1)
    signals = output_signals(
        loop, t[keep], states[keep], u1=cols["u1"][keep], u2=cols["u2"][keep], D=cols["D"][keep],
        N=cols["N"][keep], xi2_ez=cols["xi2_ez"][keep], r1=r1_all[:, keep], r3=r3_all[:, keep],
    )
    simulator = {"kind": "sampled", "sample_time": T0, "derivatives": sim.derivatives,
                 "plant_integration": "exact zero-order-hold flow"}
    return finish_result(scenario, signals, simulator, singularity, crossings)


def _singularity(t_k: float, x: np.ndarray, cols: dict, k: int, time: float) -> Singularity:
    return Singularity(time=float(time), detected_at=float(t_k),
                       state=[float(v) for v in x], D=float(cols["D"][k]), N=float(cols["N"][k]))
