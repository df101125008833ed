"""The compiled engine runs the planar machines (the PPR arm, the hovercraft with a torque or a lateral force) as
the python engine does: every compiled law through the machine's map, a model of other parameters, limits on the
forces, and the left_region stop located on the step's dense output. Both engines give the same statuses, stop
times (to 1e-8), messages, zeros and notes, and the same states and forces to 1e-8 of their scale (or the run's
own accuracy, RunAccuracy). The shipped machine scenarios are among tests/test_compiled.py's continuous ones."""

from __future__ import annotations

import numpy as np
import pytest

import labc
from labc.compiled.programs import NotCompilable
from labc.plants import Hovercraft, PPRManipulator
from tests.test_compiled import STATES, RunAccuracy, _within

PPR = {"kind": "ppr", "m1": 1.2, "m2": 0.8, "m3": 0.5, "I3": 0.012, "l": 0.22}
GAINS = {"k10": 1.0, "k11": 2.0, "k20": 1.0, "k21": 2.0, "k30": 1.0, "k31": 2.0}
TIGHT = {"rtol": 1e-10, "atol": 1e-12}
LATERAL = {"kind": "hovercraft", "m": 3.0, "J": 0.2, "d": 0.4}
MACHINE_STATES = ("x", "y", "theta", "x_dot", "y_dot", "theta_dot")
FLATNESS_STATES = ("u1_flat", "u1_flat_dot")

#: The PPR arm positioned from the paper's initial state: the pole of xi2_ez drives theta to its limit.
PAPER_PPR = {"name": "ppr-paper", "task": "positioning", "controller": "labc", "duration": 20.0, "plant": PPR,
             "initial": {"xi": [1.0, 0.0, 1e-3]},
             "gains": {"k10": 0.15, "k11": 0.15, "k20": 0.45, "k21": 0.45, "k30": 0.95, "k31": 0.95},
             "simulation": TIGHT}


def _variant(base, **changes) -> labc.Scenario:
    data = labc.load_scenario(base).to_dict() if isinstance(base, str) else dict(base)
    return labc.scenario_from_dict({**data, **changes})


def _lateral_tracking(**changes) -> labc.Scenario:
    lam = Hovercraft(**{k: v for k, v in LATERAL.items() if k != "kind"}).lam
    data = {"name": "hovercraft-track", "task": "tracking", "controller": "labc", "duration": 12.0, "plant": LATERAL,
            "initial": {"q": [-0.05, 0.02, 0.0], "q_dot": [0.0, 0.01, 0.0]}, "gains": GAINS,
            "reference": {"p_x": f"{lam!r} + 0.02*t**2", "p_y": "0.1*sin(0.5*t)"}, "simulation": TIGHT}
    return labc.scenario_from_dict({**data, **changes})


def _ppr_path_model():
    sc = labc.load_scenario("ppr-path")
    return _variant("ppr-path", plant={**sc.plant, "model_error": {"m3": 0.05, "l": -0.05, "I3": 0.1}})


