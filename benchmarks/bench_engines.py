"""Benchmark: the engines side by side, in one process, on the paper's 100-s tracking run.

Run:  python benchmarks/bench_engines.py [--repeats 7] [--plot docs/images/performance-tolerance.png]
      python benchmarks/bench_engines.py --quick          # under a minute once Numba's cache is warm
      python benchmarks/bench_engines.py --machines       # the machines only, with their first compile
      python benchmarks/bench_engines.py --sampled        # the sampled (digital) runs only

Prints medians of CPU time (after one warm-up run each; the engines take turns within every
repeat, so that the load of other processes falls on all of them alike) and their ratios for:

* labc's python engine (``labc.simulate``) and compiled engine (``engine="compiled"``), and
  the compiled engine's integration alone (zeros, output signals and metadata left out);
* ``scipy.integrate.solve_ivp`` (DOP853) on the same closed loop written with plain floats;
* python-control's ``input_output_response`` (RK45 and DOP853) on the same loop, when
  python-control is installed (``pip install control``, or the ``bench`` extra);

at rtol 1e-4, 1e-6, 1e-8 and 1e-10 (atol = rtol / 100), with the accuracy of each: the
largest state error on the output grid against a reference run at rtol 1e-13 (the compiled
engine, cross-checked against ``solve_ivp`` at the same tolerance); the work-precision plot
(``--plot PATH``); the cost of one evaluation of the LABC law (compiled, and NumPy per
element on a batch); the NumPy RK4 batch engine on 1000 initial states of
``study-positioning`` per variant, and ``run_study``; the compile time of a fresh process
(cold and warm cache); the shipped machine scenarios ppr-path and hovercraft-park on the
python and compiled engines, and their first compile (``--machines``: only these); the
sampled runs (``paper-positioning-sampled``, its noisy variant and ppr-park sampled) on the
python and compiled sampled engines (``--sampled``: only these); and the peak memory of this process. ``--json PATH`` writes every figure as JSON.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import typing
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import labc
from labc.controllers.labc_core import labc_core, second_input_core

RTOL, ATOL = 1e-8, 1e-10  # the tolerance of the side-by-side table
TOLERANCES = (1e-4, 1e-6, 1e-8, 1e-10)
QUICK_TOLERANCES = (1e-6, 1e-8)
REFERENCE_RTOL = 1e-13
ATOL_RATIO = 1e-2  # atol = rtol * ATOL_RATIO
STATES = ("xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot")
PYTHON, COMPILED, KERNEL = "labc python engine", "labc compiled engine", "labc compiled, run_compiled only"
SOLVE_IVP = "solve_ivp DOP853, plain-float law"
BATCH_SCENARIO, BATCH_DURATION = "study-positioning", 100.0


# --- measuring -------------------------------------------------------------------------------

def cpu_medians(tasks: dict[str, Callable[[], Any]], repeats: int) -> tuple[dict[str, float], dict[str, Any]]:
    """Median CPU seconds of each task, the tasks taking turns within each repeat.

    Parameters
    ----------
    tasks : dict of str to callable
        Name to a function of no argument.
    repeats : int
        Timed calls of each task, after one untimed warm-up call.

    Returns
    -------
    medians : dict of str to float
        Median CPU seconds (``time.process_time``) per task.
    outputs : dict of str to object
        What each task returned on its warm-up call.
    """
    outputs = {name: f() for name, f in tasks.items()}  # warm-up: compilation, caches
    times: dict[str, list[float]] = {name: [] for name in tasks}
    for _ in range(repeats):
        for name, f in tasks.items():
            t = time.process_time()
            f()
            times[name].append(time.process_time() - t)
    return {name: float(np.median(v)) for name, v in times.items()}, outputs


def max_error(states: np.ndarray, reference: np.ndarray) -> float:
    """Largest absolute difference over output times and states (state units)."""
    return float(np.max(np.abs(np.asarray(states) - reference)))


def machine() -> dict[str, Any]:
    """CPU model, cores, load and the versions that matter here."""
    import numba
    import scipy

    model = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        import control
        pc = control.__version__
    except ImportError:
        pc = None
    return {"cpu": model, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "numba": numba.__version__, "control": pc,
            "load_average": os.getloadavg()}


def peak_memory_mb() -> float:
    """Peak resident memory of this process so far, MB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


# --- the single run: engines -----------------------------------------------------------------

