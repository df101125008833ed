"""The files of ``labc robustness``: robustness.csv, robustness.json, robustness.md, figures/robustness.png.

Layout of the output folder::

    robustness.csv          one row per run (labc.analysis.robustness.columns_for), the nominal first
    robustness.json         the same rows, the nominal scenario, the levels, each run's status, message and notes
    robustness.md           the tables for people, one per family, and how each family degrades
    figures/robustness.png  IAE of e1, e2, e3 (rows) against the level of each family (columns), log scale
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from labc.analysis.robustness import ALL, FAMILIES, NOMINAL, RobustnessResult, RobustnessRun
from labc.report.compare_report import markdown_cell, table_csv

#: Headings of the families.
TITLES: dict[str, str] = {"model_error": "Model error", "noise": "Measurement noise", "force_limit": "Force limits"}
#: Marker of each status that is not completed (the figure's legend names them).
STATUS_MARKERS: dict[str, str] = {"left_region": "D", "diverged": "^", "singular": "X", "failed": "v",
                                  "interrupted": "*"}
#: Error measures of the figure, one row of panels each, and their axis labels.
MEASURES: dict[str, str] = {"iae_e1": "IAE of e1", "iae_e2": "IAE of e2", "iae_e3": "IAE of e3",
                            "final_target_error": "final max(|e1|, |e2|, |e3|)"}
#: The top part of each panel (axes fraction) where the runs that did not complete are marked.
BAND = 0.7


def level_text(run: RobustnessRun) -> str:
    """A run's level as its family states it: a signed percentage, a standard deviation, a percentage of the peak."""
    if run.family == "model_error":
        return f"{run.level:+.0%}"
    if run.family == "noise":
        return "0 (sampled)" if run.level == 0 else f"{run.level:g}"
    if run.family == "force_limit":
        return f"{run.level:.0%}"
    return "-"


def robustness_csv(result: RobustnessResult) -> str:
    """robustness.csv: the header ``result.columns``, one row per run (empty cells where undefined)."""
    return table_csv(result.columns, result.rows())


def robustness_payload(result: RobustnessResult) -> dict[str, Any]:
    """robustness.json: the nominal scenario, the levels, the rows and each run's message and notes."""
    lv = result.levels
    runs = [{"family": r.family, "parameter": r.parameter, "level": r.level, "status": r.result.status.value,
             "message": r.result.message, "notes": list(r.result.notes)} for r in result.runs]
    return {"scenario": result.scenario.to_dict(), "columns": list(result.columns), "rows": result.rows(),
            "levels": {"model_errors": list(lv.model_errors), "parameters": list(lv.parameters or ()),
                       "noise": list(lv.noise), "force_fractions": list(lv.force_fractions), "seed": lv.seed,
                       "noise_sample_time": result.sample_time},
            "runs": runs, "notes": list(result.notes), "elapsed_s": result.elapsed}


def _severity(run: RobustnessRun) -> float:
    """How far a run is from the nominal: |model error|, the noise std, 1 / force fraction."""
    if run.family == "force_limit":
        return 1.0 / run.level
    return abs(run.level)


def _up_to(family: str, runs: list[RobustnessRun]) -> str:
    """The mildest-to-``runs`` range of a family in words (``runs``: those at the largest severity reached)."""
    if family == "model_error":
        signs = {np.sign(r.level) for r in runs}
        size = f"{abs(runs[0].level):.0%}"
        return f"for model errors up to {size} either way" if len(signs) > 1 else f"up to {level_text(runs[0])}"
    if family == "noise":
        return f"up to noise std {runs[0].level:g}"
    return f"with limits down to {runs[0].level:.0%} of the nominal peaks"


def degradation(result: RobustnessResult, family: str) -> str:
    """One sentence: up to which level every run of ``family`` completed, and which runs did not."""
    runs = result.family(family)
    if not runs:
        return "no run (interrupted before this family)." if result.interrupted else "no run."
    stopped = [r for r in runs if r.result.status.value != "completed"]
    first = min((_severity(r) for r in stopped), default=np.inf)
    safe = [r for r in runs if _severity(r) < first]
    if safe:
        reached = max(_severity(r) for r in safe)
        head = "every run completed " + _up_to(family, [r for r in safe if _severity(r) == reached])
    else:
        head = "a run did not complete already at the mildest level"
    if not stopped:
        return head + "."
    worst = "; ".join(f"{r.parameter} at {level_text(r)}: {r.result.status.value} at t = {r.row['t_end']:.3g} s"
                      for r in stopped)
    return f"{head}; did not complete: {worst}."


