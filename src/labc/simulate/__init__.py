"""Simulators of the closed loop (continuous and sampled) and their :class:`Result`."""

from __future__ import annotations

from typing import Any

import numpy as np

from labc.errors import ScenarioError
from labc.scenario import Scenario
from labc.simulate.continuous import simulate_continuous
from labc.simulate.result import COLUMNS, Result, Singularity
from labc.simulate.sampled import simulate_sampled


def simulate(scenario: Scenario, times: Any = None, progress: Any = None, **options: Any) -> Result:
    """Simulate a scenario's closed loop.

    Parameters
    ----------
    scenario : Scenario
        From :func:`labc.load_scenario` or :func:`labc.scenario_from_dict`.
    times : array_like, optional
        Output times of the continuous simulator (ascending, within [0, duration]);
        default: every ``simulation.output_step``. The sampled simulator outputs every sample.
    progress : callable, optional
        Continuous simulator: called with the integrator's time now and then.
    **options
        Overrides of the scenario's ``[simulation]`` keys, validated the same way:
        ``method``, ``rtol``, ``atol``, ``max_step``, ``output_step``, ``sample_time``,
        ``derivatives``, ``on_singularity``, ``max_xi2_ez``.

    Returns
    -------
    Result
        With ``status == "singular"`` and :attr:`Result.singularity` set when the run
        stopped at a zero crossing of D (no exception: the partial data are kept).

    Examples
    --------
    >>> import labc
    >>> sc = labc.load_scenario("paper-tracking")
    >>> res = labc.simulate(sc, rtol=1e-8, atol=1e-10)
    >>> res.status
    'completed'
    """
    if options:
        scenario = scenario.with_simulation(**options)
    if scenario.simulation.sampled:
        if times is not None:
            raise ScenarioError("times: the sampled simulator outputs one row per sample; leave times out "
                                "or drop simulation.sample_time")
        return simulate_sampled(scenario)
    if times is not None:
        times = np.asarray(times, dtype=float).ravel()
        if (len(times) == 0 or not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0)
                or times[0] < 0 or times[-1] > scenario.duration):
            raise ScenarioError(f"times: need ascending finite values within [0, duration = {scenario.duration:g}]; "
                                "fix the array")
    return simulate_continuous(scenario, times, progress)


__all__ = ["COLUMNS", "Result", "Singularity", "simulate", "simulate_continuous", "simulate_sampled"]