def plain_loop(scenario):
    """The closed loop with plain floats: the law's core on scalars, the references as derivatives."""
    refs = scenario.references()
    g = scenario.gains

    def rhs(t, y):
        r1 = refs.xi1.derivatives(t, 4)
        r3 = refs.xi3.derivatives(t, 4)
        D, N, z, zd, zdd, u1 = labc_core(*y, *r1, *r3, 0.0, 0.0, 0.0, g.k10, g.k11, g.k30, g.k31, False, 0.0,
                                         np.inf)
        u2 = second_input_core(y[1], y[4], z, zd, zdd, g.k20, g.k21, np.inf)
        return np.array([y[3], y[4], y[5], u1, u2, y[1] * u1])

    return rhs


def engine_tasks(base, rtol: float, t_eval: np.ndarray, kernel: bool = False) -> dict[str, Callable[[], Any]]:
    """The engines on ``base`` at ``rtol`` (atol = rtol / 100): name to a call returning the states (n, 6).

    ``kernel`` adds the compiled engine's integration alone (it returns None: not compared).
    """
    from scipy.integrate import solve_ivp

    atol = rtol * ATOL_RATIO
    sc = base.with_simulation(rtol=rtol, atol=atol)
    x0 = np.array(sc.initial_state, dtype=float)
    span = (0.0, sc.duration)

    def states_of(result) -> np.ndarray:
        if result.status != labc.Status.COMPLETED or not np.array_equal(result.t, t_eval):
            raise RuntimeError(f"rtol {rtol:g}: {result.status}, {result.message}")
        return np.column_stack([result[s] for s in STATES])

    tasks: dict[str, Callable[[], Any]] = {
        PYTHON: lambda: states_of(labc.simulate(sc, engine="python")),
        COMPILED: lambda: states_of(labc.simulate(sc, engine="compiled")),
    }
    if kernel:
        from labc.compiled.engine import run_compiled
        from labc.simulate import continuous_options

        loop, options = labc.closed_loop(sc), continuous_options(sc)

        def kernel_run() -> None:
            run_compiled(loop, x0, span, options)

        tasks[KERNEL] = kernel_run
    rhs = plain_loop(sc)

    def scipy_run() -> np.ndarray:
        sol = solve_ivp(rhs, span, x0, method="DOP853", rtol=rtol, atol=atol, t_eval=t_eval)
        if not sol.success:
            raise RuntimeError(f"solve_ivp at rtol {rtol:g}: {sol.message}")
        return sol.y.T

    tasks[SOLVE_IVP] = scipy_run
    try:
        import control
    except ImportError:
        return tasks
    system = control.nlsys(lambda t, x, u, params: rhs(t, x), None, inputs=0, states=6, outputs=6,
                           name="labc-loop")
    for method in ("RK45", "DOP853"):
        def response(m: str = method) -> np.ndarray:
            out = control.input_output_response(system, t_eval, 0.0, X0=x0, solve_ivp_method=m,
                                                solve_ivp_kwargs={"rtol": rtol, "atol": atol})
            return np.asarray(out.states).T

        tasks[f"python-control input_output_response, {method}"] = response
    return tasks


def reference_solution(base, t_eval: np.ndarray, cross_check: bool) -> dict[str, Any]:
    """The reference run (compiled engine, rtol 1e-13, atol 1e-15) and how far it can be trusted.

    Returns a dict: ``states`` (n, 6); ``floor``, its largest difference from the compiled
    engine at rtol 1e-12 (errors below this are not resolved); ``cross_check``, its largest
    difference from ``solve_ivp`` DOP853 at rtol 1e-13 (None when ``cross_check`` is false)
    and ``cross_check_s``, the wall seconds that run took.
    """
    tasks = engine_tasks(base, REFERENCE_RTOL, t_eval)
    ref = tasks[COMPILED]()
    floor = max_error(engine_tasks(base, REFERENCE_RTOL * 10, t_eval)[COMPILED](), ref)
    out: dict[str, Any] = {"states": ref, "floor": floor, "cross_check": None, "cross_check_s": None}
    if cross_check:
        t = time.perf_counter()
        out["cross_check"] = max_error(tasks[SOLVE_IVP](), ref)
        out["cross_check_s"] = time.perf_counter() - t
    return out


# --- the law and the compile time -------------------------------------------------------------

