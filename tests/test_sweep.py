"""labc sweep: the grid syntax, sweep.nc read back with xarray, every point equal to a single run,
local processes and a Dask cluster giving the same numbers, Ctrl-C, bad input, figures."""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import labc
from labc import limits
from labc.analysis import sweep as sw
from labc.cli import EXIT_BAD_INPUT, EXIT_INTERRUPTED, main
from labc.errors import ScenarioError
from labc.report.sweep_report import FIGURE_VARIABLES

from .conftest import SMALL_TRACKING

POSITIONING = """
name = "sweep-positioning"
task = "positioning"
duration = 25.0
[initial]
xi = [1.0, 0.2, 0.3]
xi_dot = [-0.9, 0.0, 0.0]
[gains]
k10 = 1.0
k11 = 2.5
k20 = 4.0
k21 = 4.0
k30 = 9.0
k31 = 6.0
[simulation]
rtol = 1e-10
atol = 1e-12
output_step = 0.05
"""
POSITIONING_GRID = ["k10=0.5,1,2", "xi1_dot_0=-1.2:0:3"]
SUMMARY_NAMES = [
    "final_abs_e1", "final_abs_e2", "final_abs_e3", "settling_time_e1", "settling_time_e2", "settling_time_e3",
    "settling_time", "converged", "peak_abs_u1", "peak_abs_u2", "peak_abs_xi2_ez", "min_abs_D", "d_crossings",
    "singular_crossings", "stop_time",
]  # fmt: skip


def _single(plan: sw.SweepPlan, flat: int):
    """The scenario of one grid point run on its own, as `labc run` would."""
    return labc.simulate(labc.scenario_from_dict(plan.point_data(plan.values_at(flat))))


def _nan_equal(a, b) -> bool:
    return np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True)


