"""The outcome of one simulation: every signal, the diagnosis, metadata; CSV and JSON I/O."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: Column order of ``timeseries.csv`` (and of :attr:`Result.signals`). e_i = xi_i,ref - xi_i (4).
COLUMNS: tuple[str, ...] = (
    "t", "xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot",
    "xi1_ref", "xi2_ref", "xi3_ref", "xi2_ez", "D", "N", "u1", "u2", "e1", "e2", "e3",
)  # fmt: skip


@dataclass(frozen=True)
class Singularity:
    """A zero crossing of D = xi1'' at which N does not vanish (xi2_ez = N/D unbounded).

    Attributes
    ----------
    time : float
        Estimated time of the zero crossing of D, seconds.
    detected_at : float
        Time at which the simulator detected it (the continuous simulator stops a little
        before the crossing, where |xi2_ez| reaches ``max_xi2_ez``).
    state : list of float
        Plant state at ``detected_at``.
    D, N : float
        Denominator and numerator of (13) at ``detected_at``.
    """

    time: float
    detected_at: float
    state: list[float]
    D: float
    N: float

    def message(self) -> str:
        """One line for people: when, where, why, and what to do."""
        xi = ", ".join(f"{v:.6g}" for v in self.state[:3])
        xd = ", ".join(f"{v:.6g}" for v in self.state[3:])
        if self.D == 0.0:
            what = ("D = N = 0: xi2_ez = N/D is undetermined" if self.N == 0.0
                    else f"D = xi1'' is zero while N = {self.N:.3e}, so xi2_ez = N/D is infinite")
            return (f"singularity at t = {self.time:.4f} s: {what} (the paper's Remark 2); xi = ({xi}), "
                    f"xi_dot = ({xd}); a constant xi1 reference started on gives D = 0: give xi1_ref a non-zero "
                    "second derivative, start off it, or use a [plan]")
        return (
            f"singularity at t = {self.time:.4f} s: D = xi1'' crosses zero while N = {self.N:.3e} does not "
            f"vanish, so xi2_ez = N/D is unbounded (the paper's Remark 2); at t = {self.detected_at:.4f} s "
            f"xi = ({xi}), xi_dot = ({xd}), D = {self.D:.3e}; try other gains or initial state, "
            "or the sampled controller with simulation.on_singularity = 'continue'"
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form for JSON."""
        return {"time": self.time, "detected_at": self.detected_at, "state": list(self.state), "D": self.D,
                "N": self.N, "message": self.message()}


@dataclass
class Result:
    """Time series of a closed-loop simulation with its diagnosis and metadata.

    Attributes
    ----------
    signals : dict of str to ndarray
        One array per name in :data:`COLUMNS`, all of the same length.
    scenario : dict
        The resolved scenario (every default filled in).
    metadata : dict
        Package version, git revision when known, simulator, creation time.
    status : str
        ``"completed"`` or ``"singular"`` (stopped at a singularity).
    singularity : Singularity or None
        The singularity that stopped the run.
    d_crossings : list of dict
        Zero crossings of D seen during the run (sampled runs go through them), each with
        ``time``, ``N`` and ``singular`` (False when N vanishes there too).
    summary : dict
        Scalar metrics (see :func:`labc.analysis.metrics.summary_metrics`).
    """

    signals: dict[str, np.ndarray]
    scenario: dict[str, Any]
    metadata: dict[str, Any]
    status: str = "completed"
    singularity: Singularity | None = None
    d_crossings: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        """Output times, seconds."""
        return self.signals["t"]

    @property
    def completed(self) -> bool:
        """True when the run reached the end of the horizon."""
        return self.status == "completed"

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def to_pandas(self):  # -> pandas.DataFrame (import kept lazy: pandas is slow to import)
        """Return the time series as a ``pandas.DataFrame`` with the columns of :data:`COLUMNS`."""
        import pandas as pd

        return pd.DataFrame({name: self.signals[name] for name in COLUMNS})

    def diagnosis(self) -> dict[str, Any]:
        """Status, singularity and D crossings as plain data."""
        return {
            "status": self.status,
            "singularity": None if self.singularity is None else self.singularity.to_dict(),
            "d_crossings": self.d_crossings,
        }

    def to_csv(self, path: str | Path) -> Path:
        """Write ``timeseries.csv`` (header :data:`COLUMNS`, full double precision)."""
        path = Path(path)
        table = np.column_stack([self.signals[name] for name in COLUMNS])
        np.savetxt(path, table, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.17g")
        return path

    def to_json(self, path: str | Path) -> Path:
        """Write ``result.json``: resolved scenario, metadata, summary metrics, diagnosis."""
        path = Path(path)
        payload = {
            "scenario": self.scenario,
            "metadata": self.metadata,
            "summary": self.summary,
            "diagnosis": self.diagnosis(),
        }
        path.write_text(json.dumps(_jsonable(payload), indent=2, allow_nan=False) + "\n", encoding="utf-8")
        return path

    @classmethod
    def read(cls, csv_path: str | Path, json_path: str | Path) -> "Result":
        """Read a result back from the ``timeseries.csv`` and ``result.json`` it wrote."""
        with open(csv_path, encoding="utf-8") as fh:
            header = fh.readline().strip().split(",")
        if tuple(header) != COLUMNS:
            raise ValueError(f"{csv_path}: header is not the labc timeseries header; expected {','.join(COLUMNS)}")
        table = np.loadtxt(csv_path, delimiter=",", skiprows=1, ndmin=2)
        signals = {name: table[:, i].copy() for i, name in enumerate(COLUMNS)}
        payload = json.loads(Path(json_path).read_text(encoding="utf-8"))
        diag = payload["diagnosis"]
        sing = diag.get("singularity")
        singularity = None
        if sing is not None:
            singularity = Singularity(time=sing["time"], detected_at=sing["detected_at"], state=sing["state"],
                                      D=sing["D"], N=sing["N"])
        return cls(signals=signals, scenario=payload["scenario"], metadata=payload["metadata"],
                   status=diag["status"], singularity=singularity, d_crossings=diag.get("d_crossings", []),
                   summary=payload.get("summary", {}))


def _jsonable(value: Any) -> Any:
    """Convert NumPy scalars and arrays (and nested containers) to JSON-ready Python values."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None  # strict JSON has no NaN or infinity
    return value
