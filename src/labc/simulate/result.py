"""The outcome of one simulation: every signal, the diagnosis, metadata; CSV and JSON I/O."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from labc.errors import LabcError
from labc.outcome import Status, Stop

#: Columns of a run of the LABC controller on the chained form (``timeseries.csv``).
#: Other plants and controllers name their own (:attr:`Result.columns`).
#: e_i = xi_i,ref - xi_i (4).
COLUMNS: tuple[str, ...] = (
    "t", "xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot",
    "xi1_ref", "xi2_ref", "xi3_ref", "xi2_ez", "D", "N", "u1", "u2", "e1", "e2", "e3",
)  # fmt: skip

#: File names a run writes into its folder.
TIMESERIES_FILE = "timeseries.csv"
RESULT_FILE = "result.json"


class ResultFileError(LabcError, ValueError):
    """A result folder or file cannot be read back (the message names it and why)."""


@dataclass
class Result:
    """Time series of a closed-loop simulation with its diagnosis and metadata.

    Attributes
    ----------
    signals : dict of str to ndarray
        One array per column, all of the same length.
    scenario : dict
        The resolved scenario (every default filled in).
    metadata : dict
        Package version, git revision when known, simulator, plant, controller, creation time.
    status : Status
        How the run ended (see :mod:`labc.outcome`).
    stop : Stop or None
        Why and when it ended, when it did not complete.
    crossings : list of dict
        Every zero of the controller's denominator the run met (LABC: D = xi1''), each
        with ``time``, ``kind``, ``N``, ``verdict`` (singular, removable, undetermined).
    summary : dict
        Scalar metrics (:mod:`labc.analysis.metrics`), the status and the crossing counts.
    notes : list of str
        What a reader should know besides the status.
    columns : tuple of str
        Column order of :attr:`signals` (and of ``timeseries.csv``).
    """

    signals: dict[str, np.ndarray]
    scenario: dict[str, Any]
    metadata: dict[str, Any]
    status: Status = Status.COMPLETED
    stop: Stop | None = None
    crossings: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    columns: tuple[str, ...] = COLUMNS

    def __post_init__(self) -> None:
        self.status = Status(self.status)

    @property
    def t(self) -> np.ndarray:
        """Output times, seconds."""
        return self.signals["t"]

    @property
    def completed(self) -> bool:
        """True when the run reached the end of the horizon without running away."""
        return self.status == Status.COMPLETED

    @property
    def singularity(self) -> Stop | None:
        """The stop of a singular run (None otherwise)."""
        return self.stop if self.status == Status.SINGULAR else None

    @property
    def d_crossings(self) -> list[dict[str, Any]]:
        """Alias of :attr:`crossings` (the zeros of D, for the LABC controller)."""
        return self.crossings

    @property
    def message(self) -> str:
        """One line: how the run ended."""
        if self.stop is not None:
            return self.stop.message
        return f"completed at t = {float(self.t[-1]):.4f} s"

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def to_pandas(self):  # -> pandas.DataFrame (import kept lazy: pandas is slow to import)
        """Return the time series as a ``pandas.DataFrame`` with the columns of :attr:`columns`."""
        import pandas as pd

        return pd.DataFrame({name: self.signals[name] for name in self.columns})

    def plot(self, kind: str = "states"):
        """A matplotlib Figure of the run: ``kind`` is ``"states"``, ``"errors"``, ``"inputs"`` or ``"diagnostics"``.

        See :func:`labc.report.figures.plot_result`.
        """
        from labc.report.figures import plot_result

        return plot_result(self, kind)

    def diagnosis(self) -> dict[str, Any]:
        """Status, stop, zero crossings and notes as plain data."""
        stop = None if self.stop is None else self.stop.to_dict()
        return {
            "status": self.status.value,
            "message": self.message,
            "stop": stop,
            "singularity": stop if self.status == Status.SINGULAR else None,
            "d_crossings": self.crossings,
            "notes": list(self.notes),
        }

    def payload(self) -> dict[str, Any]:
        """What ``result.json`` holds."""
        return {"scenario": self.scenario, "metadata": self.metadata, "summary": self.summary,
                "diagnosis": self.diagnosis(), "columns": list(self.columns)}

    def csv_text(self) -> str:
        """``timeseries.csv`` as text (header :attr:`columns`, full double precision)."""
        import io

        table = np.column_stack([np.asarray(self.signals[name], dtype=float) for name in self.columns])
        buffer = io.StringIO()
        np.savetxt(buffer, table, delimiter=",", header=",".join(self.columns), comments="", fmt="%.17g")
        return buffer.getvalue()

    def json_text(self) -> str:
        """``result.json`` as text (strict JSON: non-finite numbers become null)."""
        return json.dumps(_jsonable(self.payload()), indent=2, allow_nan=False) + "\n"

    def to_csv(self, path: str | Path) -> Path:
        """Write ``timeseries.csv`` to ``path``."""
        path = Path(path)
        path.write_text(self.csv_text(), encoding="utf-8")
        return path

    def to_json(self, path: str | Path) -> Path:
        """Write ``result.json`` to ``path``: resolved scenario, metadata, summary, diagnosis."""
        path = Path(path)
        path.write_text(self.json_text(), encoding="utf-8")
        return path

    @classmethod
    def read(cls, folder_or_csv: str | Path, json_path: str | Path | None = None) -> "Result":
        """Read a result back from the folder a run wrote (or from its CSV and JSON files).

        Parameters
        ----------
        folder_or_csv : str or Path
            The run's folder (holding ``timeseries.csv`` and ``result.json``), or the CSV file.
        json_path : str or Path, optional
            The JSON file, when the first argument is the CSV file.

        Raises
        ------
        ResultFileError
            A file is missing, unreadable, or not what a labc run writes.
        """
        first = Path(folder_or_csv)
        if json_path is None:
            if not first.is_dir():
                raise ResultFileError(f"{first}: not a folder; give the folder a run wrote, or its CSV and JSON files")
            csv_path, json_path = first / TIMESERIES_FILE, first / RESULT_FILE
        else:
            csv_path, json_path = first, Path(json_path)
        try:
            payload = json.loads(Path(json_path).read_text(encoding="utf-8"))
            with open(csv_path, encoding="utf-8") as fh:
                header = tuple(fh.readline().strip().split(","))
        except FileNotFoundError as exc:
            raise ResultFileError(f"{exc.filename}: no such file; a run writes {TIMESERIES_FILE} and "
                                  f"{RESULT_FILE}") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ResultFileError(f"{json_path} or {csv_path}: cannot be read ({exc})") from None
        expected = tuple(payload.get("columns") or COLUMNS)
        if header != expected or header[:1] != ("t",):
            raise ResultFileError(f"{csv_path}: header {','.join(header)[:80]!r} is not the one {json_path} "
                                  f"describes ({','.join(expected)[:80]})")
        table = np.loadtxt(csv_path, delimiter=",", skiprows=1, ndmin=2)
        if table.shape[1] != len(header):
            raise ResultFileError(f"{csv_path}: rows have {table.shape[1]} values for {len(header)} columns")
        signals = {name: table[:, i].copy() for i, name in enumerate(header)}
        diag = payload["diagnosis"]
        stop = diag.get("stop") or diag.get("singularity")
        status = Status(diag["status"])
        return cls(signals=signals, scenario=payload["scenario"], metadata=payload["metadata"], status=status,
                   stop=None if stop is None else Stop.from_dict({"status": status.value, **stop}),
                   crossings=diag.get("d_crossings", []), summary=payload.get("summary", {}),
                   notes=diag.get("notes", []), columns=header)


def _jsonable(value: Any) -> Any:
    """Convert NumPy scalars and arrays (and nested containers) to JSON-ready Python values."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, Status):
        return value.value
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None  # strict JSON has no NaN or infinity
    return value