CASES = {
    # the laws on the machines
    "ppr-path-flatness": (lambda: _variant("ppr-path", controller="flatness"), "completed"),
    "ppr-park-flatness": (lambda: _variant("ppr-park", controller="flatness"), None),
    "ppr-paper-sigma": (lambda: labc.scenario_from_dict({**PAPER_PPR, "controller": "sigma"}), "completed"),
    "hovercraft-park-sigma": (lambda: _variant("hovercraft-park", controller="sigma"), "completed"),
    "hovercraft-lateral-park-sigma": (lambda: _variant("hovercraft-park", controller="sigma",
                                                       plant={**LATERAL, "m": 5.0, "J": 0.4, "d": 0.3}), "completed"),
    # the sigma law's zeros of xi1 are scanned on the dense output through the model's map (lam > 0)
    "hovercraft-lateral-sigma-singular": (lambda: _variant(
        "paper-positioning", controller="sigma", plant=LATERAL, duration=5.0,
        initial={"xi": [1.0, 0.0, 0.01], "xi_dot": [-3.0, 0.0, 0.0]}), "singular"),
    "ppr-sigma-removable": (lambda: _variant(
        "paper-positioning", controller="sigma", plant=PPR, duration=5.0,
        initial={"xi": [1.0, 0.0, 0.0], "xi_dot": [-3.0, 0.0, 0.0]}), "completed"),
    "hovercraft-lateral-cascade": (lambda: _lateral_tracking(
        controller="cascade", reference={"xi1": "0.02*t**2 + 0.1*t", "xi2": "0.1*sin(0.5*t)"}), "completed"),
    # the hovercraft with a lateral force (d > 0)
    "hovercraft-lateral-park": (lambda: _variant("hovercraft-park", plant={**LATERAL, "m": 5.0, "J": 0.4, "d": 0.3}),
                                "completed"),
    "hovercraft-lateral-track": (_lateral_tracking, "completed"),
    # robustness keys: a model of other parameters, limits on the forces
    "ppr-path-model-error": (_ppr_path_model, "completed"),
    "ppr-park-force-limits": (lambda: _variant("ppr-park", limits={"F1": 2.0, "F2": 0.4}), "completed"),
    # Clipped forces make the right-hand side kinked where they saturate: the steps over a kink are sized by its
    # error, so the formula references' rounding (sin, lambdify against the programs) moves the engines apart by
    # about the run's own error there (2.7e-8 of F1 at rtol 1e-10, twice its error against rtol 1e-12); at rtol
    # 1e-12 they agree to 1e-10.
    "ppr-path-force-limits": (lambda: _variant("ppr-path", limits={"F1": 1.5, "F2": 5.0},
                                               simulation={"rtol": 1e-12, "atol": 1e-14}), "completed"),
    "hovercraft-park-model-error-limits": (lambda: _variant(
        "hovercraft-park", limits={"F": 0.3, "tau": 0.05},
        plant={"kind": "hovercraft", "m": 5.0, "J": 0.4, "model_error": {"m": 0.2, "J": -0.1}}), "completed"),
    # the stops
    "ppr-left-region": (lambda: labc.scenario_from_dict(PAPER_PPR), "left_region"),
    "hovercraft-lateral-left-region": (lambda: labc.scenario_from_dict({**PAPER_PPR, "plant": LATERAL}),
                                       "left_region"),
    # with a model of other masses the pole is not met in the model's coordinates: a force runs away first
    "ppr-model-error-force-diverges": (lambda: labc.scenario_from_dict(
        {**PAPER_PPR, "plant": {**PPR, "model_error": {"m1": 0.3, "m2": -0.2}}}), "diverged"),
    "ppr-paper-flatness": (lambda: labc.scenario_from_dict({**PAPER_PPR, "controller": "flatness"}), "singular"),
    "ppr-paper-bound": (lambda: labc.scenario_from_dict({**PAPER_PPR, "simulation": {
        **TIGHT, "divergence_bound": 300.0}}), "singular"),  # a force running away next to the predicted zero
    "ppr-model-error-force-diverges-flatness": (lambda: labc.scenario_from_dict(
        {**PAPER_PPR, "controller": "flatness", "plant": {**PPR, "model_error": {"m1": 0.3, "m2": -0.2}}}),
        "diverged"),
    "ppr-path-ratio-note": (lambda: _variant("ppr-path", simulation={**TIGHT, "max_xi2_ez": 0.5}), "completed"),
}


def _states(result) -> tuple[str, ...]:
    return (*MACHINE_STATES, *STATES, *(n for n in FLATNESS_STATES if n in result.columns))


def _assert_same_machine_run(sc: labc.Scenario):
    """Both engines on one scenario: what a reader of the two results could tell apart, compared."""
    python, auto = labc.simulate(sc, engine="python"), labc.simulate(sc)
    assert python.metadata["simulator"]["engine"] == "python"
    assert auto.metadata["simulator"]["engine"] == "compiled", auto.notes
    assert auto.metadata["simulator"]["engine_fallback"] is None
    assert python.status == auto.status
    assert python.columns == auto.columns
    assert len(python.t) == len(auto.t)
    # the output grid is shared; a stop's own last row is at the stop's time (a step end, or the located border)
    np.testing.assert_array_equal(python.t[:-1], auto.t[:-1])
    assert auto.t[-1] == pytest.approx(python.t[-1], abs=1e-8)
    accuracy = RunAccuracy(sc, python)
    plant = sc.build_plant()
    for name in (*_states(python), *plant.input_names, "u1", "u2"):
        a, b = python[name], auto[name]
        np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b), err_msg=name)
        ok = np.isfinite(a)
        scale = max(float(np.max(np.abs(a[ok]), initial=0.0)), 1e-300)
        assert _within(float(np.max(np.abs(a[ok] - b[ok]), initial=0.0)), name, scale, accuracy), name
    assert [c["verdict"] for c in python.crossings] == [c["verdict"] for c in auto.crossings]
    assert [c["kind"] for c in python.crossings] == [c["kind"] for c in auto.crossings]
    np.testing.assert_allclose([c["time"] for c in python.crossings], [c["time"] for c in auto.crossings], rtol=0,
                               atol=1e-8)
    assert python.notes == auto.notes
    if python.stop is not None:
        assert auto.stop.time == pytest.approx(python.stop.time, abs=1e-8)
        assert auto.stop.detected_at == pytest.approx(python.stop.detected_at, abs=1e-8)
        assert auto.stop.quantity == python.stop.quantity
        assert auto.stop.message == python.stop.message
        assert auto.stop.details.keys() == python.stop.details.keys()
    return python, auto


