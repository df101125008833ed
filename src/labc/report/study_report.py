"""Files of ``labc study``: table (Markdown and JSON), per-run CSV, histograms."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import numpy as np

from labc.analysis.study import StudyResult, settings_dict
from labc.report.figures import histogram_figure
from labc.simulate.common import run_metadata


def _fmt(v: float | None, digits: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{digits}g}"


def table_markdown(result: StudyResult) -> str:
    """The study table as Markdown."""
    lines = [
        "| variant | converged | stopped | median peak abs(u1) | 95 % peak abs(u1) | median peak abs(u2) "
        "| 95 % peak abs(u2) | max peak abs(u2) | median settling (s) | 95 % settling (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result.table():
        lines.append(
            f"| {r['variant']} | {100 * r['converged']:.1f} % | {100 * r['singular']:.1f} % | "
            f"{_fmt(r['median_peak_u1'])} | {_fmt(r['p95_peak_u1'])} | {_fmt(r['median_peak_u2'])} | "
            f"{_fmt(r['p95_peak_u2'])} | {_fmt(r['max_peak_u2'])} | {_fmt(r['median_settling'], 4)} | "
            f"{_fmt(r['p95_settling'], 4)} |")
    return "\n".join(lines)


def write_study(result: StudyResult, out_dir: str | Path, command: str,
                formats: Sequence[str] = ("png",)) -> list[Path]:
    """Write ``study.md``, ``study.json``, ``runs.csv`` and the histograms into ``out_dir``.

    Parameters
    ----------
    result : StudyResult
        What :func:`labc.analysis.study.run_study` returned.
    out_dir : str or Path
        Output folder (created).
    command : str
        The command line that made the study (recorded for reproduction).
    formats : sequence of str
        Figure formats.

    Returns
    -------
    list of Path
        Every file written.
    """
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    s = result.settings
    files: list[Path] = []
    converged_note = "converged runs only"
    peak_u2 = {k: np.where(m.converged, m.peak_u2, np.nan) for k, m in result.metrics.items()}
    peak_u1 = {k: np.where(m.converged, m.peak_u1, np.nan) for k, m in result.metrics.items()}
    files += histogram_figure(out / "figures" / "hist_peak_u2", peak_u2, xlabel="peak $|u_2|$", logx=True,
                              title="Peak $|u_2|$ per run", note=converged_note, formats=formats)
    files += histogram_figure(out / "figures" / "hist_peak_u1", peak_u1, xlabel="peak $|u_1|$", logx=True,
                              title="Peak $|u_1|$ per run", note=converged_note, formats=formats)
    files += histogram_figure(out / "figures" / "hist_settling_time",
                              {k: m.settling_time for k, m in result.metrics.items()},
                              xlabel=f"settling time (s), all abs(e) < {s.tolerance:g}", title="Settling time",
                              note=converged_note, formats=formats)
    singular = {k: m.singular_at for k, m in result.metrics.items() if np.any(np.isfinite(m.singular_at))}
    if singular:
        files += histogram_figure(out / "figures" / "hist_singular_time", singular, xlabel="time of stop (s)",
                                  title="When runs are stopped", note="singular crossing, or abs(xi2_ez) past max_xi2_ez",
                                  formats=formats)
    header = ["xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot"]
    columns = [result.states[:, i] for i in range(6)]
    for name, m in result.metrics.items():
        header += [f"{name}_converged", f"{name}_singular_at", f"{name}_settling_time", f"{name}_peak_u1",
                   f"{name}_peak_u2"]
        columns += [m.converged.astype(float), m.singular_at, m.settling_time, m.peak_u1, m.peak_u2]
    csv = out / "runs.csv"
    np.savetxt(csv, np.column_stack(columns), delimiter=",", header=",".join(header), comments="", fmt="%.10g")
    files.append(csv)
    sc = result.scenario
    payload = {"command": command, "scenario": sc.to_dict(), "settings": settings_dict(s),
               "samples": result.samples, "seed": result.seed, "table": result.table(),
               "metadata": run_metadata({"kind": "batch", "integrator": "RK4", "step": s.step})}
    js = out / "study.json"
    js.write_text(json.dumps(payload, indent=2, default=float) + "\n", encoding="utf-8")
    files.append(js)
    md = out / "study.md"
    md.write_text("\n".join([
        f"# Study: {sc.name}",
        "",
        f"Made by `{command}`.",
        "",
        f"{result.samples} initial states, uniform in xi in [{s.xi_low}, {s.xi_high}], "
        f"xi_dot in [{s.xi_dot_low}, {s.xi_dot_high}] (NumPy default_rng, seed {result.seed}); gains "
        f"{sc.gains.as_dict()}; horizon {sc.duration:g} s; batch RK4 with step {s.step:g} s. Converged: every "
        f"abs(e_i) < {s.tolerance:g} at the end ({'against the origin' if sc.controller == 'positioning' else 'against the reference'}); "
        "peaks and settling times are over the converged runs. Stopped: the run was stopped at a singular "
        f"zero crossing of D (paper's law) or because abs(xi2_ez) passed {sc.simulation.max_xi2_ez:g} (a "
        "diverging run).",
        "",
        table_markdown(result),
        "",
        *[f"![{f.stem}](figures/{f.name})\n" for f in files if f.suffix == ".png"],
    ]), encoding="utf-8")
    files.append(md)
    return files
