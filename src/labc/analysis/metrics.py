"""Scalar metrics of a simulation result (what ``labc run`` prints and ``result.json`` holds)."""

from __future__ import annotations

from typing import Any

import numpy as np

#: Error threshold of the settling times, in the units of each variable.
SETTLING_TOLERANCE = 1e-3


def settling_time(t: np.ndarray, error: np.ndarray, tolerance: float = SETTLING_TOLERANCE) -> float | None:
    """First time after which ``|error|`` stays below ``tolerance`` to the end of the run.

    Returns None when the error is above the tolerance at the last sample.
    """
    above = np.flatnonzero(~(np.abs(error) < tolerance))
    if len(above) == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return None
    return float(t[above[-1] + 1])


def summary_metrics(result: Any) -> dict[str, Any]:
    """Final errors, settling times, peak controls, smallest |D| and the D crossings.

    Parameters
    ----------
    result : Result
        A simulation result.

    Returns
    -------
    dict
        Plain floats (None where undefined), ready for JSON.
    """
    s = result.signals
    t = s["t"]

    def peak(name: str) -> float | None:
        finite = np.abs(s[name][np.isfinite(s[name])])
        return float(finite.max()) if len(finite) else None

    out: dict[str, Any] = {
        "t_end": float(t[-1]),
        "samples": int(len(t)),
        "status": result.status,
    }
    for name in ("e1", "e2", "e3"):
        out[f"final_abs_{name}"] = float(abs(s[name][-1])) if np.isfinite(s[name][-1]) else None
        out[f"settling_time_{name}"] = settling_time(t, s[name]) if result.completed else None
    if result.scenario.get("controller") == "positioning":
        # Against the target (the origin), not the references (which a [plan] makes non-zero).
        worst = np.max(np.abs(np.stack([s["xi1"], s["xi2"], s["xi3"]])), axis=0)
        out["settling_time_origin"] = settling_time(t, worst) if result.completed else None
    for name in ("u1", "u2", "xi2_ez"):
        out[f"peak_abs_{name}"] = peak(name)
    out["min_abs_D"] = float(np.nanmin(np.abs(s["D"]))) if np.any(np.isfinite(s["D"])) else None
    out["d_crossings"] = len(result.d_crossings)
    out["singular_crossings"] = sum(1 for c in result.d_crossings if c.get("singular"))
    out["settling_tolerance"] = SETTLING_TOLERANCE
    return out
