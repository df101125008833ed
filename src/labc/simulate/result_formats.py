"""A run's time series as NetCDF (through xarray) and as a MATLAB ``.mat`` file, written and read back.

``labc run --format csv|netcdf|mat`` writes ``timeseries.csv``, ``timeseries.nc`` or
``timeseries.mat`` beside ``result.json``; :meth:`labc.Result.read` reads whichever is there.
Both binary files also carry what ``result.json`` holds, so each one alone is a whole result:

* ``timeseries.nc``: an xarray Dataset (:func:`to_xarray`), dimension ``time``, one variable
  per column (units where labc knows them), the scenario, metadata, status, stop, zeros of
  the denominator, summary and notes as attributes (JSON text: NetCDF attributes are
  strings and numbers). Written as NetCDF-4 through h5netcdf, the engine of ``labc sweep``
  (``labc/report/sweep_report.py`` says why); any NetCDF-4 reader opens it.
* ``timeseries.mat``: one column vector per signal under a MATLAB-valid name
  (:func:`matlab_name`: letters, digits and underscores, starting with a letter, at most 63
  characters, not a keyword), ``labc_columns`` (cell array: the column names) and
  ``labc_names`` (the variable of each column), and ``labc_result``, the text of
  ``result.json`` (``jsondecode(labc_result)`` in MATLAB).

Float64 in both, so signals read back bit for bit.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from labc.errors import LabcError

if TYPE_CHECKING:  # pragma: no cover
    from labc.simulate.result import Result

#: ``--format`` data formats and the file each one writes.
DATA_FILES = {"csv": "timeseries.csv", "netcdf": "timeseries.nc", "mat": "timeseries.mat"}
#: The payload keys of ``result.json`` kept as JSON-text attributes of a Dataset (and of ``labc_result``).
PAYLOAD_ATTRS = ("scenario", "metadata", "summary", "diagnosis", "columns")
#: Units of the columns labc knows them of (the chained coordinates are dimensionless).
UNITS = {"t": "s", "x": "m", "y": "m", "theta": "rad", "x_dot": "m s-1", "y_dot": "m s-1", "theta_dot": "rad s-1",
         "F1": "N", "F2": "N", "F": "N", "F_lat": "N", "tau": "N m"}
#: The planar machines, whose states and forces carry the units of :data:`UNITS`.
MACHINES = ("ppr", "hovercraft")
#: Variables of a ``.mat`` file besides the signals.
MAT_EXTRAS = ("labc_columns", "labc_names", "labc_result")
MATLAB_KEYWORDS = frozenset("break case catch classdef continue else elseif end for function global if otherwise "
                            "parfor persistent return spmd switch try while".split())
_NOT_MATLAB = re.compile(r"[^A-Za-z0-9_]")


class ResultFileError(LabcError, ValueError):
    """A result folder or file cannot be read back (the message names it and why)."""


# -- names ----------------------------------------------------------------------------------


def matlab_name(name: str, taken: set[str] | None = None) -> str:
    """A MATLAB variable name for column ``name``: ``[A-Za-z][A-Za-z0-9_]*``, at most 63 characters.

    Other characters become ``_``; a name not starting with a letter gets ``x_`` in front; a
    MATLAB keyword gets ``_`` after it; a name already in ``taken`` gets ``_2``, ``_3``, ...
    """
    text = _NOT_MATLAB.sub("_", str(name))
    if not text[:1].isalpha():
        text = "x_" + text
    if text in MATLAB_KEYWORDS:
        text += "_"
    text = text[:63]
    taken = set() if taken is None else taken
    candidate, k = text, 1
    while candidate in taken or candidate in MAT_EXTRAS:
        k += 1
        candidate = f"{text[:63 - len(str(k)) - 1]}_{k}"
    return candidate


def matlab_names(columns: tuple[str, ...] | list[str]) -> list[str]:
    """The ``.mat`` variable of each column, in order (distinct, MATLAB-valid)."""
    taken: set[str] = set()
    names = []
    for column in columns:
        names.append(matlab_name(column, taken))
        taken.add(names[-1])
    return names


def units_of(result: "Result") -> dict[str, str]:
    """The units of those of ``result``'s columns labc knows them of."""
    plant = (result.scenario.get("plant") or {}).get("kind", "chained")
    known = UNITS if plant in MACHINES else {"t": "s"}
    return {c: known[c] for c in result.columns if c in known}


def _unreadable(path: Path, what: str, exc: Exception, fix: str) -> ResultFileError:
    """One line for a file its reader gave up on: the file, what it should be, the reader's first line, the fix."""
    detail = str(exc).splitlines()[0][:120] if str(exc).strip() else "no detail"
    return ResultFileError(f"{path}: not {what} labc can read ({type(exc).__name__}: {detail}); {fix}")


# -- xarray / NetCDF ------------------------------------------------------------------------


def _payload_texts(result: "Result") -> dict[str, str]:
    """Each part of ``result.json`` as strict JSON text (the same conversion as ``result.json`` itself)."""
    payload = json.loads(result.json_text())
    return {key: json.dumps(payload[key], allow_nan=False) for key in PAYLOAD_ATTRS}


