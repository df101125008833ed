"""Files of ``labc sweep``: ``sweep.nc`` (summaries over the grid), ``timeseries.nc``, figures.

NetCDF engine: **h5netcdf** (NetCDF-4 files, which are HDF5 files, written through h5py).
NetCDF-4 stores what a sweep needs and NetCDF-3 does not: variable-length strings (the
status and the one-line message of each point), 64-bit integers, compression (the NaN
padding of ``timeseries.nc`` shrinks to almost nothing) and variables past 4 GB. h5netcdf
needs only h5py, whose wheels bundle HDF5, where the netCDF4 package brings the netCDF-C
library too; SciPy's writer is NetCDF-3 only. The files are ordinary NetCDF-4, which
xarray (with h5netcdf or netCDF4), netCDF4-python and ``ncdump`` read.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from labc.analysis.metrics import SETTLING_FRACTION, TOLERANCE
from labc.analysis.sweep import STOP_TIME, SUMMARY_VARIABLES, VARIABLES, SweepResult
from labc.outcome import EXIT_CODES, Status

#: The engine every sweep file is written with (see the module docstring).
ENGINE = "h5netcdf"
SWEEP_FILE = "sweep.nc"
TIMESERIES_FILE = "timeseries.nc"
#: Compression of the variables (zlib, as NetCDF-4 readers expect).
COMPRESSION = {"zlib": True, "complevel": 4}
#: The quantities that get a figure, in this order.
FIGURE_VARIABLES = (
    "final_abs_e1", "final_abs_e2", "final_abs_e3", "settling_time_e1", "settling_time_e2", "settling_time_e3",
    "settling_time", "converged", "peak_abs_u1", "peak_abs_u2", "peak_abs_xi2_ez", "min_abs_D", "d_crossings",
    "singular_crossings", "status", "stop_time",
)  # fmt: skip
LABELS = {
    "final_abs_e1": "final $|e_1|$", "final_abs_e2": "final $|e_2|$", "final_abs_e3": "final $|e_3|$",
    "settling_time_e1": "settling time of $e_1$ (s)", "settling_time_e2": "settling time of $e_2$ (s)",
    "settling_time_e3": "settling time of $e_3$ (s)", "settling_time": "settling time, all errors (s)",
    "converged": "converged", "peak_abs_u1": "peak $|u_1|$", "peak_abs_u2": "peak $|u_2|$",
    "peak_abs_xi2_ez": r"peak $|\xi_{2,ez}|$", "min_abs_D": "min $|D|$", "d_crossings": "zeros of D met",
    "singular_crossings": "singular zeros of D", "status": "status", "stop_time": "stop time (s)",
}  # fmt: skip
#: Colour of each status in the status figure.
STATUS_COLORS = {"completed": "#4c9a4c", "failed": "#7f7f7f", "singular": "#d62728", "diverged": "#9467bd",
                 "left_region": "#ff7f0e", "interrupted": "#d9d9d9"}
#: Marker of each status that did not complete, drawn over every other figure.
STATUS_MARKERS = {"singular": ("x", "k", "singular"), "diverged": ("^", "#9467bd", "diverged"),
                  "left_region": ("v", "#ff7f0e", "left region"),
                  "failed": ("s", "#555555", "failed"), "interrupted": (".", "#555555", "not run")}
#: Most panels of one figure of a grid of more than two parameters.
MAX_PANELS = 16
#: Up to this many grid values, an axis is ticked at the values themselves.
MAX_VALUE_TICKS = 10
NO_VALUE_HATCH = "////"


def _status_attrs() -> dict[str, Any]:
    codes = {s.value: c for s, c in EXIT_CODES.items()}
    return {"flag_values": np.array(list(codes.values()), dtype=np.int16),
            "flag_meanings": " ".join(codes), "long_name": "status of the run as the exit code of labc run"}


def _common_attrs(result: SweepResult, command: str) -> dict[str, Any]:
    import h5netcdf
    import xarray as xr

    from labc.simulate.metadata import run_metadata

    plan = result.plan
    meta = run_metadata({"kind": "sweep", **result.executor, "chunk_size": result.chunk_size},
                        xarray=xr.__version__, h5netcdf=h5netcdf.__version__)
    codes = {s.value: c for s, c in EXIT_CODES.items()}
    return {
        "title": f"labc sweep of {plan.scenario.name}",
        "command": command,
        "grid": " ; ".join(a.spec for a in plan.axes),
        "scenario_name": plan.scenario.name,
        "scenario_source": plan.scenario.source,
        "scenario_json": json.dumps(plan.scenario.to_dict(), allow_nan=False, default=float),
        "labc_version": meta["labc_version"],
        "git_revision": meta["git_revision"] or "unknown",
        "created": meta["created"],
        "python": meta["python"], "numpy": meta["numpy"], "scipy": meta["scipy"],
        "xarray": meta["xarray"], "h5netcdf": meta["h5netcdf"],
        "executor": json.dumps(meta["simulator"]),
        "points": plan.size,
        "points_run": result.run_points,
        "interrupted": int(result.interrupted),
        "points_lost": result.lost,
        "elapsed_seconds": round(result.elapsed, 3),
        "status_codes": ", ".join(f"{k}={v}" for k, v in codes.items()),
        "tolerance": TOLERANCE,
        "settling_fraction": SETTLING_FRACTION,
        "notes": " | ".join(result.notes),
        "references": "docs/sweep.md of labc",
    }


def _coords(result: SweepResult) -> dict[str, Any]:
    coords = {}
    for a in result.plan.axes:
        attrs = {"long_name": a.parameter.key, "scenario_key": a.parameter.key, "spacing": a.spacing,
                 "grid": a.spec}
        if a.parameter.units:
            attrs["units"] = a.parameter.units
        coords[a.name] = (a.name, np.array(a.values, dtype=float), attrs)
    return coords


def sweep_dataset(result: SweepResult, command: str = "") -> Any:
    """The Dataset of ``sweep.nc``: one dimension per grid parameter, one variable per summary quantity.

    Parameters
    ----------
    result : SweepResult
        What :func:`labc.analysis.sweep.run_sweep` returned.
    command : str
        The command line that made it (an attribute).

    Returns
    -------
    xarray.Dataset
        Coordinates: the grid values. Variables: :data:`labc.analysis.sweep.VARIABLES`
        (float64, NaN = no value), ``status`` (str), ``status_code`` (int16, the exit code,
        ``flag_values``/``flag_meanings`` give the mapping) and ``message`` (str).
    """
    import xarray as xr

    dims = result.plan.names
    data: dict[str, Any] = {}
    for key, (description, units) in SUMMARY_VARIABLES.items():
        attrs = {"long_name": description, **({"units": units} if units else {})}
        data[key] = (dims, result.values[key].astype(float), attrs)
    data[STOP_TIME[0]] = (dims, result.values[STOP_TIME[0]].astype(float),
                          {"long_name": STOP_TIME[1], "units": STOP_TIME[2]})
    data["status"] = (dims, result.status.astype(str), {"long_name": "status of the run (labc.Status)"})
    data["status_code"] = (dims, result.status_code, _status_attrs())
    data["message"] = (dims, result.message.astype(str), {"long_name": "one-line message of the run"})
    return xr.Dataset(data, coords=_coords(result), attrs=_common_attrs(result, command))


def timeseries_dataset(result: SweepResult, command: str = "") -> Any:
    """The Dataset of ``timeseries.nc`` (None when the sweep kept no time series).

    Dimensions: the grid's and ``row`` (the kept rows: every k-th output row of a run and
    its last one). ``t`` (a coordinate with the grid's dimensions and ``row``) holds each
    run's own times; every column of the runs is a variable; rows past a run's end are NaN;
    ``rows`` counts the rows kept per point (0 for a point not run).
    """
    import xarray as xr

    if result.timeseries is None:
        return None
    plan = result.plan
    columns = result.timeseries_columns
    lengths = np.array([0 if r is None else r.shape[0] for r in result.timeseries], dtype=np.int32)
    width = max(1, int(lengths.max(initial=0)))
    dims = (*plan.names, "row")
    data: dict[str, Any] = {}
    coords = _coords(result)
    for j, name in enumerate(columns):
        block = np.full((plan.size, width), math.nan)
        for flat, rows in enumerate(result.timeseries):
            if rows is not None:
                block[flat, : rows.shape[0]] = rows[:, j]
        block = block.reshape((*plan.shape, width))
        if name == "t":
            coords["t"] = (dims, block, {"long_name": "time of the row", "units": "s"})
        else:
            data[name] = (dims, block, {"long_name": f"{name} (labc run's timeseries.csv column)"})
    data["rows"] = (plan.names, lengths.reshape(plan.shape), {"long_name": "rows kept of the run (0: not run)"})
    attrs = _common_attrs(result, command)
    attrs["every"] = int(result.timeseries_every or 1)
    attrs["rows_kept"] = f"rows 0, {attrs['every']}, {2 * attrs['every']}, ... of each run, and its last row"
    return xr.Dataset(data, coords=coords, attrs=attrs)


def write_netcdf(dataset: Any, path: Path) -> None:
    """Write a Dataset as NetCDF-4 with h5netcdf, its numeric variables compressed."""
    encoding = {}
    for name, var in {**dataset.data_vars, **dataset.coords}.items():
        if var.dtype.kind in "fiu" and var.ndim > 0 and name not in dataset.dims:
            encoding[name] = dict(COMPRESSION)
    dataset.to_netcdf(path, engine=ENGINE, encoding=encoding)


# -- figures ------------------------------------------------------------------------------


def _edges(values: np.ndarray, log: bool) -> np.ndarray:
    """Cell edges around ascending grid values (midpoints, in log10 for a log grid)."""
    v = np.asarray(values, dtype=float)
    if log and np.all(v > 0):
        return 10 ** _edges(np.log10(v), False)
    if len(v) == 1:
        half = 0.5 * abs(v[0]) if v[0] != 0 else 0.5
        return np.array([v[0] - half, v[0] + half])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def _axis_label(ds: Any, name: str) -> str:
    units = ds[name].attrs.get("units")
    key = ds[name].attrs.get("scenario_key", name)
    text = name if key == name else f"{name} ({key})"
    return f"{text} [{units}]" if units else text


def _is_log(ds: Any, name: str) -> bool:
    values = np.asarray(ds[name].values, dtype=float)
    if ds[name].attrs.get("spacing") == "log":
        return True
    return bool(len(values) > 2 and np.all(values > 0) and values[-1] / values[0] >= 100
                and ds[name].attrs.get("spacing") == "list")


def _norm(name: str, values: np.ndarray, completed: np.ndarray | None = None):
    """Colour scale of a quantity: log when positive over two decades or more, discrete for counts.

    The scale spans the points that completed when some did and the quantity is not a
    count: a run stopped next to a pole of xi2_ez peaks at 1e40, which would leave one
    colour to every completed point. Values beyond the scale take its end colours (the
    colour bar's arrows).
    """
    import matplotlib.colors as mcolors

    finite = values[np.isfinite(values)]
    if completed is not None and name not in ("converged", "samples") and not name.endswith("crossings"):
        chosen = values[np.isfinite(values) & completed]
        if len(chosen):
            finite = chosen
    if name == "converged":
        return mcolors.BoundaryNorm([-0.5, 0.5, 1.5], 2), [0, 1], ["no", "yes"]
    if len(finite) == 0:
        return mcolors.Normalize(0.0, 1.0), None, None
    lo, hi = float(finite.min()), float(finite.max())
    if name.endswith("crossings") or name == "samples":
        lo, hi = math.floor(lo), math.ceil(hi)
        if hi - lo <= 12:
            bounds = np.arange(lo - 0.5, hi + 1.0, 1.0)
            ticks = list(range(int(lo), int(hi) + 1))
            return mcolors.BoundaryNorm(bounds, len(bounds) - 1), ticks, [str(t) for t in ticks]
    if lo > 0 and hi / lo >= 100:
        return mcolors.LogNorm(lo, hi), None, None
    if hi == lo:
        pad = abs(lo) * 0.05 or 0.5
        lo, hi = lo - pad, hi + pad
    return mcolors.Normalize(lo, hi), None, None


def _status_norm(statuses: Sequence[str]):
    import matplotlib.colors as mcolors

    present = [s.value for s in Status if s.value in set(statuses)]
    cmap = mcolors.ListedColormap([STATUS_COLORS[s] for s in present])
    norm = mcolors.BoundaryNorm(np.arange(-0.5, len(present) + 0.5, 1.0), len(present))
    return present, cmap, norm


def _hatch_background(ax) -> None:
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((0, 0), 1, 1, transform=ax.transAxes, facecolor="0.93", edgecolor="0.6",
                           hatch=NO_VALUE_HATCH, linewidth=0, zorder=-10))


def _marker_size(nx: int, ny: int) -> float:
    n = max(nx, ny)
    return float(np.clip((120.0 / n) ** 2, 3.0, 36.0))


def _legend_handles(statuses: np.ndarray, no_value: bool, markers: bool = True) -> list:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = []
    present = set(np.asarray(statuses).ravel().tolist())
    if markers:
        for status, (marker, color, label) in STATUS_MARKERS.items():
            if status in present:
                handles.append(Line2D([], [], linestyle="none", marker=marker, color=color, markersize=5,
                                      label=label))
    if no_value:
        handles.append(Patch(facecolor="0.93", edgecolor="0.6", hatch=NO_VALUE_HATCH, label="no value"))
    return handles


def _heatmap(ax, ds: Any, name: str, data: np.ndarray, statuses: np.ndarray, norm, cmap, ydim: str, xdim: str,
             markers: bool = True):
    """One heat-map panel: y the first grid parameter, x the second; NaN cells hatched; statuses marked."""
    from matplotlib import patheffects

    xs, ys = np.asarray(ds[xdim].values, float), np.asarray(ds[ydim].values, float)
    xlog, ylog = _is_log(ds, xdim), _is_log(ds, ydim)
    _hatch_background(ax)
    mesh = ax.pcolormesh(_edges(xs, xlog), _edges(ys, ylog), np.ma.masked_invalid(data), cmap=cmap, norm=norm,
                         shading="flat", zorder=1)
    if xlog:
        ax.set_xscale("log")
    if ylog:
        ax.set_yscale("log")
    if markers:
        size = _marker_size(len(xs), len(ys))
        for status, (marker, color, _) in STATUS_MARKERS.items():
            iy, ix = np.nonzero(statuses == status)
            if len(iy):
                ax.scatter(xs[ix], ys[iy], s=size, marker=marker, c=color, linewidths=0.9, zorder=3,
                           path_effects=[patheffects.withStroke(linewidth=2.2, foreground="white")])
    ax.set_xlim(_edges(xs, xlog)[[0, -1]])
    ax.set_ylim(_edges(ys, ylog)[[0, -1]])
    _grid_ticks(ax.xaxis, xs)
    _grid_ticks(ax.yaxis, ys)
    ax.grid(False)
    return mesh


def _grid_ticks(axis, values: np.ndarray) -> None:
    """Ticks at the grid values themselves when there are few of them (cell centres, plain numbers)."""
    import matplotlib.ticker as mticker

    if len(values) > MAX_VALUE_TICKS:
        return
    axis.set_major_locator(mticker.FixedLocator(values))
    axis.set_major_formatter(mticker.FixedFormatter([f"{v:.3g}" for v in values]))
    axis.set_minor_locator(mticker.NullLocator())


def _panel_slices(ds: Any, dims: tuple[str, ...]) -> tuple[list[tuple[int, ...]], int]:
    """Index tuples over the dimensions after the first two (at most MAX_PANELS, evenly chosen)."""
    rest = [len(ds[d]) for d in dims[2:]]
    combos = list(np.ndindex(*rest))
    if len(combos) <= MAX_PANELS:
        return combos, len(combos)
    pick = np.unique(np.linspace(0, len(combos) - 1, MAX_PANELS).round().astype(int))
    return [combos[i] for i in pick], len(combos)


def _title(ds: Any, name: str) -> str:
    return f"{ds.attrs.get('scenario_name', 'sweep')}: {LABELS.get(name, name)}"


def _note(ds: Any, extra: str = "") -> str:
    points = int(ds.attrs.get("points", 0))
    run = int(ds.attrs.get("points_run", points))
    text = f"{points} grid points" + (f", {run} run (interrupted)" if run < points else "")
    return text + (f"; {extra}" if extra else "")


def _figure_2d(ds: Any, name: str, path_stem: Path, formats: Sequence[str]) -> list[Path]:
    import matplotlib.pyplot as plt
    import matplotlib.ticker as mticker

    from labc.report.figures import STYLE

    dims = tuple(ds.status.dims)
    statuses = np.asarray(ds.status.values).astype(str)
    is_status = name == "status"
    if is_status:
        present, cmap, norm = _status_norm(statuses.ravel())
        data = np.vectorize(lambda s: float(present.index(s)), otypes=[float])(statuses)
        ticks, ticklabels = list(range(len(present))), present
    else:
        import matplotlib

        data = np.asarray(ds[name].values, dtype=float)
        norm, ticks, ticklabels = _norm(name, data, statuses == Status.COMPLETED.value)
        cmap = (matplotlib.colors.ListedColormap(["#f4a582", "#4393c3"]) if name == "converged"
                else matplotlib.colormaps["viridis"].copy())
    slices, total = _panel_slices(ds, dims)
    n = len(slices)
    ncols = 1 if n == 1 else min(4, math.ceil(math.sqrt(n)))
    nrows = math.ceil(n / ncols)
    size = (4.8, 3.7) if n == 1 else (2.3 * ncols + 1.3, 2.0 * nrows + 1.1)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(nrows, ncols, figsize=size, layout="constrained", squeeze=False, sharex=True,
                                 sharey=True)
        mesh = None
        for k, combo in enumerate(slices):
            ax = axes[k // ncols, k % ncols]
            index = (slice(None), slice(None), *combo)
            mesh = _heatmap(ax, ds, name, data[index], statuses[index], norm, cmap, dims[0], dims[1],
                            markers=not is_status)
            if n > 1:
                ax.set_title(", ".join(f"{d} = {float(ds[d].values[i]):.4g}" for d, i in zip(dims[2:], combo)),
                             fontsize=7)
            if k // ncols == nrows - 1 or k + ncols >= n:
                ax.set_xlabel(_axis_label(ds, dims[1]))
            if k % ncols == 0:
                ax.set_ylabel(_axis_label(ds, dims[0]))
        for k in range(n, nrows * ncols):
            axes[k // ncols, k % ncols].set_visible(False)
        no_value = bool(np.any(~np.isfinite(data)))
        if not is_status and not np.any(np.isfinite(data)):
            bar = None
            fig.text(0.5, 0.5, "no grid point has a value", ha="center", va="center", fontsize=9,
                     bbox={"facecolor": "white", "edgecolor": "0.5", "boxstyle": "round"})
        else:
            finite = data[np.isfinite(data)]
            vmin, vmax = getattr(norm, "vmin", None), getattr(norm, "vmax", None)
            low = bool(vmin is not None and len(finite) and finite.min() < vmin - 1e-12 * abs(vmin))
            high = bool(vmax is not None and len(finite) and finite.max() > vmax + 1e-12 * abs(vmax))
            extend = "both" if low and high else "min" if low else "max" if high else "neither"
            bar = fig.colorbar(mesh, ax=axes.ravel().tolist(), shrink=0.9 if n == 1 else 0.6, pad=0.02,
                               extend=extend)
        if bar is None:
            pass
        elif ticks is not None:
            bar.set_ticks(ticks)
            bar.set_ticklabels(ticklabels)
            bar.minorticks_off()
        elif name.endswith("crossings"):
            bar.locator = mticker.MaxNLocator(integer=True)
            bar.update_ticks()
        if bar is not None and not is_status:
            bar.set_label(LABELS.get(name, name))
        handles = _legend_handles(statuses, no_value, markers=not is_status)
        if handles:
            fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=7, frameon=False)
        extra = f"{n} of {total} slices over {', '.join(dims[2:])}" if total > n else ""
        fig.suptitle(_title(ds, name) + "\n" + _note(ds, extra), fontsize=8)
        return _save(fig, path_stem, formats)


def _figure_1d(ds: Any, name: str, path_stem: Path, formats: Sequence[str]) -> list[Path]:
    import matplotlib.pyplot as plt
    import matplotlib.transforms as mtransforms

    from labc.report.figures import BLUE, STYLE

    dim = ds.status.dims[0]
    x = np.asarray(ds[dim].values, dtype=float)
    statuses = np.asarray(ds.status.values).astype(str)
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(4.8, 3.2), layout="constrained")
        if name == "status":
            present, _, _ = _status_norm(statuses)
            y = np.array([present.index(s) for s in statuses], dtype=float)
            ax.scatter(x, y, c=[STATUS_COLORS[s] for s in statuses], s=22, zorder=3, edgecolors="k", linewidths=0.4)
            ax.set_yticks(range(len(present)), present)
            ax.set_ylim(-0.6, len(present) - 0.4)
            no_value = False
        else:
            y = np.asarray(ds[name].values, dtype=float)
            finite = np.isfinite(y)
            ax.plot(x, y, "-o", color=BLUE, markersize=3, linewidth=1.0, zorder=2)
            positive = y[finite & (y > 0)]
            if (name != "converged" and len(positive) == finite.sum() and len(positive) > 1
                    and positive.max() / positive.min() >= 100):
                ax.set_yscale("log")
            if name == "converged":
                ax.set_yticks([0, 1], ["no", "yes"])
                ax.set_ylim(-0.2, 1.2)
            elif name.endswith("crossings"):
                ax.yaxis.get_major_locator().set_params(integer=True)
            bottom = mtransforms.blended_transform_factory(ax.transData, ax.transAxes)
            plain = ~finite & ~np.isin(statuses, list(STATUS_MARKERS))
            no_value = bool(plain.any())
            if plain.any():
                ax.scatter(x[plain], np.full(plain.sum(), 0.03), transform=bottom, marker="o", facecolors="none",
                           edgecolors="0.4", s=18, zorder=3, clip_on=False)
            for status, (marker, color, _) in STATUS_MARKERS.items():
                hit = statuses == status
                if hit.any():
                    on = hit & finite
                    ax.scatter(x[on], y[on], marker=marker, c=color, s=28, zorder=4, linewidths=1.0)
                    off = hit & ~finite
                    ax.scatter(x[off], np.full(off.sum(), 0.03), transform=bottom, marker=marker, c=color, s=28,
                               zorder=4, linewidths=1.0, clip_on=False)
            ax.set_ylabel(LABELS.get(name, name))
        if _is_log(ds, dim):
            ax.set_xscale("log")
        # the whole grid in view, also the points drawn on the axis only (no value)
        lo, hi = _edges(x, _is_log(ds, dim))[[0, -1]]
        if len(x) > 1:
            lo, hi = (x[0] * (lo / x[0]) ** 0.25, x[-1] * (hi / x[-1]) ** 0.25) if _is_log(ds, dim) else (
                x[0] - 0.25 * (x[0] - lo), x[-1] + 0.25 * (hi - x[-1]))
        ax.set_xlim(lo, hi)
        _grid_ticks(ax.xaxis, x)
        if name != "status" and not np.any(np.isfinite(np.asarray(ds[name].values, dtype=float))):
            ax.text(0.5, 0.5, "no grid point has a value", transform=ax.transAxes, ha="center", va="center",
                    fontsize=9, bbox={"facecolor": "white", "edgecolor": "0.5", "boxstyle": "round"})
        ax.set_xlabel(_axis_label(ds, dim))
        handles = _legend_handles(statuses, False, markers=name != "status")
        if no_value:
            from matplotlib.lines import Line2D

            handles.append(Line2D([], [], linestyle="none", marker="o", markerfacecolor="none",
                                  markeredgecolor="0.4", markersize=5, label="no value (on the axis)"))
        if handles:
            fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=7, frameon=False)
        fig.suptitle(_title(ds, name) + "\n" + _note(ds), fontsize=8)
        return _save(fig, path_stem, formats)


def _save(fig, path_stem: Path, formats: Sequence[str]) -> list[Path]:
    import matplotlib.pyplot as plt

    path_stem.parent.mkdir(parents=True, exist_ok=True)
    written = []
    for fmt in formats:
        out = path_stem.with_suffix(f".{fmt}")
        fig.savefig(out, dpi=200)
        written.append(out)
    plt.close(fig)
    return written


def sweep_figures(ds: Any, out_dir: str | Path, formats: Sequence[str] = ("png",)) -> list[Path]:
    """One figure per summary quantity over the grid (``out_dir/<quantity>.<format>``).

    One grid parameter: a line over its values. Two: a heat map, the first parameter on the
    y axis and the second on the x axis. More: a grid of heat maps over the first two, one
    panel per combination of the others (at most :data:`MAX_PANELS`, evenly chosen, with one
    shared colour scale). Cells without a value (NaN) are hatched grey; points that ended
    singular, diverged or failed, or were not run, are marked (the status figure colours
    every status). Log axes for log grids, a log colour scale for positive quantities that
    span two decades or more.

    Parameters
    ----------
    ds : xarray.Dataset
        The Dataset of ``sweep.nc`` (:func:`sweep_dataset`, or read back with xarray).
    out_dir : str or Path
        Folder.
    formats : sequence of str
        File formats.

    Returns
    -------
    list of Path
    """
    out_dir = Path(out_dir)
    draw = _figure_1d if len(ds.status.dims) == 1 else _figure_2d
    files: list[Path] = []
    for name in FIGURE_VARIABLES:
        if name in ds:
            files += draw(ds, name, out_dir / name, formats)
    return files


def write_sweep(result: SweepResult, folder: Any, command: str, formats: Sequence[str] = ("png",),
                figures: bool = True) -> list[Path]:
    """Write the figures, ``timeseries.nc`` (when kept) and ``sweep.nc`` (last) through an OutputFolder.

    Parameters
    ----------
    result : SweepResult
        The sweep.
    folder : labc.report.output.OutputFolder
        The open output folder (atomic writes).
    command : str
        The command line, stored as an attribute.
    formats : sequence of str
        Figure formats.
    figures : bool
        Draw the figures.

    Returns
    -------
    list of Path
    """
    ds = sweep_dataset(result, command)
    files: list[Path] = []
    if figures:
        files += folder.write_tree(lambda staging: sweep_figures(ds, staging / "figures", formats))
    ts = timeseries_dataset(result, command)
    if ts is not None:
        files.append(folder.write(TIMESERIES_FILE, lambda p: write_netcdf(ts, p)))
    files.append(folder.write(SWEEP_FILE, lambda p: write_netcdf(ds, p)))  # last: it marks a complete set
    return files


__all__ = ["ENGINE", "FIGURE_VARIABLES", "SWEEP_FILE", "TIMESERIES_FILE", "VARIABLES", "sweep_dataset",
           "sweep_figures", "timeseries_dataset", "write_netcdf", "write_sweep"]