def law_cost(quick: bool) -> tuple[float, float]:
    """CPU nanoseconds per evaluation of the LABC law: compiled (scalar loop), NumPy (per state of a batch).

    Medians of 7 timings (3 when ``quick``).
    """
    import numba

    from labc.compiled.kernels import labc_core_jit, second_input_jit
    from labc.controllers import Gains, labc_control

    @numba.njit
    def many(n):
        s = 0.0
        for i in range(n):
            r = labc_core_jit(1.0 + i * 1e-9, 0.1, 1e-3, 0.2, 0.0, 0.05, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 0.0, 1e-4,
                              0.0, 0.0, 0.0, 0.0, 0.0, 0.72, 0.72, 0.9, 0.9, False, 0.0, np.inf)
            s += second_input_jit(0.1, 0.0, r[2], r[3], r[4], 0.55, 0.55, np.inf)
        return s

    many(10)
    n, repeats = (500_000, 3) if quick else (2_000_000, 7)
    compiled = []
    for _ in range(repeats):
        t = time.process_time()
        many(n)
        compiled.append((time.process_time() - t) / n)
    states = np.random.default_rng(0).uniform(-1, 1, (100_000, 6))
    zeros5 = np.zeros(5)
    g = Gains(0.72, 0.72, 0.55, 0.55, 0.9, 0.9)
    vectorised = []
    for _ in range(repeats):
        t = time.process_time()
        labc_control(states, zeros5, zeros5, g)
        vectorised.append((time.process_time() - t) / len(states))
    return float(np.median(compiled)) * 1e9, float(np.median(vectorised)) * 1e9


def compile_times() -> tuple[float, float]:
    """Seconds of the first compiled run of a fresh process: empty Numba cache, then the cache it wrote."""
    code = ("import time, labc; t = time.perf_counter(); "
            "labc.simulate(labc.load_scenario('paper-tracking').with_simulation(rtol=1e-8, atol=1e-10), "
            "engine='compiled'); print(time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        runs = [float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                     check=True).stdout.split()[-1]) for _ in range(2)]
    return runs[0], runs[1]


# --- the machines ----------------------------------------------------------------------------

#: The shipped machine scenarios timed side by side (their own tolerances, rtol 1e-10).
MACHINE_SCENARIOS = ("ppr-path", "hovercraft-park")
MACHINE_REPEATS = 5


def machine_figures(repeats: int = MACHINE_REPEATS, scenarios: Sequence[str] = MACHINE_SCENARIOS) -> list[dict]:
    """CPU time of ``labc.simulate`` on each machine scenario, python engine against compiled.

    Median of ``repeats`` after one warm-up each, the engines taking turns; with the largest
    difference between the two runs' states (physical and chained) relative to their scale.
    """
    rows = []
    for name in scenarios:
        sc = labc.load_scenario(name)
        names = (*sc.build_plant().state_names, *STATES)
        medians, outputs = cpu_medians({"python": lambda: labc.simulate(sc, engine="python"),
                                        "compiled": lambda: labc.simulate(sc)}, repeats)
        py, comp = outputs["python"], outputs["compiled"]
        if comp.metadata["simulator"]["engine"] != "compiled":
            raise RuntimeError(f"{name}: ran on {comp.metadata['simulator']['engine']}: {comp.notes}")
        difference = max(float(np.max(np.abs(py[n] - comp[n])) / max(np.max(np.abs(py[n])), 1e-300)) for n in names)
        rows.append({"scenario": name, "duration": sc.duration, "rtol": sc.simulation.rtol, "status": str(py.status),
                     "rows": len(py.t), "python_s": medians["python"], "compiled_s": medians["compiled"],
                     "speedup": medians["python"] / medians["compiled"], "relative_difference": difference})
    return rows


def machine_compile_times() -> dict[str, float]:
    """Seconds of first machine runs in fresh processes sharing an empty Numba cache.

    ``cold``: ``labc.simulate(ppr-path)`` first thing (DOP853, the reference programs and the
    LABC machine kernels compiled); ``machine_kernels``: ppr-path after a run of paper-tracking
    in the same process (only the machine kernels compiled); ``warm``: ppr-path in a new process
    from the cache the others wrote.
    """
    code = ("import sys, time, labc; first = sys.argv[1]; "
            "t = time.perf_counter(); labc.simulate(labc.load_scenario(first)); a = time.perf_counter() - t; "
            "t = time.perf_counter(); labc.simulate(labc.load_scenario('ppr-path')); "
            "print(a, time.perf_counter() - t)")
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}

        def run(first: str) -> tuple[float, float]:
            text = subprocess.run([sys.executable, "-c", code, first], env=env, capture_output=True, text=True,
                                  check=True).stdout.split()
            return float(text[-2]), float(text[-1])

        out["cold"] = run("ppr-path")[0]
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out["machine_kernels"] = run("paper-tracking")[1]
        out["warm"] = run("ppr-path")[0]
    return out


