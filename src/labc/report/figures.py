"""Figures in the paper's conventions: actual blue solid, reference red dashed, xi2_ez green.

Sized for a printed column (3.5 x 2.5 in) with fonts that stay legible there; written as
PNG (300 dpi) and PDF.

From Python: :func:`plot_result` (behind ``Result.plot(kind)``) draws a run into a new
figure or into your axes; :func:`result_panels` gives the curves of each panel as data;
:func:`result_figures` writes a run's standard figure files; :func:`line_figure`,
:func:`draw_curves` and :func:`histogram_figure` draw :class:`Curve` objects in the same
style. Importing this module imports Matplotlib (``import labc`` does not) and leaves its
backend alone: the ``labc`` command chooses the file backend (Agg) itself.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np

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
    """One line of a figure: data, legend label and style.

    Attributes
    ----------
    x, y : ndarray
        The data (time and signal).
    label : str
        Legend entry (Matplotlib mathtext allowed).
    color, linestyle, drawstyle : str
        Matplotlib styles (``drawstyle="steps-post"`` for a held, sampled input).
    marker : str or None
        Marker of each point (None: a plain line).
    """

    x: np.ndarray
    y: np.ndarray
    label: str
    color: str = BLUE
    linestyle: str = "-"
    drawstyle: str = "default"
    marker: str | None = None


#: The kinds of :func:`plot_result` (``Result.plot(kind)``).
PLOT_KINDS = ("states", "errors", "inputs", "diagnostics")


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
    stop: float | None = None,
    symlog: bool = False,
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
    stop : float, optional
        Time at which the run stopped (a singularity): marked by a vertical line, and the
        y-axis is fitted to the run before it, so the blow-up does not flatten the rest.
    symlog : bool
        Symmetric-log y-axis (a run that diverged over many decades).

    Returns
    -------
    list of Path
        The files written.
    """
    path_stem = Path(path_stem)
    path_stem.parent.mkdir(parents=True, exist_ok=True)
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=SIZE, layout="constrained")
        draw_curves(ax, curves, logy=logy, stop=stop, symlog=symlog)
        if logx:
            ax.set_xscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        if any(c.label for c in curves):
            if legend_loc == "below":  # outside the axes, where it cannot hide data
                ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=2, framealpha=0.85)
            else:
                ax.legend(loc=legend_loc, framealpha=0.85)
        return _save(fig, ax, path_stem, title, note, formats)


def draw_curves(ax, curves: Sequence[Curve], *, logy: bool = False, stop: float | None = None,
                symlog: bool = False) -> None:
    """Draw curves on ``ax`` with the package's axis conventions (used by files and by :func:`plot_result`).

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Where to draw.
    curves : sequence of Curve
        What to draw, in order (later curves on top).
    logy : bool
        Logarithmic y-axis.
    stop : float, optional
        Time at which the run stopped: marked by a dotted vertical line, and the y-axis is
        fitted to the run before it.
    symlog : bool
        Symmetric-log y-axis (a run that diverged).
    """
    for c in curves:
        ax.plot(c.x, c.y, color=c.color, linestyle=c.linestyle, drawstyle=c.drawstyle, marker=c.marker,
                markersize=3, label=c.label)
    if logy:
        ax.set_yscale("log")
    elif symlog:
        ax.set_yscale("symlog", linthresh=1.0)
    else:
        _widen_flat_axis(ax, curves, logy)
        if stop is not None:
            _fit_before(ax, curves, stop)
        # No offset (a constant u1 = 1e-4 must not read as noise); small values as x 10^k.
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4), useOffset=False, useMathText=True)
    if stop is not None:
        ax.axvline(stop, color="k", linestyle=":", linewidth=0.9, label=f"stop, t = {stop:.4g} s")


def _fit_before(ax, curves: Sequence[Curve], stop: float) -> None:
    """y-limits from the data up to 98 % of the way to ``stop`` (the approach to a pole is cut, and said so)."""
    t_first = min(float(np.min(c.x)) for c in curves if len(c.x))
    cut = t_first + 0.98 * (stop - t_first)
    ys = np.concatenate([np.asarray(c.y, dtype=float)[np.asarray(c.x) <= cut] for c in curves])
    ys = ys[np.isfinite(ys)]
    everything = np.concatenate([np.asarray(c.y, dtype=float) for c in curves])
    everything = everything[np.isfinite(everything)]
    if len(ys) == 0 or len(everything) == 0:
        return
    lo, hi = float(ys.min()), float(ys.max())
    if everything.min() >= lo and everything.max() <= hi:
        return  # nothing to cut
    pad = 0.15 * (hi - lo) if hi > lo else max(abs(hi), 1e-12)
    ax.set_ylim(lo - pad, hi + pad)
    ax.text(0.99, 0.02, "values near the stop clipped", transform=ax.transAxes, ha="right", va="bottom",
            fontsize=6, color="0.35")


