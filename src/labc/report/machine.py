"""A run of a planar machine seen as the machine: its point P, forces and its angle (the arm's passive angle, the hovercraft's heading).

The chained-form figures (:mod:`labc.report.figures`) show xi, u and D; a run of a
:class:`~labc.plants.planar.PlanarMachine` has a physical side too. This module rebuilds
the machine of a run from its resolved scenario, takes the physical signals out of the
run (the path of P and of its reference, the forces, theta) and draws them in one figure,
``machine.png``. The animation (:mod:`labc.report.animate`) uses the same signals.

Importing it does not import Matplotlib; :func:`machine_figure` does.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from labc.errors import ScenarioError
from labc.plants import PLANTS
from labc.plants.planar import PlanarMachine

#: Units of the machines' inputs, by input name.
FORCE_UNITS = {"F1": "N", "F2": "N", "F": "N", "F_lat": "N", "tau": "N m"}
#: What each input is, for legends.
FORCE_MEANING = {"F1": "joint 1 (along x)", "F2": "joint 2 (along y)", "F": "surge thrust",
                 "F_lat": "lateral thrust", "tau": "torque"}


def plant_of(scenario: dict[str, Any], where: str = "result.json") -> Any:
    """The plant of a resolved scenario (``result.json``'s ``"scenario"``), rebuilt from its ``[plant]`` table.

    Parameters
    ----------
    scenario : dict
        The resolved scenario of a run.
    where : str
        The file it came from, for messages.

    Raises
    ------
    ScenarioError
        The plant kind is not registered or its parameters are refused.
    """
    table = scenario.get("plant") or {"kind": "chained"}
    if not isinstance(table, dict):
        raise ScenarioError(f"{where}: scenario.plant is {type(table).__name__}, not a table; write the run again "
                            "with labc run")
    kind = table.get("kind", "chained")
    if kind not in PLANTS:
        raise ScenarioError(f"{where}: plant kind {kind!r} is not registered here (known: {', '.join(PLANTS)}); "
                            "animate it with the labc that made it")
    params = {k: v for k, v in table.items() if k != "kind"}
    try:
        return PLANTS[kind](**params)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{where}: its plant table cannot be rebuilt ({exc}); write the run again with "
                            "labc run") from None


def machine_of(result: Any) -> PlanarMachine | None:
    """The planar machine of a run, or None when its plant is not one (the chained form)."""
    plant = plant_of(result.scenario)
    return plant if isinstance(plant, PlanarMachine) else None


@dataclass(frozen=True)
class MachineSignals:
    """The physical signals of a machine run, one row per output row of the run.

    Attributes
    ----------
    t : ndarray
        Output times, s.
    state : ndarray
        ``(n, 6)``: x, y, theta, x_dot, y_dot, theta_dot.
    point : ndarray
        ``(n, 2)``: the point P (``plant.point``), m.
    point_ref : ndarray or None
        ``(n, 2)``: where the references put P, ``(xi1_ref + lam, xi3_ref)``; None when the
        run has no reference columns.
    target : tuple of float or None
        Where positioning parks P: the machine at the origin puts it at ``(lam, 0)``.
    forces : dict of str to ndarray
        The machine's inputs by name (N, or N m for a torque).
    sampled : bool
        A sampled run (inputs held between samples: drawn as steps).
    """

    t: np.ndarray
    state: np.ndarray
    point: np.ndarray
    point_ref: np.ndarray | None
    target: tuple[float, float] | None
    forces: dict[str, np.ndarray]
    sampled: bool


def machine_signals(result: Any, plant: PlanarMachine) -> MachineSignals:
    """Take the physical signals of a machine run out of its columns.

    Raises
    ------
    ScenarioError
        The run lacks the machine's state or input columns.
    """
    s, has = result.signals, set(result.columns)
    needed = [*plant.state_names, *plant.input_names]
    missing = [c for c in needed if c not in has]
    if missing:
        raise ScenarioError(f"timeseries.csv: no column {', '.join(missing)} for plant {plant.kind!r}; it is not "
                            "the time series of this machine's run: write the run again with labc run")
    state = np.column_stack([np.asarray(s[c], dtype=float) for c in plant.state_names])
    ref = None
    if "xi1_ref" in has and "xi3_ref" in has:
        # P = (xi1 + lam, xi3): its reference from the chained references, with the plant's own lam.
        ref = np.column_stack([np.asarray(s["xi1_ref"], dtype=float) + plant.lam, np.asarray(s["xi3_ref"], dtype=float)])
    target = (plant.lam, 0.0) if result.scenario.get("task") == "positioning" else None
    sampled = result.metadata.get("simulator", {}).get("kind") == "sampled"
    return MachineSignals(t=np.asarray(s["t"], dtype=float), state=state, point=plant.point(state), point_ref=ref,
                          target=target, forces={name: np.asarray(s[name], dtype=float) for name in plant.input_names},
                          sampled=sampled)


def stop_label(result: Any) -> str | None:
    """``"singular at t = 3.521 s"`` for a run that stopped early, None for one that completed."""
    if result.stop is None or result.status.value == "completed":
        return None
    return f"{result.status.value} at t = {result.stop.time:.4g} s"


def machine_title(plant: PlanarMachine) -> str:
    """A short name of the machine with its geometry (``"PPR arm ($l$ = 0.2 m, $\\lambda$ = 0.3 m)"``, mathtext)."""
    if plant.kind == "ppr":
        return f"PPR arm ($l$ = {plant.l:g} m, $\\lambda$ = {plant.lam:.3g} m)"
    if plant.kind == "hovercraft":
        return (f"hovercraft ($d$ = {plant.d:g} m, $\\lambda$ = {plant.lam:.3g} m)" if plant.lam > 0
                else "hovercraft (steered by a torque)")
    return f"{type(plant).__name__} ($\\lambda$ = {plant.lam:.3g} m)"


def machine_figure(result: Any, plant: PlanarMachine, path_stem: str | Path, *, note: str | None = None,
                   formats: Sequence[str] = ("png",)) -> list[Path]:
    """The machine figure of a run: the path of P against its reference, the forces, and theta.

    Left: P in the plane (equal axes, metres), its reference path, the start, and the target
    of a positioning task. Right: the forces, one panel per unit (N; N m for a torque), and
    the passive angle theta with the map's limit +-theta_max (dashed, beyond it shaded),
    or, when theta stays far inside it, the limit stated instead of squashing theta flat.

    Parameters
    ----------
    result : Result
        A run of a planar machine.
    plant : PlanarMachine
        Its machine (:func:`machine_of`).
    path_stem : str or Path
        Output path without extension (``figures/machine``).
    note : str, optional
        Second title line (how the run was simulated, where it stopped).
    formats : sequence of str
        File formats.

    Returns
    -------
    list of Path
        The files written.
    """
    import matplotlib.pyplot as plt  # no backend forced: the labc command picks Agg, a Python user keeps theirs

    from labc.report.figures import (
        BLUE,
        GREEN,
        ORANGE,
        RED,
        STYLE,
        Curve,
        _save,
        draw_curves,
    )

    sig = machine_signals(result, plant)
    path_stem = Path(path_stem)
    path_stem.parent.mkdir(parents=True, exist_ok=True)
    stop = result.stop.time if result.stop is not None and result.status.value in ("singular", "diverged") else None
    symlog = result.status.value == "diverged"
    step = "steps-post" if sig.sampled else "default"
    by_unit: dict[str, list[str]] = {}
    for name in sig.forces:
        by_unit.setdefault(FORCE_UNITS.get(name, ""), []).append(name)
    colors = [BLUE, ORANGE, GREEN]
    n_right = len(by_unit) + 1
    with plt.rc_context(STYLE):
        fig = plt.figure(figsize=(7.0, max(3.6, 1.7 * n_right + 0.6)), layout="constrained")
        grid = fig.add_gridspec(n_right, 2, width_ratios=(1.0, 1.1))
        ax_path = fig.add_subplot(grid[:, 0])
        _draw_path(ax_path, sig, plant, RED, BLUE)
        axes = [fig.add_subplot(grid[0, 1])]
        axes += [fig.add_subplot(grid[i, 1], sharex=axes[0]) for i in range(1, n_right)]
        for ax, (unit, names) in zip(axes, by_unit.items()):
            curves = [Curve(sig.t, sig.forces[n], f"${_tex(n)}$: {FORCE_MEANING.get(n, n)}", colors[j % 3],
                            drawstyle=step) for j, n in enumerate(names)]
            draw_curves(ax, curves, stop=stop, symlog=symlog)
            ax.set_ylabel(f"force ({unit})" if unit == "N" else f"torque ({unit})" if unit else "input")
            ax.legend(loc="best", framealpha=0.85)
            ax.tick_params(labelbottom=False)
        ax_theta = axes[-1]
        _draw_theta(ax_theta, sig, plant, stop)
        ax_theta.set_xlabel("time t (s)")
        name = result.scenario.get("name", "run")
        return _save(fig, ax_path, path_stem, f"{name}: {machine_title(plant)}", note, formats)


def _tex(name: str) -> str:
    """``F_lat`` -> ``F_{lat}``, ``tau`` -> ``\\tau``, ``F1`` -> ``F_1`` (legend labels)."""
    if name == "tau":
        return "\\tau"
    if name[1:].isdigit():
        return f"{name[0]}_{name[1:]}"
    head, _, tail = name.partition("_")
    return f"{head}_{{\\mathrm{{{tail}}}}}" if tail else name


def _draw_path(ax: Any, sig: MachineSignals, plant: PlanarMachine, ref_color: str, color: str) -> None:
    """P in the plane against its reference; equal axes in metres."""
    p = sig.point
    ok = np.all(np.isfinite(p), axis=1)
    ax.plot(p[ok, 0], p[ok, 1], color=color, label=f"P: {plant.point_name}")
    if sig.point_ref is not None and not _is_point(sig.point_ref):  # on top: dashed, P shows through
        ax.plot(sig.point_ref[:, 0], sig.point_ref[:, 1], color=ref_color, linestyle="--", label="reference of P")
    if ok.any():
        first, last = p[ok][0], p[ok][-1]
        ax.plot(*first, marker="o", color=color, markersize=4, linestyle="none", label="start")
        ax.plot(*last, marker="s", color=color, markersize=4, linestyle="none", label="end")
    if sig.target is not None:
        ax.plot(*sig.target, marker="x", color=ref_color, markersize=6, mew=1.5, linestyle="none",
                label=f"target ({sig.target[0]:.3g}, 0) m")
    shown = [p[ok]] + ([sig.point_ref] if sig.point_ref is not None else []) + (
        [np.array([sig.target])] if sig.target is not None else [])
    everything = np.concatenate(shown)
    everything = everything[np.all(np.isfinite(everything), axis=1)]
    span = np.ptp(everything, axis=0) if len(everything) else np.zeros(2)
    to_scale = span.min() >= 0.25 * span.max()
    if to_scale:
        ax.set_aspect("equal", adjustable="datalim")
    # else a path much longer than wide: to scale it would be a flat line; the label says so
    ax.set_xlabel("x of P (m)" + ("" if to_scale else "    (x and y to different scales)"))
    ax.set_ylabel("y of P (m)")
    ax.legend(loc="best", framealpha=0.85)


def _is_point(path: np.ndarray) -> bool:
    """A reference path that never moves (positioning without a plan): shown as its target only."""
    finite = path[np.all(np.isfinite(path), axis=1)]
    return len(finite) == 0 or bool(np.all(np.ptp(finite, axis=0) == 0.0))


def _draw_theta(ax: Any, sig: MachineSignals, plant: PlanarMachine, stop: float | None) -> None:
    """theta(t) with +-theta_max; the limit drawn when theta comes within reach of it, stated otherwise."""
    from labc.report.figures import RED, Curve, draw_curves

    theta = sig.state[:, 2]
    # Linear axes even for a stop or a divergence: theta is an angle, and how far past the limit it went is the point.
    draw_curves(ax, [Curve(sig.t, theta, f"$\\theta$: {plant.angle_name}")])
    if stop is not None:
        ax.axvline(stop, color="k", linestyle=":", linewidth=0.9, label=f"stop, t = {stop:.4g} s")
    limit = plant.theta_max
    finite = np.abs(theta[np.isfinite(theta)])
    peak = float(finite.max()) if len(finite) else 0.0
    if peak >= 0.25 * limit:
        half = 1.08 * max(np.pi / 2, min(peak, 2 * np.pi))  # past pi/2 the map broke down: shown, to 2 pi at most
        for sign in (1.0, -1.0):  # beyond the limit, shaded: where the chained form no longer describes the machine
            ax.axhline(sign * limit, color=RED, linestyle="--", linewidth=0.9,
                       label=f"$\\pm\\theta_{{max}}$ = $\\pm${limit:g} rad" if sign > 0 else None)
            ax.axhspan(sign * limit, sign * half, color=RED, alpha=0.1, linewidth=0)
        ax.set_ylim(-half, half)
    else:
        share = 100.0 * peak / limit
        ax.text(0.99, 0.03, f"limit $\\pm\\theta_{{max}}$ = $\\pm${limit:g} rad off scale (peak $|\\theta|$ "
                f"{share:.2g} % of it)", transform=ax.transAxes, ha="right", va="bottom", fontsize=6, color="0.3")
    ax.set_ylabel("$\\theta$ (rad)")
    ax.legend(loc="upper left", framealpha=0.85)