def print_machines(rows: list[dict], compile_s: dict[str, float] | None) -> None:
    """The machine table: python engine and compiled engine side by side."""
    print(f"\nmachines: labc.simulate, CPU ms, median of {MACHINE_REPEATS} after warm-up (the scenario's own "
          "tolerances)")
    print(f"{'scenario':18s} {'s':>5s} {'rtol':>6s} {'status':>10s} {'python ms':>10s} {'compiled ms':>12s} "
          f"{'x python':>9s} {'max rel. diff':>14s}")
    for r in rows:
        print(f"{r['scenario']:18s} {r['duration']:5g} {r['rtol']:6g} {r['status']:>10s} {r['python_s'] * 1e3:10.1f} "
              f"{r['compiled_s'] * 1e3:12.2f} {r['speedup']:9.0f} {r['relative_difference']:14.1e}")
    if compile_s is not None:
        print(f"first compiled machine run of a fresh process: {compile_s['cold']:.1f} s with an empty cache, "
              f"{compile_s['machine_kernels']:.1f} s for the machine kernels alone (the others compiled), "
              f"{compile_s['warm']:.2f} s from the disk cache")


# --- the sampled (digital) runs ---------------------------------------------------------------

SAMPLED_REPEATS = 7


def sampled_cases() -> dict[str, Any]:
    """The sampled runs timed: the shipped paper-positioning-sampled, with measurement noise, and a machine."""
    base = labc.load_scenario("paper-positioning-sampled")
    data = base.to_dict()
    noisy = labc.scenario_from_dict({**data, "noise": {"xi": [1e-6, 1e-6, 1e-7], "seed": 1}})
    ppr = labc.load_scenario("ppr-park").with_simulation(sample_time=0.01, derivatives="backward")
    return {"paper-positioning-sampled": base, "  with [noise] on xi (1e-6)": noisy, "ppr-park, T0 = 0.01 s": ppr}


def sampled_figures(repeats: int = SAMPLED_REPEATS) -> list[dict]:
    """CPU time of ``labc.simulate`` on the sampled runs, python engine against compiled (medians, taking turns).

    Each row also says whether the two runs' signals are the same floats.
    """
    rows = []
    for name, sc in sampled_cases().items():
        medians, outputs = cpu_medians({"python": lambda: labc.simulate(sc, engine="python"),
                                        "compiled": lambda: labc.simulate(sc, engine="compiled")}, repeats)
        py, comp = outputs["python"], outputs["compiled"]
        if comp.metadata["simulator"]["engine"] != "compiled":
            raise RuntimeError(f"{name}: ran on {comp.metadata['simulator']['engine']}: {comp.notes}")
        same = all(np.array_equal(py[n], comp[n], equal_nan=True) for n in py.signals)
        rows.append({"scenario": name.strip(), "samples": len(py.t), "status": str(py.status),
                     "python_s": medians["python"], "compiled_s": medians["compiled"],
                     "speedup": medians["python"] / medians["compiled"], "bit_for_bit": same})
    return rows


def print_sampled(rows: list[dict], repeats: int = SAMPLED_REPEATS) -> None:
    """The sampled table: python engine and compiled sampled engine side by side."""
    print(f"\nsampled runs: labc.simulate, CPU ms, median of {repeats} after warm-up")
    print(f"{'scenario':28s} {'samples':>8s} {'status':>10s} {'python ms':>10s} {'compiled ms':>12s} "
          f"{'x python':>9s} {'same floats':>12s}")
    for r in rows:
        print(f"{r['scenario']:28s} {r['samples']:8d} {r['status']:>10s} {r['python_s'] * 1e3:10.1f} "
              f"{r['compiled_s'] * 1e3:12.2f} {r['speedup']:9.0f} {'yes' if r['bit_for_bit'] else 'no':>12s}")


# --- the batch engine and the study -----------------------------------------------------------

def supported_engines(func: Callable[..., Any], default: Sequence[str] = ("python", "compiled")) -> tuple[str, ...]:
    """The engines ``func`` offers through an ``engine=`` keyword; ``("python",)`` when it has none.

    The names come from a ``Literal`` annotation of the keyword when there is one, otherwise
    ``default`` (the names :func:`labc.simulate` knows); a name the function then refuses is
    reported by the caller, not measured.
    """
    parameter = inspect.signature(func).parameters.get("engine")
    if parameter is None:
        return ("python",)
    try:
        annotation = typing.get_type_hints(func).get("engine")
    except Exception:  # an annotation that does not resolve: fall back to the default names
        annotation = None
    if typing.get_origin(annotation) is typing.Literal:
        return tuple(str(a) for a in typing.get_args(annotation))
    return tuple(default)


def batch_case(samples: int) -> tuple[Any, Any, Any, np.ndarray]:
    """The batch benchmark's scenario (shipped, and cut to BATCH_DURATION), study settings and states.

    The states are those ``run_study`` draws (seed 0).
    """
    from labc.analysis.study import sample_initial_states, study_settings

    base = labc.load_scenario(BATCH_SCENARIO)
    sc = labc.scenario_from_dict({**base.to_dict(), "duration": BATCH_DURATION})
    settings = study_settings(sc)
    return base, sc, settings, sample_initial_states(settings, samples, seed=0)