def _save(fig, ax, path_stem: Path, title: str, note: str | None, formats: Sequence[str]) -> list[Path]:
    """Set the title (with the note as a smaller second line), write every format, close.

    Long titles and notes are wrapped, so that nothing is cut at the edge of a column-wide figure.
    """
    import textwrap

    width = 58
    text = "\n".join(textwrap.wrap(title, width) + (textwrap.wrap(note, width + 8) if note else []))
    ax.set_title(text, fontsize=8 if not note else 7)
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


def result_panels(result, kind: str) -> list[tuple[str, str, list[Curve]]]:
    """The panels of a figure kind of one run, as data, from the columns the run has.

    Parameters
    ----------
    result : Result
        A simulation result.
    kind : str
        One of :data:`PLOT_KINDS`.

    Returns
    -------
    list of (str, str, list of Curve)
        ``(file stem, y label, curves)`` of each panel, top to bottom (empty when the run
        has none of the signals: a plant without chained coordinates has no errors).

    Raises
    ------
    ValueError
        ``kind`` is not one of :data:`PLOT_KINDS` (the message lists them).
    """
    s = result.signals
    t = s["t"]
    sampled = result.metadata.get("simulator", {}).get("kind") == "sampled"
    step = "steps-post" if sampled else "default"
    has = set(result.columns)
    panels: list[tuple[str, str, list[Curve]]] = []
    if kind == "states":
        for i in (1, 2, 3):
            name = f"xi{i}"
            if name not in has:
                continue
            curves = [Curve(t, s[name], f"$\\xi_{i}$")]
            if i == 2 and "xi2_ez" in has:
                curves.insert(0, Curve(t, s["xi2_ez"], "$\\xi_{2,ez}$", GREEN))
            if f"{name}_ref" in has:
                curves.append(Curve(t, s[f"{name}_ref"], f"$\\xi_{{{i},ref}}$", RED, "--"))
            panels.append((name, f"$\\xi_{i}$", curves))
    elif kind == "errors":
        for i in (1, 2, 3):
            if f"e{i}" in has:
                panels.append((f"e{i}", f"$e_{i}$", [Curve(t, s[f"e{i}"], f"$e_{i}$")]))
    elif kind == "inputs":
        inputs = [c for c in result.columns if c in ("u1", "u2")] or [c for c in result.columns if c.startswith("u")]
        for u in inputs:
            label = f"$u_{u[1:]}$" if u[1:].isdigit() else u
            panels.append((u, label, [Curve(t, s[u], label, drawstyle=step)]))
    elif kind == "diagnostics":
        curves = [Curve(t, np.abs(s[name]), label, color, style) for name, label, color, style in (
            ("xi2_ez", "$|\\xi_{2,ez}| = |N/D|$", ORANGE, "-"), ("D", "$|D|$", BLUE, "--"),
            ("N", "$|N|$", GREEN, ":")) if name in has]
        if curves:
            panels.append(("diagnostics", "magnitude", curves))
    else:
        raise ValueError(f"kind: {kind!r}; use one of {', '.join(PLOT_KINDS)}")
    return panels


