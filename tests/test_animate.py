"""Animations and the machine figure of planar-machine runs: real files, checked frame by frame."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import labc
from labc.cli import EXIT_BAD_INPUT, EXIT_OK, cli, main
from labc.report.animate import (
    DEFAULT_FPS,
    DEFAULT_MAX_FRAMES,
    GIF_FILE,
    HOLD_SECONDS,
    P_COLOR,
    MachineMovie,
    animate_run,
    frame_rows,
    read_machine_run,
)

Image = pytest.importorskip("PIL.Image")

GAINS = """
[gains]
k10 = 1.0
k11 = 2.0
k20 = 4.0
k21 = 4.0
k30 = 9.0
k31 = 6.0
"""
#: A PPR arm tracking a gentle wave for 4 s, continuous.
PPR_TRACKING = """
name = "ppr-wave"
task = "tracking"
controller = "labc"
duration = 4.0
[plant]
kind = "ppr"
m1 = 1.0
m2 = 1.0
m3 = 0.5
I3 = 0.01
l = 0.2
[initial]
xi = [0.0, 0.0, 0.05]
[reference]
xi1 = "0.02*t**2 + 0.1*t"
xi3 = "0.05*sin(0.5*t)"
[simulation]
output_step = 0.05
""" + GAINS
#: A hovercraft with a lateral thruster following a wave for 3 s, sampled.
HOVERCRAFT_TRACKING = """
name = "hover-wave"
task = "tracking"
controller = "labc"
duration = 3.0
[plant]
kind = "hovercraft"
m = 2.0
J = 0.1
d = 0.2
[initial]
xi = [0.0, 0.0, 0.1]
[reference]
xi1 = "0.05*t**2 + 0.2*t"
xi3 = "0.5*sin(0.3*t)"
[simulation]
sample_time = 0.05
""" + GAINS


def _run(tmp: Path, text: str, name: str, *extra: str) -> tuple[Path, int]:
    scenario = tmp / f"{name}.toml"
    scenario.write_text(text, encoding="utf-8")
    out = tmp / name
    return out, main(["run", str(scenario), "--out", str(out), *extra])


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """Run folders of a PPR arm (with figures) and of a hovercraft (without), made once for the module."""
    tmp = tmp_path_factory.mktemp("machines")
    ppr, code_ppr = _run(tmp, PPR_TRACKING, "ppr")
    hover, code_hover = _run(tmp, HOVERCRAFT_TRACKING, "hover", "--no-figures")
    assert (code_ppr, code_hover) == (EXIT_OK, EXIT_OK)
    return {"ppr": ppr, "hover": hover, "tmp": tmp}


def _frames(path: Path) -> list:
    with Image.open(path) as im:
        frames, durations = [], []
        for k in range(im.n_frames):
            im.seek(k)
            durations.append(im.info.get("duration"))
            frames.append(np.asarray(im.convert("RGB"), dtype=int))
        return frames, durations


def _rgb(name: str) -> np.ndarray:
    from matplotlib.colors import to_rgb

    return np.round(255 * np.array(to_rgb(name))).astype(int)


@pytest.mark.parametrize("kind", ["ppr", "hover"])
def test_the_gif_is_the_machine_moving(runs, kind):
    folder = runs[kind]
    result, plant = read_machine_run(folder)
    files = animate_run(folder, fps=10, max_frames=25, formats=("gif",))
    assert files == [folder / GIF_FILE]
    movie = MachineMovie(result, plant, fps=10, max_frames=25)
    expected = len(frame_rows(result.t, 10, 25))
    assert len(movie.rows) == expected == 25  # 3 s and 4 s at 10 fps would be 31 and 41: max_frames decides
    frames, durations = _frames(files[0])
    assert len(frames) == expected
    assert frames[0].shape == (movie.size[1], movie.size[0], 3)
    assert durations[0] == 100 and durations[-1] == round(1000 * HOLD_SECONDS)
    assert np.abs(frames[-1] - frames[0]).mean() > 0.5  # the machine moved (not only the clock)
    # P's marker, in P's colour, where the plant puts P at the last frame's row.
    p = plant.point(np.array([result[c][movie.rows[-1]] for c in plant.state_names]))
    col, row = (round(v) for v in movie.pixel(p))
    patch = frames[-1][row - 1: row + 2, col - 1: col + 2].reshape(-1, 3)
    assert np.all(np.abs(patch - _rgb(P_COLOR)) <= 24), patch
    assert not list(folder.glob(".tmp-*"))  # written atomically: nothing left behind


def test_frames_are_to_scale_and_fixed(runs):
    result, plant = read_machine_run(runs["ppr"])
    movie = MachineMovie(result, plant)
    (x0, y0), (x1, y1) = movie.pixel((0.0, 0.0)), movie.pixel((1.0, 1.0))
    assert x1 - x0 == pytest.approx(y0 - y1, rel=1e-3)  # the same pixels per metre both ways (rows grow down)
    assert movie.size[0] % 2 == 0 and movie.size[1] % 2 == 0
    path = result["xi1_ref"] + plant.lam, result["xi3_ref"]
    for i in (0, -1):  # P's reference path is inside the view at both ends
        col, row = movie.pixel((path[0][i], path[1][i]))
        assert 0 < col < movie.size[0] and 0 < row < movie.size[1]
    movie.close()


def test_frame_rows_decimate_in_time():
    t = np.linspace(0.0, 60.0, 601)
    rows = frame_rows(t, DEFAULT_FPS, DEFAULT_MAX_FRAMES)
    assert len(rows) == DEFAULT_MAX_FRAMES and rows[0] == 0 and rows[-1] == 600
    assert np.ptp(np.diff(t[rows])) < 0.11  # evenly spaced, to a row
    short = np.linspace(0.0, 4.0, 401)
    assert len(frame_rows(short, 10, 300)) == 41  # at most fps frames per simulated second: real time
    assert list(frame_rows(np.linspace(0.0, 4.0, 5), 25, 300)) == [0, 1, 2, 3, 4]
    gappy = np.array([0.0, 1.0, np.nan, 3.0, 4.0])
    assert 2 not in frame_rows(gappy, 25, 300)


def test_the_machine_figure_is_written_with_the_run(runs):
    figures = runs["ppr"] / "figures"
    machine = figures / "machine.png"
    assert machine.stat().st_size > 20_000
    with Image.open(machine) as im:
        assert im.size[0] > 1000  # 7 in at 300 dpi
    assert sorted(p.stem for p in figures.glob("*.png")) == [
        "diagnostics", "machine", "u1", "u2", "xi1", "xi2", "xi3"]


def test_a_chained_run_keeps_its_figures_and_has_nothing_to_animate(tmp_path, small_tracking_file, capsys):
    out = tmp_path / "chained"
    assert main(["run", str(small_tracking_file), "--out", str(out), "--animate"]) == EXIT_OK
    captured = capsys.readouterr()
    notes = [line for line in captured.err.splitlines() if "animate" in line]
    assert len(notes) == 1 and "plant 'chained' has no machine to draw" in notes[0]
    assert sorted(p.stem for p in (out / "figures").glob("*.png")) == ["diagnostics", "u1", "u2", "xi1", "xi2",
                                                                        "xi3"]
    assert not (out / GIF_FILE).exists()
    assert main(["animate", str(out)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [(f"labc: error: {out}: plant 'chained' has no machine to draw; animate a run of a [plant] kind = "
                    "'ppr' or 'hovercraft' scenario")]


def test_labc_animate_command(runs):
    runner = CliRunner()
    got = runner.invoke(cli, ["animate", str(runs["hover"]), "--fps", "20", "--max-frames", "12", "--no-mp4"])
    assert got.exit_code == 0, got.output
    assert f"wrote {runs['hover'] / GIF_FILE} (12 frames of" in got.output
    with Image.open(runs["hover"] / GIF_FILE) as im:
        assert im.n_frames == 12


def test_labc_run_animate_writes_into_the_run_folder(runs, capsys):
    scenario = runs["tmp"] / "again.toml"
    scenario.write_text(HOVERCRAFT_TRACKING, encoding="utf-8")
    out = runs["tmp"] / "again"
    assert main(["run", str(scenario), "--out", str(out), "--no-figures", "--animate"]) == EXIT_OK
    printed = capsys.readouterr().out
    assert f"wrote {out / GIF_FILE}, {out / 'animation.mp4'} (" in printed  # the test extra brings ffmpeg
    with Image.open(out / GIF_FILE) as im:
        assert im.n_frames == len(frame_rows(labc.Result.read(out).t, DEFAULT_FPS, DEFAULT_MAX_FRAMES))
    # The same run made again without --animate: its old animation goes with its old files.
    assert main(["run", str(scenario), "--out", str(out), "--no-figures"]) == EXIT_OK
    assert not (out / GIF_FILE).exists()


def test_mp4_asked_for_without_ffmpeg_is_refused(runs, capsys, monkeypatch):
    import matplotlib

    monkeypatch.setitem(matplotlib.rcParams, "animation.ffmpeg_path", str(runs["tmp"] / "no-ffmpeg-here"))
    assert main(["animate", str(runs["hover"]), "--mp4"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no ffmpeg" in err[0] and "--no-mp4" in err[0]


def test_mp4_where_ffmpeg_is_found(runs):
    """The test extra installs imageio-ffmpeg, whose ffmpeg labc falls back on: the MP4 is a real video."""
    import imageio_ffmpeg

    from labc.report.animate import mp4_available

    assert mp4_available()
    files = animate_run(runs["hover"], fps=10, max_frames=10, formats=("gif", "mp4"))
    assert files[1].name == "animation.mp4" and files[1].stat().st_size > 1000
    gif_frames = Image.open(files[0]).n_frames
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(files[1]))
    assert frames >= gif_frames > 1 and seconds > 0  # the MP4 holds the last frame longer: never fewer frames


@pytest.mark.parametrize("damage, needle", [
    ("no result.json", "result.json: no such file"),
    ("result.json not JSON", "result.json: cannot be read"),
    ("timeseries.csv cut", "timeseries.csv"),
    ("timeseries.csv garbage", "timeseries.csv"),
    ("not a folder", "no such folder"),
])
def test_a_damaged_run_folder_is_one_line(runs, tmp_path, capsys, damage, needle):
    import shutil

    folder = tmp_path / "damaged"
    shutil.copytree(runs["hover"], folder)
    csv = folder / "timeseries.csv"
    if damage == "no result.json":
        (folder / "result.json").unlink()
    elif damage == "result.json not JSON":
        (folder / "result.json").write_text('{"scenario": ', encoding="utf-8")
    elif damage == "timeseries.csv cut":
        csv.write_text(csv.read_text(encoding="utf-8").splitlines()[0][:20] + "\n", encoding="utf-8")
    elif damage == "timeseries.csv garbage":
        csv.write_text(csv.read_text(encoding="utf-8") + "1,2,abc\n", encoding="utf-8")
    else:
        folder = tmp_path / "absent"
    assert main(["animate", str(folder)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("labc: error: ") and needle in err[0], err
    if damage != "not a folder":
        assert "labc run" in err[0]  # the fix: make the run again


def test_a_run_of_another_plant_is_refused_before_its_rows_are_read(runs, tmp_path):
    import shutil

    folder = tmp_path / "edited"
    shutil.copytree(runs["hover"], folder)
    payload = json.loads((folder / "result.json").read_text(encoding="utf-8"))
    payload["scenario"]["plant"] = {"kind": "chained"}
    (folder / "result.json").write_text(json.dumps(payload), encoding="utf-8")
    (folder / "timeseries.csv").write_text("garbage\n", encoding="utf-8")
    with pytest.raises(labc.ScenarioError, match="plant 'chained' has no machine to draw"):
        animate_run(folder)


def test_labc_animate_help_does_not_load_matplotlib():
    probe = ("import sys; from labc.cli import main; main(['animate', '--help']); "
             "print(sorted(m for m in ('numpy', 'matplotlib', 'PIL') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_cli_defaults_are_the_module_defaults():
    params = {p.name: p for p in cli.commands["animate"].params}
    assert params["fps"].default == DEFAULT_FPS and params["max_frames"].default == DEFAULT_MAX_FRAMES