def batch_figures(samples: int, repeats: int, study_samples: int) -> dict[str, Any]:
    """Wall and CPU time of ``run_batch`` per variant and engine, and of ``run_study``."""
    from labc.analysis.study import batch_options, run_study, variant_loop
    from labc.simulate import ENGINES
    from labc.simulate.batch import run_batch

    base, sc, settings, states = batch_case(samples)
    options = batch_options(sc, settings)
    # ---- the engines of the batch engine and of the study: read from their signatures --------
    batch_engines = supported_engines(run_batch, ENGINES)
    study_engines = supported_engines(run_study, ENGINES)
    out: dict[str, Any] = {"scenario": BATCH_SCENARIO, "duration": BATCH_DURATION, "samples": samples,
                           "repeats": repeats, "step": options.step, "engines": list(batch_engines),
                           "batch": [], "study": [], "refused": []}
    loops = {v: variant_loop(sc, settings, v, states) for v in settings.variants}
    calls = {}
    for engine in batch_engines:
        extra = {"engine": engine} if "engine" in inspect.signature(run_batch).parameters else {}
        for v, loop in loops.items():
            x0 = loop.plant.from_chained(states)
            calls[engine, v] = lambda loop=loop, x0=x0, extra=extra: run_batch(loop, x0, (0.0, BATCH_DURATION),
                                                                               options, **extra)
    wall: dict[tuple[str, str], list[float]] = {k: [] for k in calls}
    cpu: dict[tuple[str, str], list[float]] = {k: [] for k in calls}
    records = {}
    for _ in range(repeats):
        for key, call in list(calls.items()):
            w, c = time.perf_counter(), time.process_time()
            try:
                records[key] = call()
            except (ValueError, TypeError, NotImplementedError, labc.LabcError) as exc:
                out["refused"].append({"function": "run_batch", "engine": key[0], "error": str(exc)})
                del calls[key]
                continue
            wall[key].append(time.perf_counter() - w)
            cpu[key].append(time.process_time() - c)
    for (engine, v), rec in records.items():
        w = float(np.median(wall[engine, v]))
        out["batch"].append({"engine": engine, "ran_on": rec.simulator.get("engine"), "variant": v,
                             "wall_s": w, "cpu_s": float(np.median(cpu[engine, v])),
                             "runs_per_s": samples * BATCH_DURATION / 100.0 / w,
                             "runs_per_cpu_s": samples * BATCH_DURATION / 100.0 / float(np.median(cpu[engine, v])),
                             "completed": rec.fraction(labc.Status.COMPLETED),
                             "converged": float(np.mean(rec.converged))})
    for engine in study_engines if study_samples else ():
        extra = {"engine": engine} if "engine" in inspect.signature(run_study).parameters else {}
        w, c = time.perf_counter(), time.process_time()
        try:
            result = run_study(base, samples=study_samples, **extra)
        except (ValueError, TypeError, NotImplementedError, labc.LabcError) as exc:
            out["refused"].append({"function": "run_study", "engine": engine, "error": str(exc)})
            continue
        w, c = time.perf_counter() - w, time.process_time() - c
        out["study"].append({"engine": engine, "samples": study_samples, "duration": base.duration,
                             "variants": list(result.records), "wall_s": w, "cpu_s": c,
                             "runs_per_s": study_samples * len(result.records) * base.duration / 100.0 / w})
    return out


def batch_accuracy_figures(samples: int, steps: Sequence[float] = (0.01, 0.02, 0.05, 0.1)) -> list[dict[str, Any]]:
    """Compiled batch throughput against its stated accuracy: 100-s runs per wall second at each RK4 step.

    The accuracy is the batch's own statement (``simulator["accuracy"]``: 16 completed
    members run again with half the step), relative to the members' initial states.
    """
    from dataclasses import replace

    from labc.analysis.study import batch_options, variant_loop
    from labc.simulate.batch import run_batch

    _, sc, settings, states = batch_case(samples)
    rows = []
    for variant in ("damped", "planned"):
        loop = variant_loop(sc, settings, variant, states)
        x0 = loop.plant.from_chained(states)
        for step in steps:
            options = replace(batch_options(sc, settings), step=step, accuracy_members=16)
            run_batch(loop, x0, (0.0, BATCH_DURATION), replace(options, accuracy_members=0),
                      engine="compiled")  # warm-up
            w = time.perf_counter()
            record = run_batch(loop, x0, (0.0, BATCH_DURATION), replace(options, accuracy_members=0),
                               engine="compiled")
            w = time.perf_counter() - w
            accuracy = run_batch(loop, x0, (0.0, BATCH_DURATION), options, engine="compiled").simulator["accuracy"]
            rows.append({"variant": variant, "step": step, "wall_s": w,
                         "runs_per_s": samples * BATCH_DURATION / 100.0 / w,
                         "relative_error": accuracy["relative"], "absolute_error": accuracy["final_state_error"],
                         "completed": record.fraction(labc.Status.COMPLETED)})
    return rows


