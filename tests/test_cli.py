"""The labc command end to end: outputs, exit codes, one-line errors without tracebacks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from labc.cli import EXIT_BAD_INPUT, EXIT_SINGULAR, main

HEADER = "t,xi1,xi2,xi3,xi1_dot,xi2_dot,xi3_dot,xi1_ref,xi2_ref,xi3_ref,xi2_ez,D,N,u1,u2,e1,e2,e3"


def _labc(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run the installed console script as a user would (a separate process)."""
    exe = Path(sys.executable).with_name("labc")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "labc.cli"]
    return subprocess.run([*cmd, *args], cwd=cwd, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "MPLBACKEND": "Agg"})


def test_run_end_to_end(tmp_path, small_tracking_file):
    proc = _labc("run", str(small_tracking_file), "--out", "out", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "out"
    assert (out / "timeseries.csv").read_text().splitlines()[0] == HEADER
    payload = json.loads((out / "result.json").read_text())
    assert payload["diagnosis"]["status"] == "completed"
    assert payload["scenario"]["name"] == "small-tracking"
    for name in ("xi1", "xi2", "xi3", "u1", "u2"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 10_000
    assert "small-tracking: completed" in proc.stdout


def test_singular_run_exits_distinctly_and_keeps_partial_output(tmp_path, capsys):
    code = main(["run", "paper-positioning", "--out", str(tmp_path / "p"), "--no-figures"])
    assert code == EXIT_SINGULAR
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "singularity at t = 3.6211 s" in err[0] and "Remark 2" in err[0]
    rows = (tmp_path / "p" / "timeseries.csv").read_text().splitlines()
    assert rows[0] == HEADER and len(rows) > 100
    assert json.loads((tmp_path / "p" / "result.json").read_text())["diagnosis"]["status"] == "singular"


@pytest.mark.parametrize("args, needle", [
    (["run", "absent.toml"], "absent.toml: no such file"),
    (["run", "paper-tracking", "--rtol", "-1"], "simulation.rtol"),
    (["run", "paper-tracking", "--rtol", "abc"], "abc"),
    (["run", "paper-tracking", "--method", "Euler"], "simulation.method"),
    (["run", "paper-tracking", "--derivatives", "backward"], "simulation.derivatives"),
    (["run", "paper-tracking", "--bogus"], "--bogus"),
    (["run", "paper-tracking", "--format", "gif"], "--format"),
    (["show", "nothing-like-this"], "nothing-like-this"),
    (["frobnicate"], "frobnicate"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, args, needle):
    code = main(args)
    captured = capsys.readouterr()
    assert code == EXIT_BAD_INPUT
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert needle in lines[0] and "Traceback" not in captured.err


def test_bad_scenario_file_in_a_separate_process(tmp_path, write_toml):
    path = write_toml('controller = "tracking"\nduration = 1.0\n[initial]\nxi = [0,0,0]\n[gains]\nk10 = "one"\n')
    proc = _labc("run", str(path), cwd=tmp_path)
    assert proc.returncode == EXIT_BAD_INPUT
    assert proc.stderr.strip() == (
        "labc: error: scenario.toml: gains.k10: expected a number, got str 'one'; write a number such as 1.0")
    assert not (tmp_path / "labc-out").exists()


def test_help_on_every_command_mentions_every_option(capsys):
    for command, options in {
        "run": ["--out", "--method", "--rtol", "--atol", "--output-step", "--sample-time", "--derivatives",
                "--on-singularity", "--no-figures", "--format"],
        "reproduce": ["--out", "--format"],
        "scenarios": [],
        "show": [],
    }.items():
        assert main([command, "--help"]) == 0
        text = capsys.readouterr().out
        for opt in options:
            assert opt in text, (command, opt)


def test_show_prints_a_loadable_scenario(tmp_path, capsys):
    assert main(["show", "paper-tracking"]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "copy.toml"
    path.write_text(text)
    import labc

    assert labc.load_scenario(path).gains.k10 == 0.72
