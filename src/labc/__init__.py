"""labc: Linear Algebra-Based Control of the second-order chained form.

Main entry points::

    import labc
    scenario = labc.load_scenario("paper-tracking")     # or a path to a TOML file
    result = labc.simulate(scenario)                    # options override [simulation]
    frame = result.to_pandas()
"""

from labc.controllers import Gains, labc_control
from labc.errors import LabcError, ScenarioError, SimulationError
from labc.scenario import Scenario, load_scenario, scenario_from_dict, shipped_scenarios
from labc.simulate import COLUMNS, Result, Singularity, simulate

__version__ = "0.1.0"

__all__ = [
    "COLUMNS",
    "Gains",
    "LabcError",
    "Result",
    "Scenario",
    "ScenarioError",
    "SimulationError",
    "Singularity",
    "labc_control",
    "load_scenario",
    "scenario_from_dict",
    "shipped_scenarios",
    "simulate",
]