@pytest.mark.parametrize("name", list(CASES))
def test_both_engines_agree_on_a_machine(name):
    build, status = CASES[name]
    python, auto = _assert_same_machine_run(build())
    if status is not None:
        assert python.status == status
    if name.startswith(("hovercraft-lateral-sigma", "ppr-sigma")):
        assert [c["verdict"] for c in auto.crossings] == (["singular"] if status == "singular" else ["removable"])


def test_left_region_is_located_on_the_dense_output_and_names_the_zero_behind_it():
    python, auto = _assert_same_machine_run(labc.scenario_from_dict(PAPER_PPR))
    assert auto.status == "left_region" and auto.stop.quantity == "theta"
    assert abs(auto.stop.value) == pytest.approx(1.5, abs=1e-9)  # at the border, not at the step end after it
    assert auto.stop.time < auto.stop.detected_at
    assert auto.t[-1] == auto.stop.time and np.all(np.abs(auto["theta"]) <= 1.5)
    assert "D has a predicted zero at t = " in auto.stop.message
    assert auto.stop.details["next_zero"] == python.stop.details["next_zero"]


def test_the_flatness_law_on_a_machine_integrates_its_own_states_after_the_machines():
    from labc.simulate import closed_loop

    sc = _variant("ppr-path", controller="flatness")
    loop = closed_loop(sc)
    assert loop.state_names == (*MACHINE_STATES, *FLATNESS_STATES)
    python, auto = _assert_same_machine_run(sc)
    assert python.status == "completed"


def test_the_forces_are_those_of_the_model_and_the_limits():
    """The model's map makes the forces (the true machine only integrates them) and the limits clip them: a
    compiled run that ignored either would differ from the python run by far more than rounding."""
    limited = labc.simulate(_variant("ppr-path", limits={"F1": 1.5, "F2": 5.0}))
    assert limited.metadata["simulator"]["engine"] == "compiled"
    assert np.max(np.abs(limited["F1"])) <= 1.5 and np.max(np.abs(limited["F2"])) == 5.0  # both saturate
    exact = labc.simulate(labc.load_scenario("ppr-path"))
    model = labc.simulate(_ppr_path_model())
    assert model.metadata["simulator"]["engine"] == "compiled"
    assert np.max(np.abs(model["F1"] - exact["F1"])) > 1e-3


def test_shipped_machine_scenarios_with_polynomial_references_agree_bit_for_bit():
    """Plans compile to the python engine's floats, and the machine's maps and dynamics are the same scalar-core
    functions (tan theta as sin/cos, planar_core): nothing is left to round differently."""
    for name in ("ppr-park", "hovercraft-park"):
        sc = labc.load_scenario(name)
        python, auto = labc.simulate(sc, engine="python"), labc.simulate(sc)
        for col in python.columns:
            np.testing.assert_array_equal(python[col], auto[col], err_msg=f"{name}: {col}")


def test_labc_run_of_a_machine_is_compiled_unless_told_python(tmp_path):
    import json

    from labc.cli import main

    for engine, expected in ((None, "compiled"), ("python", "python")):
        out = tmp_path / str(engine)
        args = ["run", "ppr-path", "--no-figures", "--out", str(out)]
        assert main(args + ([] if engine is None else ["--engine", engine])) == 0
        sim = json.loads((out / "result.json").read_text())["metadata"]["simulator"]
        assert sim["engine"] == expected and sim["engine_fallback"] is None


def test_what_is_not_compiled_on_a_machine_says_why():
    from labc.compiled.engine import check_compilable
    from labc.simulate import closed_loop

    check_compilable(closed_loop(labc.load_scenario("ppr-path")))
    with pytest.raises(NotCompilable, match="compiled batch engine runs the chained form, not plant 'ppr'"):
        check_compilable(closed_loop(labc.load_scenario("ppr-path")), batch=True)
    # the cascade law on a path of P: xi2_ref is derived, not given
    res = labc.simulate(_variant("ppr-path", controller="cascade", duration=2.0))
    assert res.metadata["simulator"]["engine"] == "python"
    assert "references that give xi2" in res.metadata["simulator"]["engine_fallback"]
    # a law wrapped in limits on (u1, u2)
    res = labc.simulate(_variant("ppr-path", controller="flatness", duration=2.0, limits={"u2": 1.0}))
    assert res.metadata["simulator"]["engine"] == "python"
    assert "controller 'flatness' wrapped in InputLimits has no compiled kernel" in \
        res.metadata["simulator"]["engine_fallback"]

    class StifferArm(PPRManipulator):  # a subclass may change the dynamics: not the compiled PPR arm
        pass

    sc = _variant("ppr-path", duration=1.0)
    own = labc.simulate(sc, plant=StifferArm(**{k: v for k, v in sc.plant.items() if k != "kind"}))
    assert own.metadata["simulator"]["engine"] == "python"
    assert "plant 'ppr' of class StifferArm (a subclass) has no compiled kernel" in \
        own.metadata["simulator"]["engine_fallback"]
