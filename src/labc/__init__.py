"""labc: Linear Algebra-Based Control of the second-order chained form.

Main entry points::

    import labc
    scenario = labc.load_scenario("paper-tracking")     # or a path to a TOML file
    result = labc.simulate(scenario)                    # options override [simulation]
    print(result.status, result.message)
    frame = result.to_pandas()

Extending: subclass :class:`labc.Plant` or :class:`labc.Controller` (``docs/extending.md``)
and pass an instance to :func:`labc.simulate`, or register it for scenario files.
"""

from labc.controllers import (
    CONTROLLERS,
    Controller,
    Evaluation,
    Gains,
    InputLimits,
    LabcController,
    SingularityInfo,
    labc_control,
    register_controller,
)
from labc.errors import LabcError, ScenarioError, SimulationError
from labc.outcome import EXIT_CODES, Status, Stop
from labc.plants import PLANTS, ChainedForm, Plant, register_plant
from labc.references import References
from labc.scenario import Scenario, load_scenario, scenario_from_dict, shipped_scenarios
from labc.simulate import COLUMNS, ClosedLoop, Result, Singularity, closed_loop, simulate

__version__ = "0.2.0"

__all__ = [
    "COLUMNS",
    "CONTROLLERS",
    "EXIT_CODES",
    "PLANTS",
    "ChainedForm",
    "ClosedLoop",
    "Controller",
    "Evaluation",
    "Gains",
    "InputLimits",
    "LabcController",
    "LabcError",
    "Plant",
    "References",
    "Result",
    "Scenario",
    "ScenarioError",
    "SimulationError",
    "Singularity",
    "SingularityInfo",
    "Status",
    "Stop",
    "closed_loop",
    "labc_control",
    "load_scenario",
    "register_controller",
    "register_plant",
    "scenario_from_dict",
    "shipped_scenarios",
    "simulate",
]
