"""The outcome of one simulation: every signal, the diagnosis, metadata; CSV and JSON I/O."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from labc.outcome import Status, Stop
from labc.simulate.result_formats import DATA_FILES, READERS, ResultFileError

#: Columns of a run of the LABC controller on the chained form (``timeseries.csv``).
#: Other plants and controllers name their own (:attr:`Result.columns`).
#: e_i = xi_i,ref - xi_i (4).
COLUMNS: tuple[str, ...] = (
    "t", "xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot",
    "xi1_ref", "xi2_ref", "xi3_ref", "xi2_ez", "D", "N", "u1", "u2", "e1", "e2", "e3",
)  # fmt: skip

#: File names a run writes into its folder: the time series (one of :data:`DATA_FILES`) and the rest.
TIMESERIES_FILE = "timeseries.csv"
RESULT_FILE = "result.json"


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

    def plot(self, kind: str = "states", ax=None):
        """A matplotlib Figure of the run (matplotlib is imported on the first call).

        Parameters
        ----------
        kind : str
            ``"states"``, ``"errors"``, ``"inputs"`` or ``"diagnostics"`` (abs(D), abs(N),
            abs(xi2_ez) with the zeros of D marked).
        ax : matplotlib Axes or sequence of Axes, optional
            Draw into these (one per panel of ``kind``) instead of a new figure.

        Returns
        -------
        matplotlib.figure.Figure
            See :func:`labc.report.figures.plot_result`.
        """
        from labc.report.figures import plot_result

        return plot_result(self, kind, ax=ax)

    def to_xarray(self):  # -> xarray.Dataset (import kept lazy)
        """The run as an ``xarray.Dataset``: dimension ``time``, one variable per column, the diagnosis as attributes.

        See :func:`labc.simulate.result_formats.to_xarray`.
        """
        from labc.simulate.result_formats import to_xarray

        return to_xarray(self)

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

    def to_netcdf(self, path: str | Path) -> Path:
        """Write ``timeseries.nc``: :meth:`to_xarray` as NetCDF-4 (a whole result: it holds ``result.json`` too)."""
        from labc.simulate.result_formats import write_netcdf

        return write_netcdf(self, path)

    def to_mat(self, path: str | Path) -> Path:
        """Write ``timeseries.mat`` for MATLAB (a whole result; names in :mod:`labc.simulate.result_formats`)."""
        from labc.simulate.result_formats import write_mat

        return write_mat(self, path)

    @classmethod
    def read(cls, path: str | Path, json_path: str | Path | None = None) -> "Result":
        """Read a result back from the folder a run wrote, or from its files.

        Parameters
        ----------
        path : str or Path
            The run's folder (``result.json`` and one of ``timeseries.csv``, ``timeseries.nc``,
            ``timeseries.mat``; the first present in that order), or a data file: with
            ``json_path`` any of the three, alone a ``.nc`` or ``.mat`` file (they hold what
            ``result.json`` does).
        json_path : str or Path, optional
            The JSON file, when ``path`` is a data file.

        Raises
        ------
        ResultFileError
            A file is missing, unreadable, or not what a labc run writes.
        """
        first = Path(path)
        if json_path is None and first.is_dir():
            present = [first / name for name in DATA_FILES.values() if (first / name).exists()]
            if not present:
                raise ResultFileError(f"{first}: holds none of {', '.join(DATA_FILES.values())}; give the folder "
                                      f"labc run wrote")
            data_path, json_path = present[0], first / RESULT_FILE
        elif json_path is None:
            if first.suffix not in READERS:
                raise ResultFileError(f"{first}: not a folder, a .nc or a .mat file; give the folder a run wrote, "
                                      f"or its {TIMESERIES_FILE} and {RESULT_FILE}")
            payload, signals = READERS[first.suffix](first)
            return cls._from_files(payload, signals, first)
        else:
            data_path = first
        try:
            payload = json.loads(Path(json_path).read_text(encoding="utf-8"))
            if not isinstance(payload, dict) or "diagnosis" not in payload:
                raise ValueError("no diagnosis: not a labc result.json")
        except FileNotFoundError as exc:
            raise ResultFileError(f"{exc.filename}: no such file; a run writes {RESULT_FILE} and one of "
                                  f"{', '.join(DATA_FILES.values())}") from None
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise ResultFileError(f"{json_path}: cannot be read ({exc}); run labc run again") from None
        expected = tuple(payload.get("columns") or COLUMNS)
        if data_path.suffix in READERS:
            own, signals = READERS[data_path.suffix](data_path)
            if tuple(own["columns"]) != expected:
                raise ResultFileError(f"{data_path}: its columns are not the ones {json_path} describes; read the "
                                      "files of one run")
        else:
            signals = _read_csv(data_path, expected, Path(json_path))
        return cls._from_files(payload, signals, data_path)

    @classmethod
    def _from_files(cls, payload: dict[str, Any], signals: dict[str, np.ndarray], where: Path) -> "Result":
        """A Result of what ``result.json`` holds (``payload``) and the signals read beside it."""
        try:
            columns = tuple(payload.get("columns") or COLUMNS)
            diag = payload["diagnosis"]
            stop = diag.get("stop") or diag.get("singularity")
            status = Status(diag["status"])
            return cls(signals=signals, scenario=payload["scenario"], metadata=payload["metadata"], status=status,
                       stop=None if stop is None else Stop.from_dict({"status": status.value, **stop}),
                       crossings=diag.get("d_crossings", []), summary=payload.get("summary", {}),
                       notes=diag.get("notes", []), columns=columns)
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ResultFileError(f"{where}: the result it describes is incomplete ({type(exc).__name__}: {exc}); "
                                  "run labc run again") from None


def _read_csv(csv_path: Path, expected: tuple[str, ...], json_path: Path) -> dict[str, np.ndarray]:
    """The signals of ``timeseries.csv``, its header checked against the columns ``result.json`` names."""
    try:
        with open(csv_path, encoding="utf-8") as fh:
            header = tuple(fh.readline().strip().split(","))
    except FileNotFoundError as exc:
        raise ResultFileError(f"{exc.filename}: no such file; a run writes {TIMESERIES_FILE} and {RESULT_FILE}") \
            from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ResultFileError(f"{csv_path}: cannot be read ({exc})") from None
    if header != expected or header[:1] != ("t",):
        raise ResultFileError(f"{csv_path}: header {','.join(header)[:80]!r} is not the one {json_path} "
                              f"describes ({','.join(expected)[:80]})")
    try:
        table = np.loadtxt(csv_path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise ResultFileError(f"{csv_path}: not numbers a run writes ({str(exc)[:100]}); run labc run again") \
            from None
    if table.shape[1] != len(header):
        raise ResultFileError(f"{csv_path}: rows have {table.shape[1]} values for {len(header)} columns")
    return {name: table[:, i].copy() for i, name in enumerate(header)}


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
