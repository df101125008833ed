"""Every status and exit code, each produced by a real scenario; messages that tell the truth."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import labc
from labc.cli import main
from labc.outcome import EXIT_CODES, Status

TRACKING_SIN_XI3 = """
name = "xi3-sin"
task = "tracking"
controller = "labc"
duration = 20.0
[initial]
xi = [40.0, 0.0, 0.0]
[gains]
k10 = 0.72
k11 = 0.72
k20 = 0.55
k21 = 0.55
k30 = 0.90
k31 = 0.90
[reference]
xi1 = "40 + 5e-5*t**2"
xi3 = "sin(t)"
[simulation]
rtol = 1e-10
atol = 1e-12
"""


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "labc", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300, env={**os.environ, "LABC_PROGRESS": "0"})


def test_exit_codes_are_one_per_status():
    assert EXIT_CODES == {Status.COMPLETED: 0, Status.FAILED: 1, Status.SINGULAR: 3, Status.DIVERGED: 4,
                          Status.LEFT_REGION: 5, Status.INTERRUPTED: 130}


def test_completed_run_exits_0(tmp_path, capsys):
    assert main(["run", "paper-tracking", "--out", str(tmp_path / "o"), "--no-figures", "--rtol", "1e-8"]) == 0
    payload = json.loads((tmp_path / "o" / "result.json").read_text())
    assert payload["summary"]["status"] == payload["diagnosis"]["status"] == "completed"
    assert payload["diagnosis"]["stop"] is None


def test_singular_run_exits_3_with_the_crossing(tmp_path, capsys):
    assert main(["run", "paper-positioning", "--out", str(tmp_path / "o"), "--no-figures"]) == 3
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "singular: singularity at t = 3.6211 s" in err
    back = labc.Result.read(tmp_path / "o")
    assert back.status == "singular" and back.stop.details["verdict"] == "singular"
    assert back.t[-1] < 3.6212  # partial data up to the stop, kept


def test_diverged_run_exits_4_and_names_what_ran_away(tmp_path, capsys):
    code = main(["run", "paper-positioning", "--sample-time", "0.1", "--derivatives", "exact", "--on-singularity",
                 "continue", "--out", str(tmp_path / "o"), "--no-figures"])
    assert code == 4
    err = capsys.readouterr().err
    assert "diverged: diverged at t = " in err and "passed the divergence bound" in err
    back = labc.Result.read(tmp_path / "o")
    assert back.status == "diverged" and back.stop.quantity in back.columns
    value = back.stop.value
    assert abs(value) > 1e8 and np.isclose(abs(back[back.stop.quantity][-1]), abs(value))


def test_failed_run_exits_1_with_advice_for_the_method(tmp_path, write_toml, capsys):
    path = write_toml(TRACKING_SIN_XI3.replace('xi3 = "sin(t)"', 'xi2 = "0.2*t"')
                      .replace("k10 = 0.72", "k10 = 1e6").replace("k11 = 0.72", "k11 = 2e3")
                      .replace("rtol = 1e-10", 'rtol = 1e-10\nmethod = "Radau"\nwall_time = 1.0'))
    started = time.monotonic()
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--no-figures"]) == 1
    assert time.monotonic() - started < 30
    err = capsys.readouterr().err
    assert "failed: gave up after 1 s of computing" in err and "(Radau" in err
    assert "method = 'Radau'" not in err  # the advice fits the method in use
    assert labc.Result.read(tmp_path / "o").status == "failed"


def test_interrupted_run_exits_130_and_keeps_a_valid_result(tmp_path, write_toml):
    path = write_toml(TRACKING_SIN_XI3.replace('xi3 = "sin(t)"', 'xi2 = "0.2*t"').replace("duration = 20.0",
                                                                                         "duration = 5000.0"))
    proc = subprocess.Popen([sys.executable, "-m", "labc", "run", str(path), "--out", "o", "--no-figures"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, "LABC_PROGRESS": "1"},
                            # as from a terminal: Ctrl-C at its default, whatever the test process inherited
                            # (a shell without job control starts a background job, `.ci/run &` say, with
                            # SIGINT ignored, and its children inherit that)
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # Interrupt once the integration runs: its progress bar (shown after a second of work) is on stderr. A
    # fixed sleep could land in the imports or a kernel's first compile, whatever the machine's load.
    os.set_blocking(proc.stderr.fileno(), False)
    seen, deadline = b"", time.monotonic() + 240
    while b"/5e+03 s" not in seen and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
        seen += proc.stderr.read() or b""
    assert b"/5e+03 s" in seen, seen[-500:]
    proc.send_signal(signal.SIGINT)
    os.set_blocking(proc.stderr.fileno(), True)
    out, rest = proc.communicate(timeout=120)
    out, err = out.decode(), (seen + rest).decode()
    assert proc.returncode == 130, (out, err)
    assert "interrupted" in err and "Traceback" not in err
    back = labc.Result.read(tmp_path / "o")
    assert back.status == "interrupted" and 0 < back.t[-1] < 5000.0
    assert back.stop.time == pytest.approx(back.t[-1])


def test_bad_input_exits_2_and_writes_nothing(tmp_path, write_toml, capsys):
    path = write_toml(TRACKING_SIN_XI3.replace('xi1 = "40 + 5e-5*t**2"', 'xi1 = "t"'))
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "reference.xi1: xi1_ref'' = 0 at t = 0 s, so xi2_ref = xi3_ref''/xi1_ref'' is undefined" in err
    assert not (tmp_path / "o").exists()


def test_a_threshold_that_trips_far_from_any_zero_of_d_is_not_a_crossing(tmp_path, write_toml, capsys):
    """xi2_ref = -1e4 sin t: abs(xi2_ez) passes max_xi2_ez while D = 1e-4 throughout; the run completes."""
    path = write_toml(TRACKING_SIN_XI3)
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert "passed max_xi2_ez = 1e+04" in out and "not a singularity; the run went on" in out
    assert "zeros of D: 0" in out
    res = labc.Result.read(tmp_path / "o")
    assert res.status == "completed" and res.t[-1] == 20.0
    assert np.max(np.abs(res["xi2_ez"])) > 1e4 and np.min(np.abs(res["D"])) == pytest.approx(1e-4)


def test_a_folder_holding_another_run_needs_force(tmp_path, write_toml, capsys):
    out = tmp_path / "o"
    assert main(["run", "paper-tracking", "--out", str(out), "--no-figures", "--rtol", "1e-8"]) == 0
    # the same scenario again replaces its own files
    assert main(["run", "paper-tracking", "--out", str(out), "--no-figures", "--rtol", "1e-8"]) == 0
    capsys.readouterr()
    assert main(["run", "paper-positioning", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "already holds the files of another run (scenario 'paper-tracking'" in err and "--force" in err
    assert json.loads((out / "result.json").read_text())["scenario"]["name"] == "paper-tracking"
    assert main(["run", "paper-positioning", "--out", str(out), "--force"]) == 3
    assert json.loads((out / "result.json").read_text())["scenario"]["name"] == "paper-positioning"
    # the figures of the earlier run are gone with it: only this run's set remains
    assert sorted(p.name for p in (out / "figures").iterdir()) == sorted(
        ["xi1.png", "xi2.png", "xi3.png", "u1.png", "u2.png", "diagnostics.png"])


def test_a_folder_holding_a_comparison_needs_force_for_a_run(tmp_path, capsys):
    """A comparison's folder is another command's output: a run does not mix its files into it unasked."""
    out = tmp_path / "c"
    assert main(["compare", "paper-positioning", "--controllers", "labc", "--no-figures", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["run", "paper-positioning", "--out", str(out), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert "already holds the files of another run (compare.json" in err and "--force" in err and err.count("\n") == 1
    assert (out / "compare.json").is_file() and not (out / "result.json").exists()


def test_run_figures_and_plot_of_a_singular_run(tmp_path):
    res = labc.simulate(labc.load_scenario("paper-positioning"))
    fig = res.plot("diagnostics")
    assert fig.axes and fig.axes[0].get_yscale() == "log"
    fig = res.plot("states")
    ax = fig.axes[1]  # xi2: the axis shows the run before the stop, not the blow-up
    lo, hi = ax.get_ylim()
    assert hi - lo < 1.0 < np.max(np.abs(res["xi2"]))
    assert any(line.get_linestyle() == ":" for line in ax.get_lines())  # the stop is marked
    with pytest.raises(ValueError, match="kind: 'nope'"):
        res.plot("nope")