def to_xarray(result: "Result") -> Any:
    """The run as an ``xarray.Dataset``: dimension ``time`` (the column ``t``), one variable per other column.

    Attributes: ``title``, ``status``, ``message``, ``scenario_name`` (text), ``stop`` (JSON
    text, ``null`` for a run that completed), and the parts of ``result.json`` as JSON text:
    ``scenario``, ``metadata``, ``summary``, ``diagnosis`` (stop, zeros of the denominator,
    notes), ``columns`` (the column order). ``json.loads(ds.attrs["scenario"])`` is the
    resolved scenario.
    """
    import xarray as xr

    units = units_of(result)
    t = np.asarray(result.t, dtype=float)
    data = {}
    for name in result.columns:
        if name == "t":
            continue
        attrs = {"long_name": f"{name} (column of a labc run's timeseries.csv)"}
        if name in units:
            attrs["units"] = units[name]
        data[name] = ("time", np.asarray(result.signals[name], dtype=float), attrs)
    texts = _payload_texts(result)
    attrs = {"title": f"labc run of {result.scenario.get('name', 'a scenario')}",
             "scenario_name": str(result.scenario.get("name", "")), "status": result.status.value,
             "message": result.message, "stop": json.dumps(json.loads(texts["diagnosis"])["stop"]), **texts,
             "references": "docs/interop.md of labc"}
    return xr.Dataset(data, coords={"time": ("time", t, {"long_name": "time", "units": "s", "column": "t"})},
                      attrs=attrs)


def write_netcdf(result: "Result", path: str | Path) -> Path:
    """Write :func:`to_xarray` of ``result`` to ``path`` as NetCDF-4 (h5netcdf, numeric variables compressed)."""
    from labc.report.sweep_report import write_netcdf as write_dataset

    write_dataset(to_xarray(result), Path(path))
    return Path(path)


def read_netcdf(path: Path) -> tuple[dict[str, Any] | None, dict[str, np.ndarray]]:
    """The payload (from the attributes; None if absent) and the signals of a ``timeseries.nc``."""
    import xarray as xr

    fix = "write it again with labc run --format netcdf"
    try:
        with xr.open_dataset(path, decode_times=False, decode_timedelta=False) as ds:
            ds = ds.load()
    except FileNotFoundError:
        raise ResultFileError(f"{path}: no such file; {fix}") from None
    except Exception as exc:  # noqa: BLE001 - every backend raises its own kind for a file that is not NetCDF
        raise _unreadable(path, "a NetCDF file", exc, fix) from None
    if "time" not in ds.dims or "columns" not in ds.attrs:
        raise ResultFileError(f"{path}: not a labc run's time series (no 'time' dimension or 'columns' attribute; "
                              f"a labc sweep's timeseries.nc is opened with xarray.open_dataset); {fix}")
    payload = {}
    for key in PAYLOAD_ATTRS:
        try:
            payload[key] = json.loads(ds.attrs[key])
        except (KeyError, TypeError, ValueError):
            raise ResultFileError(f"{path}: attribute {key!r} is missing or not JSON text; {fix}") from None
    signals = {"t": np.asarray(ds["time"].values, dtype=float)}
    for name in payload["columns"]:
        if name == "t":
            continue
        if name not in ds.data_vars or ds[name].dims != ("time",):
            raise ResultFileError(f"{path}: no variable {name!r} over time, which attribute 'columns' lists; {fix}")
        signals[name] = np.asarray(ds[name].values, dtype=float)
    return payload, signals


# -- MATLAB ---------------------------------------------------------------------------------


def write_mat(result: "Result", path: str | Path) -> Path:
    """Write ``result`` as a MATLAB v5 ``.mat`` file (``scipy.io.savemat``; see the module docstring)."""
    from scipy.io import savemat

    names = matlab_names(result.columns)
    data: dict[str, Any] = {var: np.asarray(result.signals[c], dtype=float).reshape(-1, 1)
                            for var, c in zip(names, result.columns)}
    data["labc_columns"] = np.array(list(result.columns), dtype=object)  # a cell array of strings
    data["labc_names"] = np.array(names, dtype=object)
    data["labc_result"] = result.json_text()
    savemat(Path(path), data, do_compression=True, oned_as="column")
    return Path(path)


def read_mat(path: Path) -> tuple[dict[str, Any] | None, dict[str, np.ndarray]]:
    """The payload (from ``labc_result``) and the signals of a ``timeseries.mat``."""
    from scipy.io import loadmat

    fix = "write it again with labc run --format mat"
    try:
        mat = loadmat(path, simplify_cells=True)
    except FileNotFoundError:
        raise ResultFileError(f"{path}: no such file; {fix}") from None
    except Exception as exc:  # noqa: BLE001 - scipy raises ValueError, TypeError, MatReadError ... for a foreign file
        raise _unreadable(path, "a MATLAB file", exc, fix) from None
    if not all(k in mat for k in MAT_EXTRAS):
        raise ResultFileError(f"{path}: not a labc run's time series (no {', '.join(MAT_EXTRAS)} variables); {fix}")
    try:
        payload = json.loads(str(mat["labc_result"]))
        columns = [str(c) for c in np.atleast_1d(mat["labc_columns"])]
        names = [str(c) for c in np.atleast_1d(mat["labc_names"])]
        if len(columns) != len(names) or payload.get("columns") != columns:
            raise ValueError("labc_columns, labc_names and the columns of labc_result differ")
        signals = {c: np.atleast_1d(np.asarray(mat[n], dtype=float)).ravel() for c, n in zip(columns, names)}
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ResultFileError(f"{path}: its labc variables do not fit together ({exc}); {fix}") from None
    return payload, signals


#: The reader of each data file, by suffix.
READERS = {".nc": read_netcdf, ".mat": read_mat}


__all__ = ["DATA_FILES", "MATLAB_KEYWORDS", "ResultFileError", "UNITS", "matlab_name", "matlab_names",
           "read_mat", "read_netcdf", "to_xarray", "units_of", "write_mat", "write_netcdf"]