@pytest.fixture(scope="module")
def positioning_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scenario") / "pos.toml"
    path.write_text(POSITIONING, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def positioning_sweep(tmp_path_factory, positioning_file):
    """The command on two local processes, with time series and figures (read back by several tests)."""
    out = tmp_path_factory.mktemp("sweep") / "out"
    args = ["sweep", str(positioning_file), *[w for g in POSITIONING_GRID for w in ("--grid", g)], "--out", str(out),
            "--workers", "2", "--chunk-size", "2", "--save-timeseries", "7"]
    assert main(args) == 0
    plan = sw.plan_sweep(labc.load_scenario(positioning_file), POSITIONING_GRID)
    return out, plan


# -- the grid -----------------------------------------------------------------------------


def test_grid_syntax():
    axis = sw.parse_grid("k10=0.5:2:4")
    assert axis.name == "k10" and axis.parameter.key == "gains.k10" and axis.spacing == "linear"
    assert axis.values == (0.5, 1.0, 1.5, 2.0)
    log = sw.parse_grid("law.epsilon=log:1e-3:1e-1:3")
    assert log.spacing == "log" and np.allclose(log.values, [1e-3, 1e-2, 1e-1], rtol=1e-12)
    assert sw.parse_grid("xi1_0=0.3,-1,0.2").values == (-1.0, 0.2, 0.3)   # lists are sorted
    assert sw.parse_grid("k10=2:1:2").values == (1.0, 2.0)
    assert sw.parse_grid(" gains.k11 = 4 ").name == "k11"                  # the dotted key is the same parameter
    assert sw.parse_grid("initial.xi_dot[2]=1,2").name == "xi3_dot_0"
    assert sw.parse_grid("simulation.sample_time=0.1").name == "sample_time"
    assert sw.parse_grid("plan.horizon=10,20").parameter.path == ("plan", "horizon")


def test_a_grid_point_is_the_scenario_with_those_numbers():
    sc = labc.load_scenario("paper-positioning")
    plan = sw.plan_sweep(sc, ["k10=0.2,0.3", "xi3_dot_0=0.5", "sample_time=0.1", "law.epsilon=0.01"])
    data = plan.point_data(plan.values_at(1))
    assert data["gains"]["k10"] == 0.3 and data["initial"]["xi_dot"] == [0.0, 0.0, 0.5]
    assert data["simulation"]["sample_time"] == 0.1 and data["law"] == {"epsilon": 0.01}
    assert data["initial"]["xi"] == list(sc.xi0) and data["gains"]["k11"] == sc.gains.k11  # the rest unchanged
    assert plan.shape == (2, 1, 1, 1) and plan.size == 2


@pytest.mark.parametrize("grid, needle", [
    (["k10"], "expected NAME=START:STOP:NUM"),
    (["k10="], "no values"),
    (["=1,2"], "parameter name is missing"),
    (["k10=1:2"], "expected NAME=START:STOP:NUM"),
    (["k10=a:2:3"], "START 'a' is not a number"),
    (["k10=1:2:1"], "NUM '1' must be a whole number >= 2"),
    (["k10=1:2:2.5"], "NUM '2.5' must be a whole number"),
    (["k10=1,nan"], "nan is not finite"),
    (["k10=1,2,1"], "the value 1 appears twice"),
    (["k10=log:0:1:3"], "log spacing needs START and STOP > 0"),
    (["k10=log:1:2"], "expected NAME=log:START:STOP:NUM"),
    (["bogus=1,2"], "'bogus' is not a number a sweep can change"),
    (["k1O=1,2"], "did you mean 'k10'?"),
    (["simulation.method=1,2"], "simulation.method is a word, not a number"),
    (["k10=1,2", "gains.k10=3,4"], "k10 is already swept by --grid"),
    (["k10=1:2:1000", "k11=1:2:1000"], "1,000,000 points, more than the limit of 100,000"),
    (["k10=1:2:200000"], "more than the 100,000 points"),
])
def test_bad_grid_specs_exit_2_with_one_line(tmp_path, capsys, grid, needle):
    out = tmp_path / "out"
    code = main(["sweep", "paper-positioning", *[w for g in grid for w in ("--grid", g)], "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_BAD_INPUT
    assert len(err) == 1 and needle in err[0] and "--grid" in err[0], err
    assert not out.exists()


@pytest.mark.parametrize("args, needle", [
    ([], "--grid"),
    (["--grid", "k10=1,2", "--workers", "0"], "--workers"),
    (["--grid", "k10=1,2", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not both"),
    (["--grid", "k10=1,2", "--chunk-size", "0"], "--chunk-size"),
    (["--grid", "k10=1,2", "--save-timeseries", "0"], "--save-timeseries"),
    (["--grid", "k10=1,2", "--scheduler", "not an address"], "--scheduler"),
])
def test_bad_options_exit_2(tmp_path, capsys, args, needle):
    code = main(["sweep", "paper-positioning", *args, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_BAD_INPUT and len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "out").exists()


def test_an_invalid_point_is_refused_before_anything_runs(tmp_path, capsys, monkeypatch):
    runs = []
    monkeypatch.setattr(sw, "run_point", lambda *a: runs.append(a))  # no point may run
    out = tmp_path / "out"
    code = main(["sweep", "paper-positioning", "--grid", "k11=0.1,0.2", "--grid", "k10=-1:1:3", "--out", str(out),
                 "--workers", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_BAD_INPUT and len(err) == 1
    assert "at grid point k11 = 0.1, k10 = -1: gains.k10: -1.0 must be > 0" in err[0]
    assert runs == [] and not out.exists()
    # a combination that is invalid although each value is valid on its own
    code = main(["sweep", "paper-positioning", "--grid", "sample_time=5,50", "--grid", "duration=10,100",
                 "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_BAD_INPUT and len(err) == 1
    assert "at grid point sample_time = 50, duration = 10: simulation.sample_time: 50 s is longer than" in err[0]
    assert runs == [] and not out.exists()


def test_output_limits_are_checked_before_running(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(limits, "MAX_SWEEP_TIMESERIES_BYTES", 10_000)
    code = main(["sweep", "paper-positioning", "--grid", "k10=0.1,0.2", "--save-timeseries", "1", "--out",
                 str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_BAD_INPUT and len(err) == 1
    assert "--save-timeseries 1: timeseries.nc would hold about" in err[0] and "MAX_SWEEP_TIMESERIES_BYTES" in err[0]
    code = main(["sweep", "paper-positioning", "--grid", "output_step=0.0001,0.1", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_BAD_INPUT and "output_step = 0.0001" in err[0] and "simulation.max_rows" in err[0]


def test_a_folder_of_another_command_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "result.json").write_text("{}")
    code = main(["sweep", "paper-positioning", "--grid", "k10=0.1,0.2", "--out", str(out)])
    assert code == EXIT_BAD_INPUT and "--force" in capsys.readouterr().err
    assert (out / "result.json").read_text() == "{}"


# -- sweep.nc -----------------------------------------------------------------------------


def test_sweep_nc_has_the_documented_layout(positioning_sweep, positioning_file):
    out, _ = positioning_sweep
    with xr.open_dataset(out / "sweep.nc") as ds:
        assert tuple(ds.status.dims) == ("k10", "xi1_dot_0")
        assert ds.sizes == {"k10": 3, "xi1_dot_0": 3}
        assert list(ds.k10.values) == [0.5, 1.0, 2.0] and list(ds.xi1_dot_0.values) == [-1.2, -0.6, 0.0]
        assert ds.k10.attrs["scenario_key"] == "gains.k10" and ds.xi1_dot_0.attrs["scenario_key"] == "initial.xi_dot[0]"
        for name in [*SUMMARY_NAMES, "status", "status_code", "message"]:
            assert name in ds.data_vars and ds[name].dims == ("k10", "xi1_dot_0"), name
        assert ds.peak_abs_u2.dtype == np.float64 and ds.status_code.dtype == np.int16
        codes = dict(zip(ds.status_code.attrs["flag_meanings"].split(), ds.status_code.attrs["flag_values"]))
        assert codes == {"completed": 0, "failed": 1, "singular": 3, "diverged": 4, "left_region": 5, "interrupted": 130}
        for status, code in zip(ds.status.values.ravel(), ds.status_code.values.ravel()):
            assert codes[status] == code
        attrs = ds.attrs
        assert json.loads(attrs["scenario_json"]) == labc.load_scenario(positioning_file).to_dict()
        assert attrs["command"].startswith("labc sweep ") and "--grid k10=0.5,1,2" in attrs["command"]
        assert attrs["labc_version"] == labc.__version__ and attrs["git_revision"]
        assert attrs["points"] == 9 and attrs["points_run"] == 9 and attrs["interrupted"] == 0
        assert json.loads(attrs["executor"])["kind"] == "local"
        statuses = set(ds.status.values.ravel())
        assert {"completed", "singular"} <= statuses  # the grid has both kinds of points


def test_every_point_equals_a_single_run_positioning(positioning_sweep):
    out, plan = positioning_sweep
    with xr.open_dataset(out / "sweep.nc") as ds:
        for flat in range(plan.size):
            index = np.unravel_index(flat, plan.shape)
            single = _single(plan, flat)
            assert ds.status.values[index] == single.status.value
            assert ds.message.values[index] == single.message
            stop = single.stop.time if single.stop is not None else math.nan
            assert _nan_equal(ds.stop_time.values[index], stop)
            for key in SUMMARY_NAMES[:-1]:
                value = single.summary[key]
                assert _nan_equal(ds[key].values[index], math.nan if value is None else float(value)), key
            if single.status.value == "singular":
                assert ds.singular_crossings.values[index] == 1 and math.isnan(ds.settling_time.values[index])


def test_timeseries_nc_keeps_every_kth_row_and_the_last(positioning_sweep):
    out, plan = positioning_sweep
    with xr.open_dataset(out / "timeseries.nc") as ts:
        assert tuple(ts.xi1.dims) == ("k10", "xi1_dot_0", "row") and ts.attrs["every"] == 7
        assert tuple(ts.t.dims) == ("k10", "xi1_dot_0", "row")
        for flat in (0, plan.size - 1):
            index = np.unravel_index(flat, plan.shape)
            single = _single(plan, flat)
            n = len(single.t)
            idx = sorted(set(range(0, n, 7)) | {n - 1})
            rows = int(ts.rows.values[index])
            assert rows == len(idx)
            assert np.array_equal(ts.t.values[index][:rows], single.t[idx])
            assert np.array_equal(ts.u2.values[index][:rows], single["u2"][idx])
            assert np.all(np.isnan(ts.u2.values[index][rows:]))


def test_figures_are_written(positioning_sweep):
    out, _ = positioning_sweep
    names = sorted(p.stem for p in (out / "figures").glob("*.png"))
    assert names == sorted(FIGURE_VARIABLES)
    assert all((out / "figures" / f"{n}.png").stat().st_size > 20_000 for n in names)


def test_tracking_points_equal_single_runs(tmp_path):
    sc = labc.scenario_from_dict(tomllib.loads(SMALL_TRACKING), source="small.toml")
    plan = sw.plan_sweep(sc, ["xi1_dot_0=0,2", "k10=1,3"])
    sw.check_sweep(plan)
    result = sw.run_sweep(plan, sw.LocalExecutor(2), chunk_size=1)  # SymPy builds xi2_ref in each process
    assert sorted(result.counts().items()) == [("completed", 2), ("singular", 2)]
    for flat in range(plan.size):
        index = np.unravel_index(flat, plan.shape)
        single = _single(plan, flat)
        assert result.status[index] == single.status.value and result.message[index] == single.message
        for key in SUMMARY_NAMES[:-1]:
            value = single.summary[key]
            assert _nan_equal(result.values[key][index], math.nan if value is None else float(value)), key


def test_one_parameter_sweep_and_figures_from_the_file(tmp_path, positioning_file):
    """A line per quantity for one parameter; sweep_figures redraws from a file read back."""
    from labc.report.sweep_report import sweep_dataset, sweep_figures

    sc = labc.load_scenario(positioning_file)
    plan = sw.plan_sweep(sc, ["xi1_dot_0=-1.2,0"])
    result = sw.run_sweep(plan)
    ds = sweep_dataset(result, "test")
    files = sweep_figures(ds, tmp_path / "figures", formats=("png",))
    assert len(files) == len(FIGURE_VARIABLES) and all(f.stat().st_size > 15_000 for f in files)


# -- executors ----------------------------------------------------------------------------


def test_local_processes_equal_this_process_whatever_the_chunks(positioning_file):
    plan = sw.plan_sweep(labc.load_scenario(positioning_file), ["k10=0.5,2", "xi1_dot_0=-1.2,0"])
    here = sw.run_sweep(plan, sw.SequentialExecutor(), chunk_size=3)
    pool = sw.run_sweep(plan, sw.LocalExecutor(2), chunk_size=1)
    for key in sw.VARIABLES:
        assert _nan_equal(here.values[key], pool.values[key]), key
    assert (here.status == pool.status).all() and (here.message == pool.message).all()


def test_dask_cluster_equals_the_local_sweep(tmp_path, positioning_sweep, positioning_file, capsys, monkeypatch):
    from dask.distributed import LocalCluster

    out_local, _ = positioning_sweep
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        out = tmp_path / "dask"
        code = main(["sweep", str(positioning_file), *[w for g in POSITIONING_GRID for w in ("--grid", g)],
                     "--out", str(out), "--scheduler", cluster.scheduler_address, "--no-figures"])
        err = capsys.readouterr().err
        assert code == 0, err
        assert "on the Dask cluster tcp://127.0.0.1:" in err
        with xr.open_dataset(out / "sweep.nc") as dask_ds, xr.open_dataset(out_local / "sweep.nc") as local_ds:
            assert json.loads(dask_ds.attrs["executor"])["kind"] == "dask"
            for key in [*sw.VARIABLES, "status_code"]:
                assert _nan_equal(dask_ds[key].values, local_ds[key].values), key
            assert (dask_ds.status.values == local_ds.status.values).all()
            assert (dask_ds.message.values == local_ds.message.values).all()
        # workers with another labc are refused before anything runs
        parent = os.getpid()
        real = sw.environment

        def other_on_workers():
            env = real()
            return env if os.getpid() == parent else {**env, "labc": "0.0.1"}

        monkeypatch.setattr(sw, "environment", other_on_workers)
        code = main(["sweep", str(positioning_file), "--grid", "k10=1,2", "--out", str(tmp_path / "refused"),
                     "--scheduler", cluster.scheduler_address])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == EXIT_BAD_INPUT and len(err) == 1 and "runs labc 0.0.1, this is labc" in err[0]
        assert not (tmp_path / "refused").exists()


def test_limits_of_this_process_apply_in_the_workers(positioning_file):
    plan = sw.plan_sweep(labc.load_scenario(positioning_file), ["duration=10,20"])
    task = sw.make_tasks(plan, 2)[0]
    task["limits"] = {**task["limits"], "MAX_DURATION": 15.0}
    outcomes = dict(sw.run_chunk(task))
    assert outcomes[0]["status"] == "completed"
    assert outcomes[1]["status"] == "failed"
    assert "duration = 20: duration: 20 is above the limit of 15" in outcomes[1]["message"]
    assert limits.MAX_DURATION == 1e6  # restored


# -- Ctrl-C -------------------------------------------------------------------------------


def test_ctrl_c_writes_what_ran_and_exits_130(tmp_path, capsys, monkeypatch, positioning_file):
    real = sw.run_point
    calls = []

    def interrupted_at_the_third(task, values):
        calls.append(values)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(task, values)

    monkeypatch.setattr(sw, "run_point", interrupted_at_the_third)
    out = tmp_path / "out"
    code = main(["sweep", str(positioning_file), "--grid", "k10=0.5,1,2", "--grid", "xi1_dot_0=-1.2,0",
                 "--out", str(out), "--workers", "1", "--no-figures"])
    assert code == EXIT_INTERRUPTED
    assert "interrupted: 2 of 6 points ran" in capsys.readouterr().err
    with xr.open_dataset(out / "sweep.nc") as ds:
        status = ds.status.values.ravel()
        assert list(status[2:]) == ["interrupted"] * 4 and "interrupted" not in status[:2]
        peak = ds.peak_abs_u2.values.ravel()
        assert np.all(np.isnan(peak[2:])) and np.all(np.isfinite(peak[:2]))
        assert list(ds.status_code.values.ravel()[2:]) == [130] * 4
        assert ds.attrs["interrupted"] == 1 and ds.attrs["points_run"] == 2


def test_ctrl_c_ends_the_local_processes(positioning_file):
    plan = sw.plan_sweep(labc.load_scenario(positioning_file), ["k10=0.5,1,2", "xi1_dot_0=-1.2,-0.6,0"])
    seen = []

    def progress(n):
        seen.append(n)
        if len(seen) == 2:
            raise KeyboardInterrupt  # Ctrl-C in the parent while the pool works

    before = set(multiprocessing.active_children())
    result = sw.run_sweep(plan, sw.LocalExecutor(2), chunk_size=1, progress=progress)
    assert result.interrupted and 2 <= result.run_points < plan.size
    assert "interrupted" in set(result.status.ravel())
    assert [p for p in multiprocessing.active_children() if p not in before] == []  # the pool's processes ended


def test_check_refuses_with_scenario_error(positioning_file):
    plan = sw.plan_sweep(labc.load_scenario(positioning_file), ["plan.horizon=10,30"])
    with pytest.raises(ScenarioError, match=r"at grid point plan.horizon = 30: plan.horizon: 30.0 is beyond duration"):
        sw.check_sweep(plan)