def robustness_markdown(result: RobustnessResult, command: str, figure: bool = True) -> str:
    """robustness.md: the nominal run, one table per family, the runs that stopped and the definitions."""
    sc = result.scenario
    inputs = [c[len("peak_abs_"):] for c in result.columns if c.startswith("peak_abs_") and c != "peak_abs_theta"]
    shown = ("parameter", "level", "status", "t_end", "final_abs_e1", "final_abs_e2", "final_abs_e3", "iae_e1",
             "iae_e2", "iae_e3", *[f"peak_abs_{n}" for n in inputs], "peak_abs_theta")
    header = ("parameter", "level", "status", "ended, s", "final abs e1", "final abs e2", "final abs e3", "IAE e1",
              "IAE e2", "IAE e3", *[f"peak abs {n}" for n in inputs], "peak abs theta, rad")

    def table(runs: list[RobustnessRun], extra: bool = False) -> list[str]:
        cols = (*shown, "setting") if extra else shown
        names = (*header, "limit") if extra else header
        lines = ["| " + " | ".join(names) + " |", "|" + "---|" * len(cols)]
        for r in runs:
            cells = [level_text(r) if c == "level" else markdown_cell(r.row[c]) for c in cols]
            lines.append("| " + " | ".join(cells) + " |")
        return lines

    lv = result.levels
    plant = sc.build_plant()
    lines = [f"# Robustness: {sc.name}", "", *([sc.description.strip(), ""] if sc.description.strip() else []),
             f"Machine: {plant!r}, task {sc.task}, horizon {sc.duration:g} s, controller {sc.controller}. "
             f"Made by `{command}` ({len(result.runs)} runs in {result.elapsed:.0f} s).", ""]
    lines += [f"- {note}" for note in result.notes] + ([""] if result.notes else [])
    if figure:
        lines += ["![IAE of e1, e2, e3 and the largest final error against each perturbation]"
                  "(figures/robustness.png)", ""]
    lines += ["## Nominal run", "", "The reference row: the scenario with the exact model, exact measurements and "
              "no force limits.", ""] + table(result.family(NOMINAL)) + [""]
    described = {
        "model_error": f"The controller's model has (1 + level) times the true value of {', '.join(lv.parameters)} "
                       f"('{ALL}': every one of them at once); the machine simulated is the true one. A model of "
                       "other link parameters has another lam, so it maps the state, the path of P and the chained "
                       "inputs to forces wrongly. Reference: the nominal run.",
        "noise": f"White Gaussian noise of standard deviation 'level' on x, y (m), theta (rad) and on their rates "
                 f"(m/s, rad/s), drawn afresh at each sample (seed {lv.seed} at every level, so the levels scale "
                 f"the same draws); the controller is sampled every {result.sample_time:g} s with the input held. "
                 "Reference: level 0, the same sampled controller without noise.",
        "force_limit": "Each input saturated at 'level' times its own peak abs value in the nominal run (that "
                       f"input alone, or '{ALL}' inputs at once); the forces recorded are those the machine "
                       "received. Reference: the nominal run (100 % leaves it unchanged unless the nominal peak "
                       "is passed between output rows).",
    }
    for family in FAMILIES:
        lines += [f"## {TITLES[family]}", "", described[family], "",
                  f"How it degrades: {degradation(result, family)}", ""]
        lines += table(result.family(family), extra=family == "force_limit") + [""]
    stopped = [r for r in result.runs if r.result.status.value != "completed"]
    if stopped:
        lines += ["## Runs that did not complete", ""]
        for r in stopped:
            what = "nominal" if r.family == NOMINAL else f"{TITLES[r.family]}, {r.parameter} at {level_text(r)}"
            lines.append(f"- **{what}**: {r.result.status.value}: {r.result.message}")
        lines.append("")
    lines += ["## Definitions", "",
              "Statuses are those of `labc run`: `left_region`, the machine's angle reached plant.theta_max, where "
              "its chained-form map ends; `singular`, a zero of D = xi1'' where N does not vanish; `diverged`, a "
              "state or input past simulation.divergence_bound. 'ended': when the run ended. The final errors and "
              "the IAE (int abs(e) dt, trapezoidal on the output rows) are over the simulated part: a run that "
              "stopped early has smaller integrals, and its status says so. Peaks are over the output rows. "
              "All columns, and `converged` (every error below 1e-3 at the end), are in `robustness.csv`.", ""]
    return "\n".join(lines)


