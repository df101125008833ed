"""Pieces shared by the simulators: reference sampling, output signals, metadata."""

from __future__ import annotations

import datetime as _dt
import platform
import subprocess
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from labc.controllers import PAPER_LAW, Gains, LabcOutput, LawOptions, SacrificedVariable, labc_control
from labc.controllers import sacrificed_variable as _sacrificed_variable
from labc.references import Reference


class ClosedLoop:
    """A scenario's references, gains and law options, ready for the controller at any time.

    Parameters
    ----------
    references : tuple
        ``(xi1_ref, xi2_ref or None, xi3_ref)`` as from :meth:`labc.scenario.Scenario.references`.
    gains : Gains
        Controller gains.
    law : LawOptions
        Sacrificed-variable rule and input limits.
    """

    def __init__(self, references: tuple[Reference, Reference | None, Reference], gains: Gains,
                 law: LawOptions = PAPER_LAW) -> None:
        self.ref1, self.ref2, self.ref3 = references
        self.gains = gains
        self.law = law

    @classmethod
    def of(cls, scenario) -> "ClosedLoop":
        """The closed loop of a :class:`~labc.scenario.Scenario`."""
        return cls(scenario.references(), scenario.gains, scenario.law)

    def reference_derivatives(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Derivatives 0..4 of xi1_ref and xi3_ref at ``t`` (each shape ``(5,) + shape(t)``)."""
        return self.ref1.derivatives(t, 4), self.ref3.derivatives(t, 4)

    def _ref2(self, t: float | np.ndarray) -> np.ndarray | None:
        # Only the planned rule uses xi2_ref inside the law.
        return self.ref2.derivatives(t, 2) if self.law.sacrificed == "planned" else None

    def control(self, t: float | np.ndarray, states: np.ndarray) -> LabcOutput:
        """Evaluate the law at time(s) ``t`` for state(s) ``states`` (shape ``(..., 6)``)."""
        r1, r3 = self.reference_derivatives(t)
        return labc_control(states, r1, r3, self.gains, self.law, self._ref2(t))

    def sacrificed_variable(self, t: float | np.ndarray, states: np.ndarray) -> SacrificedVariable:
        """D, N, xi2_ez and its exact derivatives, and u1, at ``t`` for ``states``."""
        r1, r3 = self.reference_derivatives(t)
        return _sacrificed_variable(states, r1, r3, self.gains, self.law, self._ref2(t))

    def xi2_reference(self, t: np.ndarray, r1: np.ndarray, r3: np.ndarray) -> np.ndarray:
        """xi2_ref at ``t``: the given one, or xi3_ref'' / xi1_ref'' (NaN where xi1_ref'' = 0)."""
        if self.ref2 is not None:
            return self.ref2(t) * np.ones_like(np.asarray(t, dtype=float))
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = r3[2] / r1[2]
        return np.where(r1[2] != 0, ratio, np.nan)


def output_signals(
    loop: ClosedLoop,
    t: np.ndarray,
    states: np.ndarray,
    *,
    u1: np.ndarray,
    u2: np.ndarray,
    D: np.ndarray,
    N: np.ndarray,
    xi2_ez: np.ndarray,
    r1: np.ndarray,
    r3: np.ndarray,
) -> dict[str, np.ndarray]:
    """Assemble the columns of :data:`labc.simulate.result.COLUMNS` from states and controls."""
    xi2_ref = loop.xi2_reference(t, r1, r3)
    return {
        "t": t,
        "xi1": states[:, 0],
        "xi2": states[:, 1],
        "xi3": states[:, 2],
        "xi1_dot": states[:, 3],
        "xi2_dot": states[:, 4],
        "xi3_dot": states[:, 5],
        "xi1_ref": r1[0] * np.ones_like(t),
        "xi2_ref": xi2_ref,
        "xi3_ref": r3[0] * np.ones_like(t),
        "xi2_ez": xi2_ez,
        "D": D,
        "N": N,
        "u1": u1,
        "u2": u2,
        "e1": r1[0] - states[:, 0],
        "e2": xi2_ref - states[:, 1],
        "e3": r3[0] - states[:, 2],
    }


def package_version() -> str:
    """Installed version of labc."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("labc")
    except PackageNotFoundError:
        return "unknown"


def _git(args: list[str], cwd: Path) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


@lru_cache(maxsize=1)
def git_revision() -> str | None:
    """Git commit labc runs from: its source tree (editable install), or else the working
    folder when that is a checkout of labc (``pip install .`` from a clone). None otherwise."""
    for folder in (Path(__file__).resolve().parent, Path.cwd()):
        top = _git(["rev-parse", "--show-toplevel"], folder)
        if top is None:
            continue
        pyproject = Path(top) / "pyproject.toml"
        try:
            is_labc = 'name = "labc"' in pyproject.read_text(encoding="utf-8")
        except OSError:
            is_labc = False
        rev = _git(["rev-parse", "HEAD"], folder) if is_labc else None
        if rev is not None and len(rev) == 40:
            dirty = _git(["status", "--porcelain", "--untracked-files=no"], folder)
            return rev + ("-dirty" if dirty else "")
    return None


def run_metadata(simulator: dict[str, Any]) -> dict[str, Any]:
    """Metadata for a result: versions, revision, time of the run, simulator settings."""
    import scipy

    return {
        "labc_version": package_version(),
        "git_revision": git_revision(),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "simulator": simulator,
    }


def finish_result(scenario, signals: dict[str, np.ndarray], simulator: dict[str, Any], singularity,
                  crossings: list[dict[str, Any]]):
    """Wrap a simulator's signals into a :class:`~labc.simulate.result.Result` with its metrics."""
    import dataclasses

    from labc.analysis.metrics import summary_metrics
    from labc.simulate.result import Result

    result = Result(
        signals=signals,
        scenario=scenario.to_dict(),
        metadata=run_metadata({**simulator, "law": dataclasses.asdict(scenario.law)}),
        status="completed" if singularity is None else "singular",
        singularity=singularity,
        d_crossings=crossings,
    )
    result.summary = summary_metrics(result)
    result.summary["notes"] = reference_notes(scenario)
    return result


def reference_notes(scenario) -> list[str]:
    """Warnings about the references: a given xi2_ref that is not admissible with xi1_ref, xi3_ref."""
    ref = scenario.reference
    if not all(k in ref for k in ("xi1", "xi2", "xi3")):
        return []
    x1, x2, x3 = scenario.references()
    t = np.linspace(0.0, scenario.duration, 2001)
    lhs, rhs = x3.derivatives(t, 2)[2], x2(t) * x1.derivatives(t, 2)[2]
    residual = float(np.max(np.abs(lhs - rhs)))
    scale = max(float(np.max(np.abs(lhs))), float(np.max(np.abs(rhs))), 1e-300)
    if residual <= 1e-9 * scale:
        return []
    return [f"the references are not admissible: max |xi3_ref'' - xi2_ref xi1_ref''| = {residual:.3g} on the "
            "horizon, so the errors cannot all vanish; give only one of xi2, xi3"]


def crossing_between(t0: float, t1: float, d0: float, d1: float, n0: float, n1: float) -> dict[str, Any]:
    """A sign change of D between two times, by linear interpolation.

    It is singular when N keeps its (non-zero) sign over the interval, removable when N
    changes sign (or vanishes) with D.
    """
    frac = d0 / (d0 - d1) if d0 != d1 else 0.0
    return {"time": float(t0 + frac * (t1 - t0)), "N": float(n0 + frac * (n1 - n0)),
            "singular": bool(np.sign(n0) == np.sign(n1) and n0 != 0)}


def crossings_on_grid(t: np.ndarray, D: np.ndarray, N: np.ndarray, noise: float = 1e-12) -> list[dict[str, Any]]:
    """Every sign change of D on an output grid (values below ``noise`` x max abs(D) ignored)."""
    finite = np.isfinite(D)
    scale = float(np.max(np.abs(D[finite]))) if finite.any() else 0.0
    keep = np.flatnonzero(finite & (np.abs(D) > noise * scale))
    out = []
    for a, b in zip(keep[:-1], keep[1:]):
        if np.sign(D[a]) != np.sign(D[b]):
            out.append(crossing_between(t[a], t[b], D[a], D[b], N[a], N[b]))
    return out
