"""Simulators of the closed loop (continuous and sampled) and their :class:`Result`."""

from __future__ import annotations

from typing import Any

from labc.scenario import Scenario
from labc.simulate.continuous import simulate_continuous
from labc.simulate.result import COLUMNS, Result, Singularity
from labc.simulate.sampled import simulate_sampled


def simulate(scenario: Scenario, **options: Any) -> Result:
    """Simulate a scenario's closed loop.

    Parameters
    ----------
    scenario : Scenario
        From :func:`labc.load_scenario` or :func:`labc.scenario_from_dict`.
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
        return simulate_sampled(scenario)
    return simulate_continuous(scenario)


__all__ = ["COLUMNS", "Result", "Singularity", "simulate", "simulate_continuous", "simulate_sampled"]
