"""Animations of a planar machine's run: the machine moving, its point P and P's reference.

``animate_run(RUN_DIR)`` reads the ``timeseries.csv`` and ``result.json`` that ``labc run``
wrote for a scenario with ``[plant] kind = "ppr"`` or ``"hovercraft"``, rebuilds the machine
from the resolved scenario (its ``lam``, ``l``, ``point()``: the geometry is the plant's own,
never derived again here) and writes ``animation.gif`` (and ``animation.mp4`` when
Matplotlib finds ffmpeg) into the folder.

Drawn, to scale in metres on equal axes fixed for the whole run:

* PPR arm: the x rail with joint 1's carriage, the carriage's y column with joint 2's
  carriage, the passive joint, the link through its centre of mass to its centre of
  percussion P, arrows of the joint forces F1 and F2;
* hovercraft: the body (a uniform 2:1 rectangle with the plant's mass and inertia), its
  heading, arrows of the thrusts (or an arc for a torque), the centre of mass's trail;
* for both: P with its trail, P's reference path and where the reference is now (a
  positioning task: its target, P of the machine at the origin, ``(lam, 0)``), the time and,
  at the end of a run that stopped, how it stopped.

Rows are decimated to at most ``max_frames`` frames evenly spaced in time, and never more
than ``fps`` per simulated second (playback is real time or faster). Frames are drawn by
blitting (the axes, references and legend once, the moving parts per frame) and written
with Pillow in one shared palette: a 60 s run of 300 frames takes a few seconds. The last
frame is held for :data:`HOLD_SECONDS`.

Matplotlib and Pillow are imported when drawing, not with this module.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from labc.errors import ScenarioError
from labc.plants.planar import PlanarMachine
from labc.report.machine import (
    MachineSignals,
    machine_signals,
    machine_title,
    plant_of,
    stop_label,
)

GIF_FILE = "animation.gif"
MP4_FILE = "animation.mp4"
DEFAULT_FPS = 25
DEFAULT_MAX_FRAMES = 300
#: Bounds of fps (GIF times frames in hundredths of a second; viewers slow down faster ones).
FPS_RANGE = (1, 50)
#: Bounds of max_frames (Pillow holds every frame of a GIF while writing it: ~0.4 MB each).
MAX_FRAMES_RANGE = (2, 1000)
#: How long the last frame stays on screen, s: time to read the final state and the status.
HOLD_SECONDS = 1.5
#: Colours: P blue (the run), its reference red dashed (the paper's conventions), forces green and orange.
P_COLOR, REF_COLOR, FORCE_COLORS, MACHINE_COLOR = "tab:blue", "tab:red", ("tab:green", "tab:orange"), "0.25"
#: Size of P's marker, points.
P_SIZE = 7
#: Frame width in inches at :data:`DPI`; the height follows the run's extent (within HEIGHT_RANGE).
WIDTH, HEIGHT_RANGE, DPI = 8.0, (4.8, 8.0), 100
LEGEND_COLUMNS = 3
_STYLE = {"font.size": 9, "axes.titlesize": 9, "legend.fontsize": 8, "axes.grid": True, "grid.alpha": 0.3}


@dataclass(frozen=True)
class Animation:
    """What :func:`animate_result` wrote.

    Attributes
    ----------
    files : list of Path
        ``animation.gif`` and, when written, ``animation.mp4``.
    frames : int
        Frames drawn (the GIF holds exactly these).
    size : tuple of int
        Frame width and height, pixels.
    fps : int
        Frames per second of playback.
    speed : float
        Simulated seconds per second of playback (1: real time).
    """

    files: list[Path]
    frames: int
    size: tuple[int, int]
    fps: int
    speed: float

    def describe(self) -> str:
        """One line for the terminal: ``"120 frames of 800x480 px, 4.8 s at 25 fps, x2 real time"``."""
        playing = self.frames / self.fps
        pace = "real time" if abs(self.speed - 1.0) < 0.05 else f"x{self.speed:.2g} real time"
        return f"{self.frames} frames of {self.size[0]}x{self.size[1]} px, {playing:.3g} s at {self.fps} fps, {pace}"


def frame_rows(t: np.ndarray, fps: int = DEFAULT_FPS, max_frames: int = DEFAULT_MAX_FRAMES) -> np.ndarray:
    """Row indices of the frames of an animation: evenly spaced in time, first and last row included.

    At most ``max_frames`` frames, at most one per row, and at most ``fps`` per simulated
    second, so that playback at ``fps`` is real time or faster. Each frame shows the row
    nearest its time; rows that are not finite (``t`` NaN) are never chosen.

    Parameters
    ----------
    t : ndarray
        Times of the rows that may be drawn, ascending, s.
    fps : int
        Frames per second of playback.
    max_frames : int
        Largest number of frames.

    Returns
    -------
    ndarray of int
        Ascending row indices, no repeats.
    """
    t = np.asarray(t, dtype=float)
    rows = np.flatnonzero(np.isfinite(t))
    if len(rows) <= 1:
        return rows
    times = t[rows]
    span = float(times[-1] - times[0])
    n = int(min(max_frames, len(rows), max(2, math.floor(span * fps + 1e-9) + 1)))
    wanted = np.linspace(times[0], times[-1], n)
    right = np.clip(np.searchsorted(times, wanted), 1, len(times) - 1)
    nearest = np.where(wanted - times[right - 1] <= times[right] - wanted, right - 1, right)
    return rows[np.unique(nearest)]


def mp4_available() -> bool:
    """True when Matplotlib finds ffmpeg, so MP4 can be written.

    Matplotlib looks for ``rcParams["animation.ffmpeg_path"]`` (``ffmpeg`` on the PATH by
    default); failing that, the ffmpeg binary of the ``imageio-ffmpeg`` wheel is used when that
    package is installed (``pip install labc[video]``).
    """
    import matplotlib
    from matplotlib import animation

    if animation.writers.is_available("ffmpeg"):
        return True
    try:
        import imageio_ffmpeg
    except ImportError:
        return False
    if matplotlib.rcParams["animation.ffmpeg_path"] != "ffmpeg":
        return False  # the user chose a path of their own (and it is not there): respect it
    try:
        matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:
        return False
    return bool(animation.writers.is_available("ffmpeg"))


def read_machine_run(run_dir: str | Path) -> tuple[Any, PlanarMachine]:
    """The result of a machine run read from its folder, and its machine rebuilt.

    Raises
    ------
    ResultFileError
        A file of the run is missing or not what ``labc run`` writes (one line naming the file).
    ScenarioError
        The run's plant is not a machine (the chained form), or cannot be rebuilt.
    """
    import json

    from labc.simulate.result import (
        DATA_FILES,
        RESULT_FILE,
        TIMESERIES_FILE,
        Result,
        ResultFileError,
    )

    run_dir = Path(run_dir)
    again = f"make it again with labc run SCENARIO --out {run_dir} --force"
    if not run_dir.is_dir():
        raise ResultFileError(f"{run_dir}: no such folder; give the --out folder of a labc run")
    data = [name for name in DATA_FILES.values() if (run_dir / name).is_file()]  # whichever --format wrote
    for name in (RESULT_FILE, data[0] if data else TIMESERIES_FILE):
        if not (run_dir / name).is_file():
            raise ResultFileError(f"{run_dir / name}: no such file; {run_dir} is not a complete run folder: {again}")
    json_path = run_dir / RESULT_FILE
    try:
        payload = json.loads(json_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ResultFileError(f"{json_path}: cannot be read ({_short(exc)}); {again}") from None
    if not isinstance(payload, dict) or not isinstance(payload.get("scenario"), dict):
        raise ResultFileError(f"{json_path}: has no \"scenario\" table, so it is not a labc run's result; {again}")
    plant = plant_of(payload["scenario"], where=str(json_path))
    if not isinstance(plant, PlanarMachine):  # refused before the time series is read
        raise ScenarioError(f"{run_dir}: plant {plant.kind!r} has no machine to draw; animate a run of a [plant] "
                            "kind = 'ppr' or 'hovercraft' scenario")
    try:
        result = Result.read(run_dir)
    except ResultFileError as exc:
        raise ResultFileError(f"{exc}; {again}") from None
    except (ValueError, KeyError, TypeError, IndexError) as exc:  # a damaged row or table that Result.read met
        raise ResultFileError(f"{run_dir / TIMESERIES_FILE} or {json_path}: not what labc run writes "
                              f"({_short(exc)}); {again}") from None
    return result, plant


def _short(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:120] or type(exc).__name__


def check_settings(fps: int, max_frames: int, formats: Sequence[str] | None) -> tuple[str, ...]:
    """Validated ``fps``, ``max_frames`` and formats: the formats to write (``None``: GIF, and MP4 when possible).

    Raises
    ------
    ScenarioError
        A value out of range, an unknown format, or MP4 asked for without ffmpeg.
    """
    lo, hi = FPS_RANGE
    if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or not lo <= fps <= hi:
        raise ScenarioError(f"fps: {fps!r}; use a whole number from {lo} to {hi}")
    lo, hi = MAX_FRAMES_RANGE
    if isinstance(max_frames, bool) or not isinstance(max_frames, (int, np.integer)) or not lo <= max_frames <= hi:
        raise ScenarioError(f"max_frames: {max_frames!r}; use a whole number from {lo} to {hi}")
    if formats is None:
        return ("gif", "mp4") if mp4_available() else ("gif",)
    chosen = tuple(dict.fromkeys(str(f).lower() for f in formats))
    bad = [f for f in chosen if f not in ("gif", "mp4")]
    if bad or "gif" not in chosen:
        raise ScenarioError(f"formats: {tuple(formats)!r}; use ('gif',) or ('gif', 'mp4')")
    if "mp4" in chosen and not mp4_available():
        raise ScenarioError("mp4: Matplotlib finds no ffmpeg; install ffmpeg (or set rcParams['animation.ffmpeg_path']"
                            "), or write the GIF only (labc animate --no-mp4, formats=('gif',))")
    return chosen


def animate_run(run_dir: str | Path, out: str | Path | None = None, fps: int = DEFAULT_FPS,
                max_frames: int = DEFAULT_MAX_FRAMES, formats: Sequence[str] | None = None) -> list[Path]:
    """Animate the run in ``run_dir``: write ``animation.gif`` (and ``animation.mp4``) there or into ``out``.

    Parameters
    ----------
    run_dir : str or Path
        The folder ``labc run`` wrote for a ``[plant] kind = "ppr"`` or ``"hovercraft"`` scenario.
    out : str or Path, optional
        Folder to write into (default ``run_dir``).
    fps : int
        Frames per second of playback (1 to 50).
    max_frames : int
        Largest number of frames (2 to 1000).
    formats : sequence of str, optional
        ``("gif",)`` or ``("gif", "mp4")``; default: GIF, and MP4 when ffmpeg is found.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    ScenarioError
        The run is not a machine's, or a setting is out of range (exit code 2 in the CLI).
    ResultFileError
        A file of the run is missing or damaged.
    OutputError
        The animation cannot be written.
    """
    chosen = check_settings(fps, max_frames, formats)
    result, plant = read_machine_run(run_dir)
    return animate_result(result, plant, Path(out) if out is not None else Path(run_dir), fps=fps,
                          max_frames=max_frames, formats=chosen).files


def animate_result(result: Any, plant: PlanarMachine, out_dir: str | Path, *, fps: int = DEFAULT_FPS,
                   max_frames: int = DEFAULT_MAX_FRAMES, formats: Sequence[str] | None = None,
                   folder: Any = None) -> Animation:
    """Animate a machine run held in memory (``labc run --animate`` calls it before reading anything back).

    Parameters
    ----------
    result : Result
        A run of ``plant``.
    plant : PlanarMachine
        Its machine.
    out_dir : str or Path
        Folder to write ``animation.gif`` (and ``animation.mp4``) into.
    fps, max_frames, formats
        As for :func:`animate_run`.
    folder : OutputFolder, optional
        The output folder being written (its atomic writes are used); default: one made for
        ``out_dir``, writing each file atomically without taking the folder over.

    Returns
    -------
    Animation
    """
    from labc.report.output import OutputFolder

    chosen = check_settings(fps, max_frames, formats)
    if folder is None:
        from labc.errors import OutputError
        from labc.report.output import _describe_os_error

        try:
            Path(out_dir).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{out_dir}: cannot create the folder ({_describe_os_error(exc)}); choose a writable "
                              "path") from None
        folder = OutputFolder(out_dir, option=str(out_dir))  # not entered: it writes atomically, takes nothing over
    movie = MachineMovie(result, plant, fps=fps, max_frames=max_frames)
    files = [folder.write(GIF_FILE, movie.write_gif)]
    if "mp4" in chosen:
        files.append(folder.write(MP4_FILE, movie.write_mp4))
    return Animation(files=files, frames=len(movie.rows), size=movie.size, fps=fps, speed=movie.speed)


# -- drawing --------------------------------------------------------------------------------
class _Scene:
    """The moving parts of one machine: the points it occupies (for the limits), its artists, an update per row.

    Parameters
    ----------
    plant : PlanarMachine
        The machine (its geometry: ``lam``, ``l``, ``point``).
    sig : MachineSignals
        The run's physical signals.
    extent_rows : ndarray
        The rows the view must hold.
    """

    def __init__(self, plant: PlanarMachine, sig: MachineSignals, extent_rows: np.ndarray) -> None:
        self.plant, self.sig, self.extent_rows = plant, sig, extent_rows
        self.animated: list[Any] = []
        self.legend: list[tuple[Any, str]] = []
        self.notes: list[str] = []
        self.moving_ref = sig.point_ref is not None and not _fixed(sig.point_ref)

    def points(self) -> np.ndarray:
        """``(m, 2)``: points the view must show over the run, m."""
        raise NotImplementedError

    def legend_size(self) -> int:
        """Entries the legend will have (the layout leaves room for them before anything is drawn)."""
        raise NotImplementedError

    def build(self, ax: Any, size: float) -> None:
        """Create the artists on ``ax`` (``size``: the larger side of the view, m)."""
        raise NotImplementedError

    def update(self, i: int) -> None:
        """Move the artists to row ``i``."""
        raise NotImplementedError

    # -- P, its path and its reference: the same on every machine ---------------------------
    def _point_entries(self) -> int:
        return 1 + int(self.moving_ref) + int(self.sig.target is not None)

    def _point_extent(self) -> list[np.ndarray]:
        sig, rows = self.sig, self.extent_rows
        out = [sig.point[rows]]
        if sig.point_ref is not None:
            out.append(sig.point_ref[rows])
        if sig.target is not None:
            out.append(np.array([sig.target]))
        return out

    def _build_point(self, ax: Any) -> None:
        sig = self.sig
        self.ref_now = None
        if self.moving_ref:
            ax.plot(sig.point_ref[:, 0], sig.point_ref[:, 1], color=REF_COLOR, linestyle="--", linewidth=1.0,
                    zorder=2)
            self.ref_now, = ax.plot([], [], marker="o", markersize=P_SIZE + 2, markerfacecolor="none", markeredgewidth=1.5,
                                    color=REF_COLOR, linestyle="none", zorder=6)
            self.animated.append(self.ref_now)
            self.legend.append((_proxy(color=REF_COLOR, linestyle="--", marker="o", markerfacecolor="none"),
                                "reference of P (path, now)"))
        if sig.target is not None:
            ax.plot(*sig.target, marker="x", markersize=9, markeredgewidth=2, color=REF_COLOR, linestyle="none",
                    zorder=3)
            self.legend.append((_proxy(color=REF_COLOR, marker="x", linestyle="none", markeredgewidth=2),
                                f"target of P: ({sig.target[0]:.3g}, 0) m"))
        self.trail, = ax.plot([], [], color=P_COLOR, linewidth=1.3, zorder=6.5)  # over the body, under the marks
        self.marker, = ax.plot([], [], marker="o", markersize=P_SIZE, color=P_COLOR, markeredgecolor=P_COLOR,
                               linestyle="none", zorder=9)
        self.animated += [self.trail, self.marker]
        self.legend.insert(0, (_proxy(color=P_COLOR, marker="o"), f"P: {self.plant.point_name} (path)"))

    def _update_point(self, i: int) -> None:
        p = self.sig.point
        self.trail.set_data(p[: i + 1, 0], p[: i + 1, 1])
        self.marker.set_data([p[i, 0]], [p[i, 1]])
        if self.ref_now is not None:
            r = self.sig.point_ref[i]
            self.ref_now.set_data([r[0]], [r[1]])

    # -- forces ---------------------------------------------------------------------------
    def _force_arrows(self, ax: Any, names: Sequence[str], full: float) -> None:
        """An arrow per force; the 98th percentile of |F| over the run is ``full`` metres long (spikes clipped)."""
        from matplotlib.patches import FancyArrowPatch

        from labc.report.machine import FORCE_UNITS, _tex

        self.full = full
        self.arrows: dict[str, Any] = {}
        self.per_unit: dict[str, float] = {}
        for name, color in zip(names, FORCE_COLORS):
            values = np.abs(self.sig.forces[name][self.extent_rows])
            values = values[np.isfinite(values)]
            typical = float(np.percentile(values, 98)) if len(values) else 0.0
            self.per_unit[name] = 1.0 / typical if typical > 0 else 0.0
            arrow = FancyArrowPatch((0, 0), (1, 0), arrowstyle="-|>", mutation_scale=10, color=color,
                                    linewidth=2.0, zorder=8, shrinkA=0, shrinkB=0)
            ax.add_patch(arrow)
            self.arrows[name] = arrow
            self.animated.append(arrow)
            unit = FORCE_UNITS.get(name, "")
            how = (f"arc {TORQUE_SWEEP:.0f} deg = {typical:.2g} {unit}" if name == "tau"
                   else f"arrow {full:.2g} m = {typical:.2g} {unit}")
            self.legend.append((_proxy(color=color, linewidth=2.0), f"${_tex(name)}$ {_FORCE_WORD.get(name, '')}: {how}"))

    def _share(self, name: str, i: int) -> float:
        """Force ``name`` at row ``i`` as a share of its typical size, within +-1.25 (a spike does not cross the view)."""
        value = self.sig.forces[name][i] * self.per_unit[name]
        return 0.0 if not np.isfinite(value) else float(np.clip(value, -1.25, 1.25))

    def _set_arrow(self, name: str, tail: np.ndarray, head: np.ndarray) -> None:
        arrow = self.arrows[name]
        visible = bool(np.all(np.isfinite([*tail, *head])) and math.hypot(*(head - tail)) > 1e-3 * self.full)
        arrow.set_visible(visible)
        if visible:
            arrow.set_positions(tuple(tail), tuple(head))


_FORCE_WORD = {"F1": "joint 1", "F2": "joint 2", "F": "surge", "F_lat": "lateral", "tau": "torque"}
#: Sweep of the torque arc at the torque's typical size (its 98th percentile), degrees.
TORQUE_SWEEP = 180.0


class _PPRScene(_Scene):
    """The PPR arm: the x rail and joint 1's carriage, its y column and joint 2's carriage, the link, P."""

    def _unit(self, size: float) -> float:
        reach = max(self.plant.lam, self.plant.l)
        return float(np.clip(0.12 * reach, 0.008 * size, 0.03 * size))

    def points(self) -> np.ndarray:
        s, rows, plant = self.sig.state, self.extent_rows, self.plant
        e = np.column_stack([np.cos(s[rows, 2]), np.sin(s[rows, 2])])
        joint = s[rows, :2]
        tip = joint + 1.1 * max(plant.lam, plant.l) * e
        pts = np.concatenate([joint, tip, *self._point_extent()])
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        size = float(np.ptp(pts, axis=0).max()) or 1.0
        # The x rail runs below everything the arm reaches; joint 1's carriage sits on it.
        self.unit = u = self._unit(size)
        self.rail_y = float(pts[:, 1].min()) - 0.04 * size - 2.0 * u
        self.column_top = float(pts[:, 1].max()) + 0.04 * size
        under = np.column_stack([pts[:, 0], np.full(len(pts), self.rail_y - 1.2 * u)])
        return np.concatenate([pts, under])

    def legend_size(self) -> int:
        return self._point_entries() + 3 + 2

    def build(self, ax: Any, size: float) -> None:
        from matplotlib.patches import Circle, Rectangle

        plant, u = self.plant, self.unit
        x0, x1 = ax.get_xlim()
        ax.plot([x0, x1], [self.rail_y, self.rail_y], color="0.55", linewidth=4, solid_capstyle="butt", zorder=1)
        self.column, = ax.plot([], [], color="0.7", linewidth=3, solid_capstyle="butt", zorder=1)
        self.cart1 = Rectangle((0, 0), 3.2 * u, 1.6 * u, facecolor="0.8", edgecolor=MACHINE_COLOR, zorder=5)
        self.cart2 = Rectangle((0, 0), 2.0 * u, 2.0 * u, facecolor="0.8", edgecolor=MACHINE_COLOR, zorder=5)
        self.link, = ax.plot([], [], color=MACHINE_COLOR, linewidth=4, solid_capstyle="round", zorder=6)
        self.joint = Circle((0, 0), 0.6 * u, facecolor="white", edgecolor="k", linewidth=1.2, zorder=7)
        self.com, = ax.plot([], [], marker="o", markersize=5, color="k", linestyle="none", zorder=7)
        for patch in (self.cart1, self.cart2, self.joint):
            ax.add_patch(patch)
        self.animated += [self.column, self.cart1, self.cart2, self.link, self.joint, self.com]
        self._build_point(ax)
        self.legend += [(_proxy(color=MACHINE_COLOR, linewidth=4), "link"),
                        (_proxy(marker="o", markerfacecolor="white", markeredgecolor="k", linestyle="none"),
                         "passive joint (x, y)"),
                        (_proxy(marker="o", markersize=5, color="k", linestyle="none"),
                         f"link's centre of mass, l = {plant.l:g} m")]
        self._force_arrows(ax, plant.input_names, 0.12 * size)

    def update(self, i: int) -> None:
        x, y, th = self.sig.state[i, :3]
        e = np.array([math.cos(th), math.sin(th)])
        joint = np.array([x, y])
        u, plant = self.unit, self.plant
        self.column.set_data([x, x], [self.rail_y, self.column_top])
        self.cart1.set_xy((x - 1.6 * u, self.rail_y - 0.8 * u))
        self.cart2.set_xy((x - 1.0 * u, y - 1.0 * u))
        tip = joint + 1.1 * max(plant.lam, plant.l) * e
        self.link.set_data([x, tip[0]], [y, tip[1]])
        self.joint.center = (x, y)
        com = joint + plant.l * e
        self.com.set_data([com[0]], [com[1]])
        self._update_point(i)
        # F1 drives joint 1's carriage along x, F2 joint 2's (and the joint) along y.
        base = np.array([x, self.rail_y])
        self._set_arrow("F1", base, base + [self.full * self._share("F1", i), 0.0])
        self._set_arrow("F2", joint, joint + [0.0, self.full * self._share("F2", i)])


class _HovercraftScene(_Scene):
    """The hovercraft: body, heading, thrusts (or the torque), the centre of mass and its path, P."""

    def __init__(self, plant: PlanarMachine, sig: MachineSignals, extent_rows: np.ndarray) -> None:
        super().__init__(plant, sig, extent_rows)
        # A uniform 2:1 rectangle with the plant's m and J: J = m (a^2 + b^2) / 12 with b = a / 2.
        self.a = math.sqrt(12.0 * plant.J / (1.25 * plant.m))
        self.separate_com = plant.lam > 0  # lam = 0: P is the centre of mass, drawn once

    def points(self) -> np.ndarray:
        s, rows = self.sig.state, self.extent_rows
        com = s[rows, :2]
        pts = np.concatenate([com, *self._point_extent()])
        size = float(np.ptp(pts[np.all(np.isfinite(pts), axis=1)], axis=0).max()) or 1.0
        self.shown = max(self.a, 0.06 * size)  # smaller, the body would be a dot: drawn larger, and the title says so
        r = 0.5 * math.hypot(self.shown, self.shown / 2) + 0.5 * self.shown  # the body, most of its arrows
        return np.concatenate([com - r, com + r, pts])

    def legend_size(self) -> int:
        return self._point_entries() + 1 + int(self.separate_com) + 2

    def build(self, ax: Any, size: float) -> None:
        from matplotlib.patches import FancyArrowPatch, Polygon

        plant = self.plant
        if self.shown > 1.01 * self.a:
            self.notes.append(f"body drawn x{self.shown / self.a:.2g} its size")
        a = self.shown
        self.outline = _rounded_rectangle(a, a / 2, 0.1 * a)
        self.body = Polygon(self.outline, closed=True, facecolor="0.85", edgecolor=MACHINE_COLOR, linewidth=1.3,
                            zorder=5)
        self.heading = FancyArrowPatch((0, 0), (1, 0), arrowstyle="-|>", mutation_scale=10, color="k",
                                       linewidth=1.2, zorder=7, shrinkA=0, shrinkB=0)
        for patch in (self.body, self.heading):
            ax.add_patch(patch)
        self.animated += [self.body, self.heading]
        self.legend.append((_proxy(color=MACHINE_COLOR, linewidth=1.3),
                            f"body ({plant.m:g} kg, {plant.J:g} kg m$^2$), heading"))
        if self.separate_com:
            self.com_trail, = ax.plot([], [], color="0.45", linewidth=0.9, zorder=6.4)
            self.com, = ax.plot([], [], marker="+", markersize=8, markeredgewidth=1.5, color="k", linestyle="none",
                                zorder=8)
            self.animated += [self.com_trail, self.com]
            self.legend.append((_proxy(color="0.45", marker="+", markeredgecolor="k"), "centre of mass (x, y), path"))
        self._build_point(ax)
        self._force_arrows(ax, plant.input_names, 0.8 * a)
        if "tau" in self.arrows:  # the torque: an arc about the centre of mass, with its head as the arrow
            self.arc, = ax.plot([], [], color=FORCE_COLORS[1], linewidth=2.0, zorder=8)
            self.animated.insert(self.animated.index(self.arrows["tau"]), self.arc)

    def update(self, i: int) -> None:
        x, y, th = self.sig.state[i, :3]
        c, s = math.cos(th), math.sin(th)
        e, n, com = np.array([c, s]), np.array([-s, c]), np.array([x, y])
        a = self.shown
        self.body.set_xy(self.outline @ np.array([[c, s], [-s, c]]) + com)
        self.heading.set_positions(tuple(com), tuple(com + 0.47 * a * e))  # to the bow; P lies on this axis
        if self.separate_com:
            st = self.sig.state
            self.com_trail.set_data(st[: i + 1, 0], st[: i + 1, 1])
            self.com.set_data([x], [y])
        self._update_point(i)
        # Thrusts drawn pushing on the body: a forward one at the stern, a backward one at the bow.
        f = self.full * self._share("F", i)
        edge = com - 0.5 * a * e if f >= 0 else com + 0.5 * a * e
        self._set_arrow("F", edge - f * e, edge)
        if "F_lat" in self.arrows:  # d behind the centre of mass, pushing on the side it acts from
            g = self.full * self._share("F_lat", i)
            station = com - self.plant.d * (a / self.a) * e
            side = station - 0.25 * a * n if g >= 0 else station + 0.25 * a * n
            self._set_arrow("F_lat", side - g * n, side)
        else:  # the torque: an arc about the centre of mass, counter-clockwise for tau > 0
            sweep = math.radians(TORQUE_SWEEP) * self._share("tau", i)
            ang = th + math.pi - sweep / 2 + np.linspace(0.0, sweep, 24)
            arc = com + 0.62 * a * np.column_stack([np.cos(ang), np.sin(ang)])  # around the body, clear of it
            visible = abs(sweep) > 0.02
            self.arc.set_visible(visible)
            self.arc.set_data(arc[:-1, 0], arc[:-1, 1])
            if visible:  # the arrow is the arc's head, along its last chord
                self._set_arrow("tau", arc[-3], arc[-1])
            else:
                self.arrows["tau"].set_visible(False)


def _proxy(**style: Any) -> Any:
    """A legend entry (a line that is not drawn)."""
    from matplotlib.lines import Line2D

    return Line2D([], [], **style)


def _rounded_rectangle(a: float, b: float, r: float, n: int = 6) -> np.ndarray:
    """``(m, 2)``: outline of an a x b rectangle with corners of radius r, centred at 0, long side along x."""
    pts = []
    for cx, cy, start in ((a / 2 - r, b / 2 - r, 0.0), (-a / 2 + r, b / 2 - r, 0.5 * np.pi),
                          (-a / 2 + r, -b / 2 + r, np.pi), (a / 2 - r, -b / 2 + r, 1.5 * np.pi)):
        ang = start + np.linspace(0.0, 0.5 * np.pi, n)
        pts.append(np.column_stack([cx + r * np.cos(ang), cy + r * np.sin(ang)]))
    return np.concatenate(pts)


def _fixed(path: np.ndarray) -> bool:
    """A reference that never moves (positioning without a plan): its target is drawn instead."""
    finite = path[np.all(np.isfinite(path), axis=1)]
    return len(finite) == 0 or bool(np.all(np.ptp(finite, axis=0) == 0.0))


_SCENES: dict[str, type[_Scene]] = {"ppr": _PPRScene, "hovercraft": _HovercraftScene}


class MachineMovie:
    """The frames of one animation of a machine run, drawn with Matplotlib (Agg) by blitting.

    The figure is laid out once (limits from the whole run, the same metres per inch on
    both axes); the axes, the reference path, the rail and the legend are drawn once, the
    moving parts on top of them for each frame.

    Parameters
    ----------
    result : Result
        A run of ``plant``.
    plant : PlanarMachine
        The machine, rebuilt from the run's scenario.
    fps : int
        Frames per second of playback.
    max_frames : int
        Largest number of frames (:func:`frame_rows`).

    Attributes
    ----------
    rows : ndarray of int
        The run's row shown by each frame.
    size : tuple of int
        Frame width and height, pixels.
    speed : float
        Simulated seconds per second of playback.
    """

    def __init__(self, result: Any, plant: PlanarMachine, fps: int = DEFAULT_FPS,
                 max_frames: int = DEFAULT_MAX_FRAMES) -> None:
        if plant.kind not in _SCENES:
            raise ScenarioError(f"plant {plant.kind!r}: no drawing of this machine (animations draw "
                                f"{', '.join(_SCENES)})")
        self.result, self.plant, self.fps = result, plant, fps
        self.sig = sig = machine_signals(result, plant)
        finite = np.flatnonzero(np.all(np.isfinite(sig.state[:, :3]), axis=1) & np.isfinite(sig.t))
        if len(finite) == 0:
            raise ScenarioError("the run has no row with a finite machine state; nothing to animate")
        self.rows = finite[frame_rows(sig.t[finite], fps, max_frames)]
        self.extent_rows = finite
        if result.status.value == "diverged" and len(finite) > 1:
            # The blow-up at the end would shrink the rest to a dot: the view holds the first 90 % of the run.
            t = sig.t[finite]
            self.extent_rows = finite[t <= t[0] + 0.9 * (t[-1] - t[0])]
        span = float(sig.t[self.rows[-1]] - sig.t[self.rows[0]])
        self.speed = span / (len(self.rows) / fps) if len(self.rows) > 1 and span > 0 else 1.0
        spacing = np.diff(sig.t[self.rows])
        # Enough decimals that consecutive frames never show the same time.
        self.decimals = max(1, math.ceil(-math.log10(spacing.min()))) if len(spacing) and spacing.min() > 0 else 2
        self.stop = stop_label(result)
        self.fig: Any = None
        self._layout()

    # -- layout -------------------------------------------------------------------------
    def _layout(self) -> None:
        # A Figure on its own Agg canvas: not in pyplot's figure list, nothing to close or leak.
        import matplotlib
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        from labc.report.figures import run_note

        self.scene = scene = _SCENES[self.plant.kind](self.plant, self.sig, self.extent_rows)
        pts = scene.points()
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        size = float(max(hi - lo)) or 1.0
        lo, hi = lo - 0.05 * size, hi + 0.05 * size
        span = hi - lo
        legend_rows = math.ceil(scene.legend_size() / LEGEND_COLUMNS)
        left, right, top, bottom = 0.75, 0.25, 0.6, 0.55 + 0.2 * legend_rows
        width = WIDTH - left - right
        height = float(np.clip(width * span[1] / span[0] + top + bottom, *HEIGHT_RANGE))
        height = round(height * DPI / 2) * 2 / DPI  # even pixel sizes, as H.264 needs
        box = height - top - bottom
        per_inch = max(span[0] / width, span[1] / box)  # the same metres per inch on both axes
        mid, half = (lo + hi) / 2, np.array([width, box]) * per_inch / 2
        with matplotlib.rc_context(_STYLE):
            fig = Figure(figsize=(WIDTH, height), dpi=DPI)
            FigureCanvasAgg(fig)
            ax = fig.add_axes((left / WIDTH, bottom / height, width / WIDTH, box / height))
            ax.set_xlim(mid[0] - half[0], mid[0] + half[0])
            ax.set_ylim(mid[1] - half[1], mid[1] + half[1])
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
            scene.build(ax, float(2 * half.max()))
            name = self.result.scenario.get("name", "run")
            note = "; ".join(p for p in (run_note(self.result), *scene.notes) if p)
            ax.set_title(f"{name}: {machine_title(self.plant)}" + (f"\n{note}" if note else ""))
            handles, labels = zip(*scene.legend)
            fig.legend(handles, labels, loc="lower center", ncol=LEGEND_COLUMNS, frameon=False, bbox_to_anchor=(0.5, 0.0),
                       handlelength=2.2, columnspacing=1.5, borderaxespad=0.3)
            style = {"boxstyle": "round,pad=0.25", "facecolor": "white", "edgecolor": "0.7", "alpha": 0.9}
            self.clock = ax.text(0.015, 0.975, "", transform=ax.transAxes, ha="left", va="top", bbox=style,
                                 zorder=20)
            self.status = ax.text(0.985, 0.975, "", transform=ax.transAxes, ha="right", va="top", color=REF_COLOR,
                                  fontweight="bold", bbox=style, zorder=20)
        # Blitting draws the moving parts over everything else, in this order: their zorder's.
        self.moving = sorted([*scene.animated, self.clock, self.status], key=lambda a: a.get_zorder())
        for artist in self.moving:
            artist.set_animated(True)
        self.fig, self.ax = fig, ax
        fig.canvas.draw()
        self.background = fig.canvas.copy_from_bbox(fig.bbox)
        self.size = fig.canvas.get_width_height()
        pace = "real time" if abs(self.speed - 1.0) < 0.05 else f"x{self.speed:.2g} real time"
        self.pace = f" ({pace})" if len(self.rows) > 1 else ""

    def pixel(self, xy: Sequence[float]) -> tuple[float, float]:
        """Where the point ``xy`` (metres) is in every frame: (column, row from the top), pixels."""
        if self.fig is None:
            self._layout()
        px, py = self.ax.transData.transform(np.asarray(xy, dtype=float))
        return float(px), float(self.size[1] - py)

    # -- frames ---------------------------------------------------------------------------
    def frame(self, k: int) -> Any:
        """Frame ``k`` (of ``len(rows)``) as an RGB Pillow image."""
        from PIL import Image

        if self.fig is None:
            self._layout()
        i = int(self.rows[k])
        canvas = self.fig.canvas
        canvas.restore_region(self.background)
        self.scene.update(i)
        self.clock.set_text(f"t = {self.sig.t[i]:.{self.decimals}f} s{self.pace}")
        last = k == len(self.rows) - 1 and self.stop is not None
        self.status.set_text(self.stop if last else "")
        self.status.set_visible(last)
        for artist in self.moving:
            if artist.get_visible():
                self.ax.draw_artist(artist)
        return Image.frombuffer("RGBA", self.size, bytes(canvas.buffer_rgba()), "raw", "RGBA", 0, 1).convert("RGB")

    def _palette(self) -> Any:
        """One palette for all frames, from frames across the run (the last one, with its status, included)."""
        from PIL import Image

        picks = sorted({round(k) for k in np.linspace(0, len(self.rows) - 1, min(6, len(self.rows)))})
        shots = [self.frame(k) for k in picks]
        w, h = self.size
        strip = Image.new("RGB", (w, h * len(shots)))
        for j, shot in enumerate(shots):
            strip.paste(shot, (0, j * h))
        return strip.quantize(colors=128, method=Image.Quantize.MEDIANCUT)

    def durations(self) -> list[int]:
        """Milliseconds each GIF frame shows: 1000 / fps, the last one :data:`HOLD_SECONDS`."""
        step = round(1000 / self.fps)
        return [step] * (len(self.rows) - 1) + [max(step, round(1000 * HOLD_SECONDS))]

    def write_gif(self, path: Path) -> None:
        """Write the GIF to ``path`` with Pillow (frames made as Pillow asks for them, in one palette)."""
        from PIL import Image

        try:
            palette = self._palette()
            frames = (self.frame(k).quantize(palette=palette, dither=Image.Dither.NONE)
                      for k in range(len(self.rows)))
            first = next(frames)
            first.save(path, format="GIF", save_all=True, append_images=frames, duration=self.durations(), loop=0)
        finally:
            self.close()

    def write_mp4(self, path: Path) -> None:
        """Write an H.264 MP4 to ``path`` with Matplotlib's ffmpeg writer, the last frame held."""
        from matplotlib import animation

        if self.fig is None:
            self._layout()
        writer = animation.FFMpegWriter(fps=self.fps, codec="h264", extra_args=["-pix_fmt", "yuv420p"])
        try:
            with writer.saving(self.fig, str(path), dpi=DPI):
                # The blitted canvas holds each frame: its pixels go down ffmpeg's pipe as they are, when the
                # writer takes raw RGBA there (else grab_frame draws the figure again, five times slower).
                sink = getattr(writer, "_proc", None)
                raw = sink is not None and writer.frame_format == "rgba" and tuple(writer.frame_size) == self.size
                for k in range(len(self.rows)):
                    self.frame(k)
                    hold = k == len(self.rows) - 1
                    for _ in range(max(1, round(HOLD_SECONDS * self.fps)) if hold else 1):
                        if raw:
                            sink.stdin.write(bytes(self.fig.canvas.buffer_rgba()))
                        else:
                            writer.grab_frame()
        finally:
            self.close()

    def close(self) -> None:
        """Release the figure (the next frame lays it out again)."""
        self.fig = self.ax = self.background = None