def plot_result(result, kind: str = "states", ax=None):
    """A matplotlib Figure of one run: one panel per signal of ``kind``.

    Parameters
    ----------
    result : Result
        A simulation result.
    kind : str
        ``"states"`` (xi1, xi2 with xi2_ez, xi3 and their references), ``"errors"``
        (e1, e2, e3), ``"inputs"`` (u1, u2; a machine's forces are in
        :func:`labc.report.machine.machine_figure`) or ``"diagnostics"``
        (abs(D), abs(N), abs(xi2_ez) on a log axis, with every zero of D marked).
    ax : matplotlib.axes.Axes or sequence of Axes, optional
        Draw into these, one per panel (``len(result_panels(result, kind))`` of them; a
        single Axes for a kind of one panel), instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        The new figure, or the one holding ``ax``. Not saved and not shown:
        ``fig.savefig(...)``, ``plt.show()``, or display it in a notebook.

    Raises
    ------
    ValueError
        An unknown ``kind`` (the message lists the kinds), a run without those signals, or
        as many axes as there are not panels.
    """
    panels = result_panels(result, kind)
    if not panels:
        raise ValueError(f"kind {kind!r}: this result has no such signals (columns: {', '.join(result.columns)})")
    stop = result.stop.time if result.stop is not None and result.status.value in ("singular", "diverged", "left_region") else None
    symlog = result.status.value == "diverged"
    with plt.rc_context(STYLE):
        if ax is None:
            fig, grid = plt.subplots(len(panels), 1, figsize=(6.0, 1.9 * len(panels) + 0.4), sharex=True,
                                     layout="constrained", squeeze=False)
            axes = list(grid[:, 0])
        else:
            axes = list(np.ravel(np.asarray(ax, dtype=object)))
            if len(axes) != len(panels):
                raise ValueError(f"ax: kind {kind!r} of this run draws {len(panels)} panel(s); give as many Axes, "
                                 "or none for a new figure")
            fig = axes[0].figure
        diagnostics = kind == "diagnostics"
        for axis, (_, ylabel, curves) in zip(axes, panels):
            draw_curves(axis, curves, logy=diagnostics, stop=stop, symlog=symlog and not diagnostics)
            if diagnostics:
                for c in result.crossings:
                    axis.axvline(c["time"], color=RED if c.get("verdict") == "singular" else "0.6", linewidth=0.6,
                                 alpha=0.6)
            axis.set_ylabel(ylabel)
            axis.legend(loc="best", framealpha=0.85)
        axes[-1].set_xlabel("time t (s)")
        if ax is None:
            note = run_note(result)
            name = result.scenario.get("name", "run")
            fig.suptitle(f"{name}: {kind}" + (f" ({note})" if note else ""), fontsize=8)
    return fig


def result_figures(result, out_dir: str | Path, formats: Sequence[str] = ("png",)) -> list[Path]:
    """The standard figures of one run: xi1, xi2 (with xi2_ez), xi3, u1, u2, and the D/N diagnostics.

    A run of a planar machine also gets ``machine``: its forces, the passive angle theta
    against its limit and the path of P (:func:`labc.report.machine.machine_figure`).

    A singular run's axes are fitted to the run before the stop, which is marked; a run
    that diverged is drawn on a symmetric-log axis.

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
    name = result.scenario.get("name", "run")
    note = run_note(result)
    stop = result.stop.time if result.stop is not None and result.status.value in ("singular", "diverged", "left_region") else None
    symlog = result.status.value == "diverged"
    files: list[Path] = []
    for kind in ("states", "inputs"):
        for stem, ylabel, curves in result_panels(result, kind):
            title = f"{name}: {ylabel}" if kind == "states" else f"{name}: control action {ylabel}"
            files += line_figure(out_dir / stem, curves, xlabel="time t (s)", ylabel=ylabel, title=title, note=note,
                                 formats=formats, stop=stop, symlog=symlog)
    for stem, ylabel, curves in result_panels(result, "diagnostics"):
        files += line_figure(out_dir / stem, curves, xlabel="time t (s)", ylabel=ylabel, logy=True,
                             title=f"{name}: sacrificed variable, D and N", note=note, formats=formats, stop=stop)
    from labc.report.machine import machine_figure, machine_of

    machine = machine_of(result)
    if machine is not None:  # a planar machine: its forces, passive angle and the path of P as well
        files += machine_figure(result, machine, out_dir / "machine", note=note, formats=formats)
    return files


def run_note(result) -> str | None:
    """One line on how a run was simulated and ended (``"continuous, DOP853, rtol 1e-10; singular at t = 3.621 s"``), or None."""
    sim = result.metadata.get("simulator", {})
    parts = []
    if sim.get("kind") == "sampled":
        parts.append(f"sampled, T0 = {sim['sample_time']:g} s, {sim.get('derivatives')} derivatives")
    elif sim.get("kind") == "continuous":
        parts.append(f"continuous, {sim.get('method')}, rtol {sim.get('rtol'):g}")
    if result.stop is not None:
        parts.append(f"{result.status.value} at t = {result.stop.time:.4g} s")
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


__all__ = ["BLUE", "GREEN", "MAGENTA", "ORANGE", "PLOT_KINDS", "RED", "SIZE", "STYLE", "Curve", "draw_curves",
           "histogram_figure", "line_figure", "plot_result", "result_figures", "result_panels", "run_note"]
