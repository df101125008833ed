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

import importlib
import sys
import types
from typing import Any

#: Public names, and the module each one is imported from on first use: `import labc` stays
#: cheap, so that `labc --help` or `labc show` do not load NumPy, SciPy or SymPy.
_EXPORTS = {
    "CONTROLLERS": "labc.controllers", "Controller": "labc.controllers", "Evaluation": "labc.controllers",
    "Gains": "labc.controllers", "InputLimits": "labc.controllers", "LabcController": "labc.controllers",
    "SingularityInfo": "labc.controllers", "labc_control": "labc.controllers",
    "register_controller": "labc.controllers",
    "LabcError": "labc.errors", "ScenarioError": "labc.errors", "SimulationError": "labc.errors",
    "EXIT_CODES": "labc.outcome", "Status": "labc.outcome", "Stop": "labc.outcome",
    "PLANTS": "labc.plants", "ChainedForm": "labc.plants", "Plant": "labc.plants", "register_plant": "labc.plants",
    "References": "labc.references",
    "Scenario": "labc.scenario", "load_scenario": "labc.scenario", "scenario_from_dict": "labc.scenario",
    "shipped_scenarios": "labc.shipped",
    "COLUMNS": "labc.simulate", "ClosedLoop": "labc.simulate", "Result": "labc.simulate",
    "Singularity": "labc.simulate", "closed_loop": "labc.simulate",
}


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value  # once imported, a plain attribute
        return value
    raise AttributeError(f"module 'labc' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


class _LabcModule(types.ModuleType):
    """``labc.simulate`` is the function, although ``labc/simulate/`` is also a subpackage.

    Importing the subpackage binds its module to this attribute; the setter keeps the module
    aside so that ``labc.simulate(...)`` stays the front end, as ``from labc import simulate``.
    """

    @property
    def simulate(self):  # noqa: D401 - the function labc.simulate.simulate
        from labc.simulate import simulate

        return simulate

    @simulate.setter
    def simulate(self, value: Any) -> None:
        self.__dict__["_simulate_package"] = value


sys.modules[__name__].__class__ = _LabcModule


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
