"""Output folders: nothing written outside them, symlinks not followed, atomic files, one writer
at a time, one-line errors for unwritable places, and API arguments checked."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

import labc
from labc.cli import main
from labc.errors import LabcError, OutputError
from labc.report.output import LOCK_FILE, OutputFolder, safe_folder_name

SMALL = """
name = "{name}"
task = "positioning"
controller = "labc"
duration = 2.0
[initial]
xi = [0.6, 0.1, 0.2]
xi_dot = [-0.9, 0.0, 0.0]
[gains]
k10 = 1.0
k11 = 2.5
k20 = 4.0
k21 = 4.0
k30 = 9.0
k31 = 6.0
"""


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.mark.parametrize("name, folder", [("../../escape-dir", "escape-dir"), ("/tmp/absolute", "tmp-absolute"),
                                          ("", "run"), ("a/b\\c:d", "a-b-c-d"), ("..", "run")])
def test_the_scenario_name_never_becomes_a_path(tmp_path, name, folder, capsys):
    work = tmp_path / "work"
    work.mkdir()
    (work / "s.toml").write_text(SMALL.format(name=name.replace("\\", "\\\\")))
    cwd = os.getcwd()
    os.chdir(work)
    try:
        assert main(["run", "s.toml", "--no-figures"]) == 0
    finally:
        os.chdir(cwd)
    assert safe_folder_name(name) == folder
    assert _tree(work) == {"s.toml", "labc-out", f"labc-out/{folder}", f"labc-out/{folder}/timeseries.csv",
                           f"labc-out/{folder}/result.json", f"labc-out/{folder}/.labc-owner"}
    assert _tree(tmp_path) == {"work", *(f"work/{p}" for p in _tree(work))}


def test_a_symlinked_result_is_replaced_not_followed(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (out / "result.json").symlink_to(victim)
    assert main(["run", "paper-tracking", "--out", str(out), "--no-figures", "--rtol", "1e-8", "--force"]) == 0
    assert victim.read_text() == "precious"
    assert not (out / "result.json").is_symlink()
    assert json.loads((out / "result.json").read_text())["scenario"]["name"] == "paper-tracking"


def test_a_folder_in_the_way_of_a_file_is_one_line_and_exit_1(tmp_path, capsys):
    out = tmp_path / "o"
    (out / "timeseries.csv").mkdir(parents=True)
    (out / "timeseries.csv" / "notes.txt").write_text("mine")
    assert main(["run", "paper-tracking", "--out", str(out), "--no-figures", "--rtol", "1e-8", "--force"]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "timeseries.csv is a folder" in err and "Traceback" not in err


def test_an_unwritable_place_is_one_line_and_exit_1(tmp_path, capsys):
    (tmp_path / "file").write_text("not a folder")
    out = tmp_path / "file" / "o"  # a file is in the way of the folder (as root, permissions would not stop us)
    assert main(["run", "paper-tracking", "--out", str(out), "--no-figures", "--rtol", "1e-8"]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "cannot create the folder (a file is in the way of a folder)" in err


def test_a_write_that_fails_leaves_the_previous_file_intact(tmp_path):
    with OutputFolder(tmp_path / "o") as folder:
        folder.write_text("result.json", "{}\n")

    def broken(path: Path) -> None:
        path.write_text("half a fi")
        raise OSError(28, "No space left on device")

    with pytest.raises(OutputError, match=r"cannot write data.csv \(the disk is full\); the files already there are unchanged"):
        with OutputFolder(tmp_path / "o", force=True) as folder:
            folder.write_text("timeseries.csv", "t\n0\n")
            folder.write("data.csv", broken)
    assert not list((tmp_path / "o").glob(".tmp-*"))  # no temporary file left behind
    assert (tmp_path / "o" / "timeseries.csv").read_text() == "t\n0\n"


def test_names_that_leave_the_folder_are_refused(tmp_path):
    with OutputFolder(tmp_path / "o") as folder:
        for bad in ("../x.csv", "/etc/passwd", "a/../../x"):
            with pytest.raises(OutputError, match="not a file name inside the output folder"):
                folder.write_text(bad, "x")


def test_a_second_writer_is_refused_while_the_first_holds_the_lock(tmp_path, capsys):
    out = tmp_path / "o"
    long_run = SMALL.format(name="long").replace("duration = 2.0", "duration = 4000.0")
    (tmp_path / "long.toml").write_text(long_run)
    first = subprocess.Popen([sys.executable, "-m", "labc", "run", str(tmp_path / "long.toml"), "--out", str(out),
                              "--no-figures"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while not (out / LOCK_FILE).exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert (out / LOCK_FILE).exists()
        assert main(["run", "paper-tracking", "--out", str(out), "--no-figures", "--force"]) == 1
        assert "another labc command is writing into this folder" in capsys.readouterr().err
    finally:
        first.terminate()
        first.communicate(timeout=60)


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / LOCK_FILE).write_text("999999999\n")
    assert main(["run", "paper-tracking", "--out", str(out), "--no-figures", "--rtol", "1e-8"]) == 0
    assert not (out / LOCK_FILE).exists()


def test_api_arguments_are_checked_with_labc_errors():
    for call, kind in ((lambda: labc.simulate(None), ValueError), (lambda: labc.simulate("paper-tracking"), ValueError),
                       (lambda: labc.load_scenario({"name": "x"}), TypeError),
                       (lambda: labc.scenario_from_dict("x"), TypeError),
                       (lambda: labc.Gains(-1, 1, 1, 1, 1, 1), ValueError),
                       (lambda: labc.Gains("a", 1, 1, 1, 1, 1), TypeError),
                       (lambda: labc.Gains(float("nan"), 1, 1, 1, 1, 1), ValueError)):
        with pytest.raises(kind) as info:
            call()
        assert isinstance(info.value, LabcError) and "\n" not in str(info.value)
    from labc.references import ExpressionError, parse_expression

    with pytest.raises(ExpressionError) as info:
        parse_expression("__import__('os')")
    assert isinstance(info.value, LabcError)