# --- printing and plotting --------------------------------------------------------------------

def plot(path: Path, tolerances: Sequence[float], cpu: dict[float, dict[str, float]],
         error: dict[float, dict[str, float]], repeats: int, info: dict[str, Any], floor: float) -> None:
    """Two log-log panels: CPU time against rtol, and error against CPU time (work-precision).

    ``floor`` (the reference's own uncertainty) is drawn as a dashed line on the second.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.transforms import blended_transform_factory

    names = [n for n in cpu[tolerances[0]] if n != KERNEL]
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 6), constrained_layout=True)
    markers = "osD^v<>"
    for i, name in enumerate(names):
        ms = [cpu[r][name] * 1e3 for r in tolerances]
        err = [max(error[r][name], 1e-16) for r in tolerances]
        style = dict(marker=markers[i % len(markers)], label=name.replace("input_output_response", "i/o response"))
        left.loglog(tolerances, ms, **style)
        right.loglog(ms, err, **style)
        if name in (COMPILED, "python-control input_output_response, RK45"):  # the DOP853 engines share errors
            for r, x, y in zip(tolerances, ms, err):
                right.annotate(f"rtol {r:.0e}", (x, y), textcoords="offset points", xytext=(5, 3), fontsize=7,
                               color="0.3")
    right.axhline(floor, color="0.5", ls="--", lw=1)
    right.text(0.2, floor, " reference uncertainty (rtol 1e-12 against 1e-13)", fontsize=7, color="0.4",
               va="bottom", transform=blended_transform_factory(right.transAxes, right.transData))
    left.invert_xaxis()
    left.set(xlabel="rtol (atol = rtol / 100); tighter to the right", ylabel="CPU time per run, ms",
             title="CPU time against tolerance")
    right.set(xlabel="CPU time per run, ms",
              ylabel="largest state error max |x - x_ref| (state units)",
              title="Work-precision: error against the rtol 1e-13 reference\n"
                    "(the DOP853 engines take the same steps: same errors)")
    for ax in (left, right):
        ax.grid(True, which="both", alpha=0.3)
    handles, labels = left.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=9)
    fig.suptitle(f"paper-tracking, 100 s: medians of {repeats} runs each, engines taking turns; "
                 f"{info['cpu']}, {info['cores']} cores, Python {info['python']}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=None, help="timed runs per engine and tolerance "
                        "(default 7, --quick 2)")
    parser.add_argument("--quick", action="store_true", help="fewer repeats, rtol 1e-6 and 1e-8 only, batches of "
                        "100, no run_study, no cross-check at rtol 1e-13, no fresh-process compile timing: under a "
                        "minute with a warm Numba cache")
    parser.add_argument("--samples", type=int, default=None, help="initial states of the batch and of run_study "
                        "(default 1000, --quick 100)")
    parser.add_argument("--batch-repeats", type=int, default=None, help="timed batches per variant "
                        "(default 3, --quick 1); run_study is timed once")
    parser.add_argument("--plot", type=Path, default=None, help="write the tolerance figure (PNG) here")
    parser.add_argument("--json", type=Path, default=None, help="write every figure here as JSON")
    parser.add_argument("--machines", action="store_true", help="only the machine runs (ppr-path, hovercraft-park: "
                        "python engine against compiled) and, unless --quick, their first compile")
    parser.add_argument("--sampled", action="store_true", help="only the sampled runs (paper-positioning-sampled, "
                        "with noise, ppr-park sampled: python engine against compiled)")
    args = parser.parse_args(argv)
    if args.sampled:
        info = machine()
        print(f"{info['cpu']}, {info['cores']} cores; Python {info['python']}, NumPy {info['numpy']}, "
              f"Numba {info['numba']}; load average {info['load_average'][0]:.2f}")
        repeats = args.repeats or (3 if args.quick else SAMPLED_REPEATS)
        rows = sampled_figures(repeats)
        print_sampled(rows, repeats)
        if args.json is not None:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps({"machine": info, "sampled": rows}, indent=1))
            print(f"wrote {args.json}")
        return
    if args.machines:
        info = machine()
        print(f"{info['cpu']}, {info['cores']} cores; Python {info['python']}, NumPy {info['numpy']}, "
              f"SciPy {info['scipy']}, Numba {info['numba']}; load average {info['load_average'][0]:.2f}")
        rows = machine_figures()
        compile_m = None if args.quick else machine_compile_times()
        print_machines(rows, compile_m)
        if args.json is not None:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps({"machine": info, "machines": rows, "machine_compile_s": compile_m},
                                            indent=1))
            print(f"wrote {args.json}")
        return
    repeats = args.repeats or (2 if args.quick else 7)
    samples = args.samples or (100 if args.quick else 1000)
    batch_repeats = args.batch_repeats or (1 if args.quick else 3)
    tolerances = QUICK_TOLERANCES if args.quick else TOLERANCES
    info = machine()
    started = time.perf_counter()
    print(f"{info['cpu']}, {info['cores']} cores; Python {info['python']}, NumPy {info['numpy']}, "
          f"SciPy {info['scipy']}, Numba {info['numba']}, python-control {info['control'] or 'not installed'}; "
          f"load average {info['load_average'][0]:.2f}")

    base = labc.load_scenario("paper-tracking")
    t_eval = labc.simulate(base.with_simulation(rtol=RTOL, atol=ATOL), engine="compiled").t
    reference = reference_solution(base, t_eval, cross_check=not args.quick)
    ref = reference["states"]
    print(f"reference: compiled engine at rtol {REFERENCE_RTOL:g}, atol {REFERENCE_RTOL * ATOL_RATIO:g} "
          f"(max |x| = {np.max(np.abs(ref)):.1f}); the compiled engine at rtol {REFERENCE_RTOL * 10:g} differs from it "
          f"by {reference['floor']:.1e}")
    if reference["cross_check"] is not None:
        print(f"cross-check: solve_ivp DOP853 at rtol {REFERENCE_RTOL:g} differs from the reference by at most "
              f"{reference['cross_check']:.1e} (that solve_ivp run took {reference['cross_check_s']:.0f} s)")
    else:
        print("cross-check against solve_ivp at rtol 1e-13 skipped (--quick: it takes minutes)")

    cpu: dict[float, dict[str, float]] = {}
    error: dict[float, dict[str, float]] = {}
    for rtol in tolerances:
        cpu[rtol], outputs = cpu_medians(engine_tasks(base, rtol, t_eval, kernel=rtol == RTOL), repeats)
        error[rtol] = {name: max_error(s, ref) for name, s in outputs.items() if s is not None}
    memory_single = peak_memory_mb()

    # The side-by-side table at rtol 1e-8.
    main_tol = RTOL if RTOL in cpu else tolerances[-1]
    rows = cpu[main_tol]
    py = rows[PYTHON]
    print(f"\npaper-tracking, 100 s, rtol {main_tol:g}, atol {main_tol * ATOL_RATIO:g}; CPU, median of {repeats} "
          "after warm-up")
    print(f"{'engine':60s} {'CPU ms':>9s} {'x python':>9s} {'max |x - x_ref|':>16s}")
    for name, seconds in rows.items():
        e = error[main_tol].get(name)
        print(f"{name:60s} {seconds * 1e3:9.2f} {py / seconds:9.1f} {'' if e is None else f'{e:.1e}':>16s}")
    pc = [s for n, s in rows.items() if n.startswith("python-control")]
    if pc and KERNEL in rows:
        print(f"compiled integration against the fastest python-control: x{min(pc) / rows[KERNEL]:.0f}")

    print(f"\ntime against tolerance (atol = rtol / 100): CPU ms, median of {repeats}; in brackets the largest "
          f"state error against the rtol {REFERENCE_RTOL:g} reference")
    names = [n for n in cpu[tolerances[0]]]
    print(f"{'engine':60s}" + "".join(f"{f'rtol {r:g}':>22s}" for r in tolerances))
    for name in names:
        cells = []
        for r in tolerances:
            e = error[r].get(name)
            cells.append(f"{cpu[r][name] * 1e3:9.2f}" + (f" [{e:.1e}]" if e is not None else " " * 10))
        print(f"{name:60s}" + "".join(f"{c:>22s}" for c in cells))
    print(f"{'python engine / compiled engine':60s}" + "".join(
        f"{f'x{cpu[r][PYTHON] / cpu[r][COMPILED]:.0f}':>22s}" for r in tolerances))

    machine_rows = machine_figures(MACHINE_REPEATS if not args.quick else 2)
    print_machines(machine_rows, None)
    sampled_rows = sampled_figures(SAMPLED_REPEATS if not args.quick else 2)
    print_sampled(sampled_rows, SAMPLED_REPEATS if not args.quick else 2)

    per_compiled, per_numpy = law_cost(args.quick)
    print(f"\nLABC law, one evaluation (u1, u2, D, N, xi2_ez and its derivatives): compiled {per_compiled:.0f} ns, "
          f"NumPy on a batch of 100 000 {per_numpy:.0f} ns per state")

    batch = batch_figures(samples, batch_repeats, 0 if args.quick else samples)
    print(f"\nbatch engine, {BATCH_SCENARIO} over {BATCH_DURATION:g} s, {samples} initial states (seed 0), RK4 step "
          f"{batch['step']:g} s; wall and CPU seconds, median of {batch_repeats}")
    print(f"{'engine':10s} {'ran on':8s} {'variant':8s} {'wall s':>8s} {'CPU s':>8s} {'100-s runs/s':>13s} "
          f"{'per CPU s':>10s} {'completed':>10s} {'converged':>10s}")
    for b in batch["batch"]:
        print(f"{b['engine']:10s} {str(b['ran_on']):8s} {b['variant']:8s} {b['wall_s']:8.2f} {b['cpu_s']:8.2f} "
              f"{b['runs_per_s']:13.1f} {b['runs_per_cpu_s']:10.1f} {b['completed']:10.1%} {b['converged']:10.1%}")
    for s in batch["study"]:
        print(f"run_study({BATCH_SCENARIO}, samples={s['samples']}) engine {s['engine']}: {s['wall_s']:.1f} s wall, "
              f"{s['cpu_s']:.1f} s CPU, one run ({len(s['variants'])} variants x {s['duration']:g} s: "
              f"{s['runs_per_s']:.1f} runs of 100 s per second)")
    if not batch["study"]:
        print("run_study not timed (--quick); it runs the same batches over its 150 s")
    for r in batch["refused"]:
        print(f"{r['function']}(engine={r['engine']!r}) refused: {r['error']}")
    if batch["engines"] == ["python"]:
        print("run_batch and run_study take no engine= keyword here: the NumPy engine only")

    accuracy_rows = batch_accuracy_figures(samples)
    print(f"\ncompiled batch engine, {samples} runs of {BATCH_DURATION:g} s: throughput against the accuracy it "
          "states (final states, step halved on 16 members, relative to the initial state)")
    print(f"{'variant':8s} {'step s':>7s} {'wall s':>8s} {'100-s runs/s':>13s} {'rel. error':>11s} {'completed':>10s}")
    for r in accuracy_rows:
        rel = "n/a" if r["relative_error"] is None else f"{r['relative_error']:.1e}"
        print(f"{r['variant']:8s} {r['step']:7g} {r['wall_s']:8.2f} {r['runs_per_s']:13.0f} {rel:>11s} "
              f"{r['completed']:10.1%}")
    batch["accuracy"] = accuracy_rows

    compile_s = None
    if not args.quick:
        cold, warm = compile_times()
        compile_s = {"cold": cold, "warm": warm, "machine": machine_compile_times()}
        print(f"\nfirst compiled run of a fresh process: {cold:.2f} s with an empty cache (compiling), {warm:.2f} s "
              "from the disk cache")
        m = compile_s["machine"]
        print(f"first compiled machine run (ppr-path) of a fresh process: {m['cold']:.1f} s with an empty cache, "
              f"{m['machine_kernels']:.1f} s for the machine kernels alone, {m['warm']:.2f} s from the disk cache")
    peak = peak_memory_mb()
    print(f"peak memory of this process: {memory_single:.0f} MB after the single runs, {peak:.0f} MB after the "
          f"batches; load average at the end {os.getloadavg()[0]:.2f}; {time.perf_counter() - started:.0f} s in all")

    if args.plot is not None:
        plot(args.plot, tolerances, cpu, error, repeats, info, reference['floor'])
        print(f"wrote {args.plot}")
    if args.json is not None:
        data = {"machine": {**info, "load_average_end": os.getloadavg()}, "repeats": repeats,
                "reference": {"rtol": REFERENCE_RTOL, "atol": REFERENCE_RTOL * ATOL_RATIO,
                              "floor": reference["floor"], "solve_ivp_difference": reference["cross_check"],
                              "solve_ivp_s": reference["cross_check_s"], "max_abs_state": float(np.max(np.abs(ref)))},
                "tolerances": [{"rtol": r, "atol": r * ATOL_RATIO, "cpu_s": cpu[r], "error": error[r]}
                               for r in tolerances],
                "law_ns": {"compiled": per_compiled, "numpy_batch": per_numpy}, "batch": batch,
                "machines": machine_rows,
                "sampled": sampled_rows,
                "compile_s": compile_s, "peak_memory_mb": {"single_runs": memory_single, "all": peak}}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(data, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
