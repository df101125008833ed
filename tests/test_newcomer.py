"""What a newcomer met: public analysis functions, poles without rounding noise, the sampled
engine's output step, reading a run back."""

from __future__ import annotations

import numpy as np
import pytest

import labc
import labc.analysis
from labc.cli import main


def test_labc_analysis_exports_its_public_functions():
    assert {"predict", "find_zeros", "error_solution", "search_crossing_free_gains", "run_study",
            "RunSummary"} <= set(labc.analysis.__all__)
    for name in labc.analysis.__all__:
        assert callable(getattr(labc.analysis, name)), name
    assert "predict" in dir(labc.analysis)
    with pytest.raises(AttributeError):
        labc.analysis.no_such_function  # noqa: B018


@pytest.mark.parametrize("k0, k1, poles", [(0.36, 1.2, "-0.6, -0.6"), (0.25, 1.0, "-0.5, -0.5"),
                                           (2.0, 3.0, "-2, -1")])
def test_repeated_and_real_poles_are_printed_without_rounding_noise(capsys, k0, k1, poles):
    assert main(["design", "--gains", f"{k0},{k1}"]) == 0
    out = capsys.readouterr().out
    assert f"poles = {poles}\n" in out and "j" not in out.split("\n")[0]
    p = labc.Gains(k0, k1, 1, 1, 1, 1).poles(1)
    assert np.isrealobj(p) and np.prod(p) == pytest.approx(k0) and -np.sum(p) == pytest.approx(k1)


def test_analyze_prints_repeated_poles_as_real(capsys, write_toml):
    path = write_toml("""
name = "rep"
task = "positioning"
duration = 10.0
[initial]
xi = [0.6, 0.1, 0.2]
xi_dot = [-0.9, 0.0, 0.0]
[gains]
k10 = 0.36
k11 = 1.2
k20 = 4.0
k21 = 4.0
k30 = 9.0
k31 = 6.0
""")
    assert main(["analyze", str(path)]) == 0
    out = capsys.readouterr().out
    e1 = next(line for line in out.splitlines() if line.strip().startswith("e1 (19)"))
    assert "-0.6, -0.6" in e1 and "j" not in e1
    assert "e2 (21)  -2, -2" in out


def test_the_sampled_engine_honours_output_step_or_refuses_it(tmp_path, capsys):
    res = labc.simulate(labc.load_scenario("paper-positioning-sampled"), output_step=0.5)
    np.testing.assert_allclose(np.diff(res.t), 0.5)
    full = labc.simulate(labc.load_scenario("paper-positioning-sampled"))
    assert res.summary["peak_abs_u2"] == full.summary["peak_abs_u2"]  # summarised on every sample
    np.testing.assert_array_equal(res["u2"], full["u2"][::5])
    assert main(["run", "paper-positioning-sampled", "--output-step", "0.25", "--out", str(tmp_path / "o")]) == 2
    assert "simulation.output_step: 0.25 is not a whole multiple of simulation.sample_time = 0.1" in \
        capsys.readouterr().err


@pytest.mark.parametrize("text, key, hint", [
    ("[gains]\nk1O = 1.0", "gains.k1O", "did you mean 'k10'?"),
    ('[simulation]\nmethod = "dop853"', "simulation.method", "did you mean 'DOP853'?"),
    ('task = "positionning"', "task", "did you mean 'positioning'?"),
])
def test_a_typo_gets_a_suggestion(write_toml, text, key, hint):
    body = ('name = "t"\ntask = "positioning"\nduration = 5.0\n[initial]\nxi = [1.0, 0.0, 0.0]\n'
            '[gains]\nk10 = 1.0\nk11 = 2.0\nk20 = 4.0\nk21 = 4.0\nk30 = 9.0\nk31 = 6.0\n')
    if text.startswith("[gains]"):
        body = body.replace("k10 = 1.0\n", "") + "k1O = 1.0\n"
    elif text.startswith("[simulation]"):
        body += text + "\n"
    else:
        body = body.replace('task = "positioning"', text)
    with pytest.raises(labc.ScenarioError) as info:
        labc.load_scenario(write_toml(body))
    assert f"{key}: " in str(info.value) and hint in str(info.value)
    with pytest.raises(labc.ScenarioError, match="did you mean 'paper-tracking'"):
        labc.load_scenario("paper-traking")


def test_short_commands_do_not_load_the_numerical_stack():
    """`labc --help`, `labc show`, `labc scenarios` import neither NumPy, SciPy, SymPy nor Matplotlib."""
    import subprocess
    import sys

    probe = ("import sys; from labc.cli import main; code = main({args!r}); "
             "print(sorted(m for m in ('numpy', 'scipy', 'sympy', 'matplotlib') if m in sys.modules))")
    for args in (["--help"], ["show", "paper-tracking"], ["scenarios"]):
        out = subprocess.run([sys.executable, "-c", probe.format(args=args)], capture_output=True, text=True,
                             timeout=60)
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip().splitlines()[-1] == "[]", (args, out.stdout[-200:])
