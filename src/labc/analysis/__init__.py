"""Analysis: crossing analysis, closed-form error solutions, singularity prediction, gain
design, metrics, studies and sweeps.

The public functions are importable from here (``from labc.analysis import predict``);
submodules load on first use, so importing one piece does not import them all.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "find_zeros": "crossings", "verdict": "crossings", "stops_run": "crossings", "first_stop": "crossings",
    "Zero": "crossings", "DenominatorTrajectory": "crossings",
    "DenominatorTrajectories": "crossings",
    "error_solution": "closed_form", "pole_ordering_holds": "closed_form",
    "predict": "prediction", "Prediction": "prediction", "denominator_closed_form": "prediction",
    "gains_from_poles": "design", "gains_from_frequency": "design", "poles_from_gains": "design",
    "frequency_from_gains": "design", "search_crossing_free_gains": "design", "GainSearch": "design",
    "RunSummary": "metrics", "settling_time": "metrics", "summary_metrics": "metrics",
    "run_study": "study", "StudyResult": "study", "study_settings": "study",
    "plan_sweep": "sweep", "check_sweep": "sweep", "run_sweep": "sweep", "SweepResult": "sweep",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        module = importlib.import_module(f"labc.analysis.{_EXPORTS[name]}")
        return getattr(module, name)
    raise AttributeError(f"module 'labc.analysis' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
