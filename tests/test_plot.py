"""result.plot(kind, ax): the figures of labc.report.figures from Python, their lines the run's signals."""

from __future__ import annotations

import inspect
import subprocess
import sys

import numpy as np
import pytest

import labc


@pytest.fixture(scope="module")
def run(request):
    sc = labc.scenario_from_dict({**labc.load_scenario("paper-tracking").to_dict(), "duration": 5.0})
    return labc.simulate(sc)


def _lines(ax) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    return {line.get_label(): (np.asarray(line.get_xdata()), np.asarray(line.get_ydata())) for line in ax.get_lines()}


def test_states_figure_lines_are_the_signals(run):
    fig = run.plot("states")
    assert len(fig.axes) == 3
    for i, ax in enumerate(fig.axes, start=1):
        lines = _lines(ax)
        x, y = lines[f"$\\xi_{i}$"]
        np.testing.assert_array_equal(x, run.t)
        np.testing.assert_array_equal(y, run[f"xi{i}"])
        np.testing.assert_array_equal(lines[f"$\\xi_{{{i},ref}}$"][1], run[f"xi{i}_ref"])
    np.testing.assert_array_equal(_lines(fig.axes[1])["$\\xi_{2,ez}$"][1], run["xi2_ez"])


@pytest.mark.parametrize("kind, expected", [
    ("errors", {"$e_1$": "e1", "$e_2$": "e2", "$e_3$": "e3"}),
    ("inputs", {"$u_1$": "u1", "$u_2$": "u2"}),
])
def test_errors_and_inputs(run, kind, expected):
    fig = run.plot(kind)
    got = {label: data for ax in fig.axes for label, data in _lines(ax).items()}
    assert set(got) == set(expected)
    for label, column in expected.items():
        np.testing.assert_array_equal(got[label][1], run[column])


def test_diagnostics_are_magnitudes_on_a_log_axis(run):
    fig = run.plot("diagnostics")
    (ax,) = fig.axes
    assert ax.get_yscale() == "log"
    lines = _lines(ax)
    np.testing.assert_array_equal(lines["$|D|$"][1], np.abs(run["D"]))
    np.testing.assert_array_equal(lines["$|N|$"][1], np.abs(run["N"]))
    np.testing.assert_array_equal(lines["$|\\xi_{2,ez}| = |N/D|$"][1], np.abs(run["xi2_ez"]))


def test_plot_into_the_users_axes(run):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2)
    assert run.plot("inputs", ax=axes) is fig
    np.testing.assert_array_equal(axes[1].get_lines()[0].get_ydata(), run["u2"])
    fig2, ax = plt.subplots()
    assert run.plot("diagnostics", ax=ax) is fig2
    with pytest.raises(ValueError, match="draws 3 panel"):
        run.plot("states", ax=ax)
    plt.close("all")


def test_an_unknown_kind_is_one_line_listing_the_kinds(run):
    with pytest.raises(ValueError) as info:
        run.plot("phase")
    assert str(info.value) == "kind: 'phase'; use one of states, errors, inputs, diagnostics"


def test_figures_module_is_public_and_documented():
    from labc.report import figures

    for name in figures.__all__:
        assert hasattr(figures, name), name
        obj = getattr(figures, name)
        if inspect.isfunction(obj) and name != "run_note":
            assert "Parameters\n    ----------" in (obj.__doc__ or ""), name
    assert figures.PLOT_KINDS == ("states", "errors", "inputs", "diagnostics")


def test_import_labc_does_not_import_matplotlib():
    code = ("import sys, labc\nlabc.Result\nlabc.load_scenario('paper-tracking')\n"
            "assert 'matplotlib' not in sys.modules\n")
    subprocess.run([sys.executable, "-c", code], check=True)
