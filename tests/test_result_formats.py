"""Result.to_xarray, labc run --format csv|netcdf|mat and Result.read of each: round trips and clear errors."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import labc
from labc.cli import EXIT_BAD_INPUT, EXIT_SINGULAR, main
from labc.simulate.result import ResultFileError
from labc.simulate.result_formats import matlab_name, matlab_names

FILES = {"csv": "timeseries.csv", "netcdf": "timeseries.nc", "mat": "timeseries.mat"}
MATLAB = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,62}$")


@pytest.fixture(scope="module")
def singular_run():
    """A run that stops singular: a stop, a zero of D and NaN-free partial data to carry through every format."""
    return labc.simulate(labc.load_scenario("paper-positioning"), rtol=1e-9, atol=1e-11, engine="python")


def _same(back: labc.Result, res: labc.Result, payload: dict | None = None) -> None:
    """Bit-for-bit signals; status, stop, zeros, summary, metadata, notes as result.json (``payload``) has them."""
    payload = json.loads(res.json_text()) if payload is None else payload
    assert back.columns == res.columns
    for name in res.columns:
        np.testing.assert_array_equal(back[name], res[name], err_msg=name)
        assert back[name].dtype == np.float64
    assert back.status == res.status and back.stop == res.stop
    assert back.crossings == payload["diagnosis"]["d_crossings"] and back.crossings
    assert back.metadata == payload["metadata"] and back.scenario == payload["scenario"]
    assert back.summary == payload["summary"] and back.notes == payload["diagnosis"]["notes"]


@pytest.mark.parametrize("fmt", ["csv", "netcdf", "mat"])
def test_labc_run_format_round_trips_through_result_read(tmp_path, capsys, singular_run, fmt):
    out = tmp_path / fmt
    code = main(["run", "paper-positioning", "--out", str(out), "--no-figures", "--format", fmt,
                 "--rtol", "1e-9", "--atol", "1e-11", "--engine", "python"])
    assert code == EXIT_SINGULAR
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == sorted(["result.json", FILES[fmt]])
    assert f"wrote {out / FILES[fmt]}, {out / 'result.json'}" in capsys.readouterr().out
    payload = json.loads((out / "result.json").read_text())  # this run's (its creation time is its own)
    _same(labc.Result.read(out), singular_run, payload)
    if fmt != "csv":  # a binary file alone is a whole result
        _same(labc.Result.read(out / FILES[fmt]), singular_run, payload)
        _same(labc.Result.read(out / FILES[fmt], out / "result.json"), singular_run, payload)


def test_result_methods_write_what_the_command_writes(tmp_path, singular_run):
    _same(labc.Result.read(singular_run.to_netcdf(tmp_path / "a.nc")), singular_run)
    _same(labc.Result.read(singular_run.to_mat(tmp_path / "a.mat")), singular_run)


def test_to_xarray_dataset(singular_run):
    ds = singular_run.to_xarray()
    assert list(ds.dims) == ["time"] and ds["time"].attrs["units"] == "s"
    np.testing.assert_array_equal(ds["time"].values, singular_run.t)
    assert set(ds.data_vars) == set(singular_run.columns) - {"t"}
    np.testing.assert_array_equal(ds["u2"].values, singular_run["u2"])
    assert ds.attrs["status"] == "singular" and ds.attrs["message"] == singular_run.message
    assert json.loads(ds.attrs["scenario"])["name"] == "paper-positioning"
    assert json.loads(ds.attrs["stop"])["time"] == pytest.approx(singular_run.stop.time)
    assert json.loads(ds.attrs["metadata"])["labc_version"] == labc.__version__
    assert all(isinstance(v, (str, int, float)) for v in ds.attrs.values())  # NetCDF attributes: text and numbers


def test_machine_units_and_a_completed_run(tmp_path):
    sc = labc.scenario_from_dict({**labc.load_scenario("ppr-path").to_dict(), "duration": 0.5})
    res = labc.simulate(sc)
    ds = res.to_xarray()
    assert ds["x"].attrs["units"] == "m" and ds["theta"].attrs["units"] == "rad" and ds["F1"].attrs["units"] == "N"
    assert "units" not in ds["xi1"].attrs and json.loads(ds.attrs["stop"]) is None
    back = labc.Result.read(res.to_netcdf(tmp_path / "m.nc"))
    assert back.status == "completed" and back.stop is None
    np.testing.assert_array_equal(back["F2"], res["F2"])


def test_mat_file_has_the_documented_matlab_names(tmp_path, singular_run):
    from scipy.io import loadmat

    mat = loadmat(singular_run.to_mat(tmp_path / "timeseries.mat"), simplify_cells=True)
    names = [n for n in mat if not n.startswith("__")]
    assert all(MATLAB.match(n) for n in names)
    assert sorted(names) == sorted([*singular_run.columns, "labc_columns", "labc_names", "labc_result"])
    np.testing.assert_array_equal(mat["xi2_ez"], singular_run["xi2_ez"])
    assert list(mat["labc_columns"]) == list(singular_run.columns)
    assert json.loads(mat["labc_result"])["diagnosis"]["status"] == "singular"


def test_matlab_names_of_awkward_columns():
    awkward = ["t", "x-dot", "2nd", "_hidden", "end", "a" * 80, "a" * 80, "labc_result", "θ"]
    names = matlab_names(awkward)
    assert all(MATLAB.match(n) for n in names) and len(set(names)) == len(names)
    assert names[:5] == ["t", "x_dot", "x_2nd", "x__hidden", "end_"]
    assert names[7] != "labc_result" and matlab_name("θ") == "x__"


@pytest.mark.parametrize("name, content", [
    ("timeseries.nc", b"this is not NetCDF"),
    ("timeseries.mat", b"MATLAB 5.0 MAT-file garbage" + bytes(200)),
    ("timeseries.csv", b"t,xi1\n0,1\n"),
])
def test_corrupt_files_give_one_line_naming_the_file(tmp_path, singular_run, name, content):
    singular_run.to_json(tmp_path / "result.json")
    (tmp_path / name).write_bytes(content)
    with pytest.raises(ResultFileError) as info:
        labc.Result.read(tmp_path)
    text = str(info.value)
    assert "\n" not in text and str(tmp_path / name) in text
    if name != "timeseries.csv":
        assert "labc run --format" in text
        with pytest.raises(ResultFileError, match=re.escape(name)):
            labc.Result.read(tmp_path / name)


def test_foreign_files_are_refused_clearly(tmp_path):
    import xarray as xr
    from scipy.io import savemat

    xr.Dataset({"a": ("row", np.arange(3.0))}).to_netcdf(tmp_path / "other.nc", engine="h5netcdf")
    with pytest.raises(ResultFileError, match="not a labc run's time series"):
        labc.Result.read(tmp_path / "other.nc")
    savemat(tmp_path / "other.mat", {"a": np.arange(3.0)})
    with pytest.raises(ResultFileError, match="not a labc run's time series"):
        labc.Result.read(tmp_path / "other.mat")
    with pytest.raises(ResultFileError, match="holds none of"):
        labc.Result.read(tmp_path)
    with pytest.raises(ResultFileError, match="not a folder"):
        labc.Result.read(tmp_path / "timeseries.csv")


def test_format_option_mixes_data_and_figure_formats(tmp_path, small_tracking_file, capsys):
    out = tmp_path / "o"
    assert main(["run", str(small_tracking_file), "--out", str(out), "--format", "netcdf,mat,svg"]) == 0
    assert (out / "timeseries.nc").is_file() and (out / "timeseries.mat").is_file()
    assert not (out / "timeseries.csv").exists() and (out / "figures" / "u1.svg").is_file()
    assert not list((out / "figures").glob("*.png"))
    # the same folder in csv again: the binary files of the earlier run go
    assert main(["run", str(small_tracking_file), "--out", str(out), "--no-figures"]) == 0
    assert (out / "timeseries.csv").is_file() and not (out / "timeseries.nc").exists()
    assert not (out / "timeseries.mat").exists()
    capsys.readouterr()
    assert main(["run", str(small_tracking_file), "--out", str(out), "--format", "hdf5"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "csv, netcdf or mat" in err[0]