def robustness_figure(result: RobustnessResult, out_dir: Path, formats: Sequence[str] = ("png",)) -> list[Path]:
    """figures/robustness.png: the IAE of e1, e2, e3 and the largest final error (rows) against each family's level.

    One column per family, log scales. The nominal value is a dashed line in every panel
    (the noise column adds the noise-free sampled run, dotted) and the nominal run is the
    model-error curves' point at 0 %. Only completed runs are joined by the curves: a run
    that did not complete (its integrals are of a shorter run, not a better one) sits at the
    top of its panel with its status's marker.
    """
    import matplotlib.pyplot as plt  # no backend forced: the labc command picks Agg, a Python user keeps theirs
    import matplotlib.patches
    import matplotlib.ticker
    from matplotlib.lines import Line2D

    from labc.report.figures import STYLE

    out_dir.mkdir(parents=True, exist_ok=True)
    nominal = result.nominal
    palette = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]
    seen: set[str] = set()
    written: list[Path] = []

    def x_of(run: RobustnessRun) -> float:
        return run.level if run.family == "noise" else 100.0 * run.level

    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(len(MEASURES), len(FAMILIES), figsize=(8.0, 8.0), sharey="row", sharex="col",
                                 squeeze=False)
        for j, family in enumerate(FAMILIES):
            runs = result.family(family)
            groups = list(dict.fromkeys(r.parameter for r in runs))
            for i, (measure, label) in enumerate(MEASURES.items()):
                ax = axes[i, j]
                ref = nominal.row.get(measure)
                if ref is not None:
                    ax.axhline(ref, color="k", linestyle="--", linewidth=0.9)
                if family == "noise":
                    clean = [r for r in runs if r.level == 0 and r.row[measure] is not None]
                    if clean:
                        ax.axhline(clean[0].row[measure], color="0.45", linestyle=":", linewidth=1.2)
                for g, group in enumerate(groups):
                    members = [r for r in runs if r.parameter == group and not (family == "noise" and r.level == 0)]
                    if family == "model_error":  # no error is the nominal run itself (bit for bit)
                        members = sorted([*members, nominal], key=lambda r: r.level)
                    done = [r for r in members if r.result.status.value == "completed" and r.row[measure] is not None]
                    color = palette[g % len(palette)]
                    # Earlier curves wider, so that one that another follows exactly stays visible.
                    ax.plot([x_of(r) for r in done], [r.row[measure] for r in done], "-o", color=color,
                            markersize=3, linewidth=2.4 - 0.5 * g, label=group, zorder=3 + g)
                    for r in members:
                        if r in done:
                            continue
                        if not ax.patches:  # the band of the runs that did not complete
                            ax.add_patch(matplotlib.patches.Rectangle((0, BAND), 1, 1 - BAND, transform=ax.transAxes,
                                                                      color="0.94", zorder=0, linewidth=0))
                        status = r.result.status.value if r.result.status.value != "completed" else "undefined"
                        seen.add(status)
                        ax.plot([x_of(r)], [0.95 - 0.07 * g], STATUS_MARKERS.get(status, "s"), color=color,
                                markersize=6, markerfacecolor="white", markeredgewidth=1.3, clip_on=False, zorder=8,
                                transform=ax.get_xaxis_transform())
                ax.set_yscale("log")
                if j == 0:
                    ax.set_ylabel(label)
            top = axes[0, j]
            top.set_title(TITLES[family], pad=16)
            if len(groups) > 1:
                top.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=len(groups), fontsize=6,
                           frameon=False, handlelength=1.5, columnspacing=1.0)
            # Limits and ticks from the levels asked for, so that one level (or none completed) still reads.
            bottom = axes[-1, j]
            if family == "model_error":
                widest = 100 * max([abs(v) for v in result.levels.model_errors] + [0.01])
                bottom.set_xlim(-1.15 * widest, 1.15 * widest)
            else:
                values = sorted({r.level for r in runs if r.level > 0}) or [1.0]
                shown = [100 * v for v in values] if family == "force_limit" else values
                bottom.set_xscale("log")
                bottom.set_xlim(min(shown) / 1.5, max(shown) * 1.5)
                bottom.set_xticks(shown, [f"{v:g}" if family == "force_limit" else f"{v:.0e}".replace("e-0", "e-")
                                          for v in shown])
                bottom.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
                if family == "force_limit":
                    bottom.invert_xaxis()  # tighter limits to the right: worse outwards, as in the other columns
            axes[-1, j].set_xlabel({"model_error": "model error, % of the true value",
                                    "noise": "noise std (m, rad; m/s, rad/s)",
                                    "force_limit": "force limit, % of the nominal peak"}[family])
        for row in axes:  # headroom at the top of each row for the marks of the runs that stopped
            low, high = row[0].get_ylim()
            top = high * (high / low) ** ((1 - BAND) / BAND + 0.05)
            row[0].set_ylim(low, top)
            limit = low * (top / low) ** BAND
            plain = np.log10(limit / low) < 1.6  # under two decades of data: label 1, 2, 5 of each decade

            def label(v: float, _pos: Any, limit: float = limit, plain: bool = plain) -> str:
                if v > limit * (1 + 1e-9):
                    return ""  # none in the band: a mark there is a status, not a value
                return f"{v:g}" if plain else f"$10^{{{int(round(np.log10(v)))}}}$"

            if plain:
                row[0].yaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
            row[0].yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(label))
            row[0].yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        status = nominal.result.status.value
        handles = [Line2D([], [], color="k", linestyle="--", linewidth=0.9, label="nominal run" + (
                       "" if status == "completed" else f" ({status} at t = {nominal.row['t_end']:.3g} s)")),
                   Line2D([], [], color="0.45", linestyle=":", linewidth=1.2, label="sampled, no noise")]
        handles += [Line2D([], [], linestyle="", marker=STATUS_MARKERS.get(s, "s"), color="k", markerfacecolor="white",
                           label=s) for s in sorted(seen)]
        fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=7, frameon=False,
                   title="open marks in the grey band: runs that did not complete, by status (their values would be "
                         "of a shorter run)" if seen else None, title_fontsize=7)
        sc = result.scenario
        fig.suptitle(f"Robustness of {sc.name} ({sc.task}, {sc.duration:g} s): how the errors grow under each "
                     "perturbation", fontsize=8)
        fig.tight_layout(rect=(0, 0.05, 1, 1))
        for fmt in formats:
            path = out_dir / f"robustness.{fmt}"
            fig.savefig(path, dpi=150)
            written.append(path)
        plt.close(fig)
    return written


def write_robustness(result: RobustnessResult, staging: Path, command: str, formats: Sequence[str] = ("png",),
                     figures: bool = True) -> list[Path]:
    """Every file of ``labc robustness`` under ``staging`` (moved into place by the caller)."""
    from labc.simulate.result import _jsonable

    written: list[Path] = []
    if figures and result.runs:
        written += robustness_figure(result, staging / "figures", formats)
    (staging / "robustness.csv").write_text(robustness_csv(result), encoding="utf-8")
    (staging / "robustness.json").write_text(json.dumps(_jsonable(robustness_payload(result)), indent=2,
                                                        allow_nan=False) + "\n", encoding="utf-8")
    markdown = robustness_markdown(result, command, figure=figures and "png" in formats)
    (staging / "robustness.md").write_text(markdown, encoding="utf-8")
    return written + [staging / "robustness.csv", staging / "robustness.json", staging / "robustness.md"]
