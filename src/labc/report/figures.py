"""Figures in the paper's conventions: actual blue solid, reference red dashed, xi2_ez green.

Sized for a printed column (3.5 x 2.5 in) with fonts that stay legible there; written as
PNG (300 dpi) and PDF.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display needed, none may exist
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402

BLUE, RED, GREEN, ORANGE, MAGENTA = "tab:blue", "tab:red", "tab:green", "tab:orange", "m"

STYLE = {
    "font.size": 8,
    "axes.labelsize": 8,
    "axes.titlesize": 8,
    "legend.fontsize": 7,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "lines.linewidth": 1.1,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "figure.dpi": 100,
    "savefig.dpi": 300,
}
SIZE = (3.5, 2.5)


@dataclass(frozen=True)
class Curve:
    """One line of a figure: data, legend label and style."""

    x: np.ndarray
    y: np.ndarray
    label: str
    color: str = BLUE
    linestyle: str = "-"
    drawstyle: str = "default"
    marker: str | None = None


def line_figure(
    path_stem: str | Path,
    curves: Sequence[Curve],
    *,
    xlabel: str,
    ylabel: str,
    title: str,
    logx: bool = False,
    logy: bool = False,
    note: str | None = None,
    formats: Sequence[str] = ("png", "pdf"),
    legend_loc: str = "best",
) -> list[Path]:
    """Draw curves on one pair of axes and save them as ``path_stem.<format>``.

    Parameters
    ----------
    path_stem : str or Path
        Output path without extension.
    curves : sequence of Curve
        What to draw, in order (later curves on top).
    xlabel, ylabel, title : str
        Axis labels (with units) and title.
    logx, logy : bool
        Logarithmic axes.
    note : str, optional
        A short second title line (e.g. "sampled, T0 = 0.1 s").
    formats : sequence of str
        File formats to write.
    legend_loc : str
        Matplotlib legend location.

    Returns
    -------
    list of Path
        The files written.
    """
    path_stem = Path(path_stem)
    path_stem.parent.mkdir(parents=True, exist_ok=True)
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=SIZE, layout="constrained")
        for c in curves:
            ax.plot(c.x, c.y, color=c.color, linestyle=c.linestyle, drawstyle=c.drawstyle, marker=c.marker,
                    markersize=3, label=c.label)
        _widen_flat_axis(ax, curves, logy)
        if logx:
            ax.set_xscale("log")
        if logy:
            ax.set_yscale("log")
        if not logy:
            # No offset (a constant u1 = 1e-4 must not read as noise); small values as x 10^k.
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4), useOffset=False, useMathText=True)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        if any(c.label for c in curves):
            ax.legend(loc=legend_loc, framealpha=0.85)
        return _save(fig, ax, path_stem, title, note, formats)


def _save(fig, ax, path_stem: Path, title: str, note: str | None, formats: Sequence[str]) -> list[Path]:
    """Set the title (with the note as a smaller second line), write every format, close."""
    ax.set_title(title if not note else f"{title}\n{note}", fontsize=8 if not note else 7)
    written = []
    for fmt in formats:
        out = path_stem.with_suffix(f".{fmt}")
        fig.savefig(out)
        written.append(out)
    plt.close(fig)
    return written


def _widen_flat_axis(ax, curves: Sequence[Curve], logy: bool) -> None:
    """Show a (numerically) constant signal as flat, with zero in view, not as rounding noise."""
    if logy:
        return
    ys = np.concatenate([np.asarray(c.y, dtype=float).ravel() for c in curves])
    ys = ys[np.isfinite(ys)]
    if len(ys) == 0:
        return
    lo, hi = float(ys.min()), float(ys.max())
    scale = max(abs(lo), abs(hi))
    if scale > 0 and hi - lo < 1e-6 * scale:
        ax.set_ylim(min(0.0, 1.25 * lo), max(0.0, 1.25 * hi))


def result_figures(result, out_dir: str | Path, formats: Sequence[str] = ("png",)) -> list[Path]:
    """The standard set of figures for one run: xi1, xi2 (with xi2_ez), xi3, u1, u2.

    Parameters
    ----------
    result : Result
        A simulation result.
    out_dir : str or Path
        Folder to write into.
    formats : sequence of str
        File formats.

    Returns
    -------
    list of Path
    """
    out_dir = Path(out_dir)
    s = result.signals
    t = s["t"]
    sampled = result.metadata.get("simulator", {}).get("kind") == "sampled"
    step = "steps-post" if sampled else "default"
    name = result.scenario.get("name", "run")
    note = _run_note(result)
    files: list[Path] = []
    for i in (1, 3):
        files += line_figure(
            out_dir / f"xi{i}", [Curve(t, s[f"xi{i}"], f"$\\xi_{i}$"),
                                 Curve(t, s[f"xi{i}_ref"], f"$\\xi_{{{i},ref}}$", RED, "--")],
            xlabel="time t (s)", ylabel=f"$\\xi_{i}$", title=f"{name}: $\\xi_{i}$", note=note, formats=formats)
    files += line_figure(
        out_dir / "xi2",
        [Curve(t, s["xi2_ez"], "$\\xi_{2,ez}$", GREEN), Curve(t, s["xi2"], "$\\xi_2$"),
         Curve(t, s["xi2_ref"], "$\\xi_{2,ref}$", RED, "--")],
        xlabel="time t (s)", ylabel="$\\xi_2$", title=f"{name}: $\\xi_2$", note=note, formats=formats)
    for u in ("u1", "u2"):
        files += line_figure(out_dir / u, [Curve(t, s[u], f"$u_{u[1]}$", drawstyle=step)], xlabel="time t (s)",
                             ylabel=f"$u_{u[1]}$", title=f"{name}: control action $u_{u[1]}$", note=note,
                             formats=formats)
    return files


def _run_note(result) -> str | None:
    sim = result.metadata.get("simulator", {})
    parts = []
    if sim.get("kind") == "sampled":
        parts.append(f"sampled, T0 = {sim['sample_time']:g} s, {sim['derivatives']} derivatives")
    if result.singularity is not None:
        parts.append(f"singular at t = {result.singularity.time:.4f} s")
    return "; ".join(parts) or None


def histogram_figure(
    path_stem: str | Path,
    series: dict[str, np.ndarray],
    *,
    xlabel: str,
    title: str,
    logx: bool = False,
    bins: int = 40,
    note: str | None = None,
    formats: Sequence[str] = ("png",),
) -> list[Path]:
    """Overlaid histograms (one per named series, shared bins; non-finite values left out).

    Parameters
    ----------
    path_stem : str or Path
        Output path without extension.
    series : dict of str to ndarray
        Label -> values.
    xlabel, title : str
        Axis label (with units) and title.
    logx : bool
        Logarithmic bins and axis (positive values only).
    bins : int
        Number of bins.
    note : str, optional
        Second title line.
    formats : sequence of str
        File formats.

    Returns
    -------
    list of Path
    """
    path_stem = Path(path_stem)
    path_stem.parent.mkdir(parents=True, exist_ok=True)
    clean = {k: np.asarray(v, dtype=float)[np.isfinite(v)] for k, v in series.items()}
    if logx:
        clean = {k: v[v > 0] for k, v in clean.items()}
    everything = np.concatenate([v for v in clean.values() if len(v)] or [np.array([1.0])])
    lo, hi = float(everything.min()), float(everything.max())
    if hi <= lo:
        hi = lo * 1.1 + 1e-12 if lo > 0 else lo + 1.0
    edges = np.geomspace(lo, hi, bins + 1) if logx else np.linspace(lo, hi, bins + 1)
    colors = [BLUE, ORANGE, GREEN, RED, MAGENTA]
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(4.2, 2.8), layout="constrained")
        for (label, values), color in zip(clean.items(), colors):
            ax.hist(values, bins=edges, histtype="stepfilled", alpha=0.35, color=color,
                    label=f"{label} ({len(values)})", edgecolor=color, linewidth=1.0)
        if logx:
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # no crowded minor labels
        ax.set_xlabel(xlabel)
        ax.set_ylabel("runs")
        ax.legend(loc="best", framealpha=0.85)
        return _save(fig, ax, path_stem, title, note, formats)
