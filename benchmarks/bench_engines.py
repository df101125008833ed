"""Benchmark: the engines side by side, in one process, on the paper's 100-s tracking run.

Run:  python benchmarks/bench_engines.py [--repeats 7]

Prints medians of CPU time (after warm-up) and their ratios for:

* labc's python engine (``labc.simulate``) and compiled engine (``engine="compiled"``), and
  the compiled engine's integration alone (zeros, output signals and metadata left out);
* ``scipy.integrate.solve_ivp`` (DOP853) on the same closed loop written with plain floats;
* python-control's ``input_output_response`` (RK45 and DOP853) on the same loop, when
  python-control is installed (``pip install control``);

all at rtol 1e-8, atol 1e-10; the largest state difference of each against the python engine;
the cost of one evaluation of the LABC law (compiled, and NumPy per element on a batch); the
compile time of a fresh process (cold and warm cache); and the peak memory of this process.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

import labc
from labc.controllers.labc_core import labc_core, second_input_core

RTOL, ATOL = 1e-8, 1e-10
STATES = ("xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot")


def cpu_median(f, repeats: int) -> float:
    f()  # warm-up (compilation, caches)
    times = []
    for _ in range(repeats):
        t = time.process_time()
        f()
        times.append(time.process_time() - t)
    return float(np.median(times))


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    from scipy.integrate import solve_ivp

    from labc.compiled.engine import run_compiled
    from labc.simulate import continuous_options

    sc = labc.load_scenario("paper-tracking").with_simulation(rtol=RTOL, atol=ATOL)
    reference = labc.simulate(sc, engine="python")
    t_eval = reference.t
    ref_states = np.column_stack([reference[s] for s in STATES])
    rows: list[tuple[str, float, float | None]] = []

    def diff(states: np.ndarray) -> float:
        return float(np.max(np.abs(states - ref_states)) / np.max(np.abs(ref_states)))

    rows.append(("labc python engine (labc.simulate)",
                 cpu_median(lambda: labc.simulate(sc, engine="python"), args.repeats), 0.0))
    compiled = labc.simulate(sc, engine="compiled")
    rows.append(("labc compiled engine (labc.simulate)",
                 cpu_median(lambda: labc.simulate(sc, engine="compiled"), args.repeats),
                 diff(np.column_stack([compiled[s] for s in STATES]))))
    loop = labc.closed_loop(sc)
    x0 = np.array(sc.initial_state)
    options = continuous_options(sc)
    rows.append(("labc compiled engine (run_compiled: integration and decisions)",
                 cpu_median(lambda: run_compiled(loop, x0, (0.0, sc.duration), options), args.repeats), None))
    rhs = plain_loop(sc)
    sol = solve_ivp(rhs, (0, sc.duration), x0, method="DOP853", rtol=RTOL, atol=ATOL, t_eval=t_eval)
    rows.append(("solve_ivp DOP853, plain-float law",
                 cpu_median(lambda: solve_ivp(rhs, (0, sc.duration), x0, method="DOP853", rtol=RTOL, atol=ATOL,
                                              t_eval=t_eval), args.repeats), diff(sol.y.T)))
    try:
        import control
    except ImportError:
        control = None
    if control is not None:
        system = control.nlsys(lambda t, x, u, params: rhs(t, x), None, inputs=0, states=6, outputs=6,
                               name="labc-loop")
        for method in ("RK45", "DOP853"):
            def response(m=method):
                return control.input_output_response(system, t_eval, 0.0, X0=x0, solve_ivp_method=m,
                                                     solve_ivp_kwargs={"rtol": RTOL, "atol": ATOL})
            out = response()
            rows.append((f"python-control input_output_response, {method}", cpu_median(response, args.repeats),
                         diff(np.asarray(out.states).T)))

    base = rows[0][1]
    print(f"paper-tracking, 100 s, rtol {RTOL:g}, atol {ATOL:g}; CPU seconds, median of {args.repeats} after warm-up")
    print(f"{'engine':66s} {'CPU ms':>10s} {'x python':>9s} {'max |diff| / max |x|':>21s}")
    for name, seconds, d in rows:
        dd = "" if d is None else f"{d:.1e}"
        print(f"{name:66s} {seconds * 1e3:10.2f} {base / seconds:9.1f} {dd:>21s}")
    pc = [s for n, s, _ in rows if n.startswith("python-control")]
    if pc:
        kernel = rows[2][1]
        print(f"compiled integration against the fastest python-control: x{min(pc) / kernel:.0f}")

    # The law's cost per evaluation.
    from labc.compiled.kernels import labc_core_jit, second_input_jit  # noqa: F401 (compiles)
    import numba

    @numba.njit
    def many(n):
        s = 0.0
        for i in range(n):
            r = labc_core_jit(1.0 + i * 1e-9, 0.1, 1e-3, 0.2, 0.0, 0.05, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 0.0, 1e-4,
                              0.0, 0.0, 0.0, 0.0, 0.0, 0.72, 0.72, 0.9, 0.9, False, 0.0, np.inf)
            s += second_input_jit(0.1, 0.0, r[2], r[3], r[4], 0.55, 0.55, np.inf)
        return s

    many(10)
    n = 2_000_000
    t = time.perf_counter()
    many(n)
    per_compiled = (time.perf_counter() - t) / n
    from labc.controllers import Gains, labc_control

    states = np.random.default_rng(0).uniform(-1, 1, (100_000, 6))
    zeros5 = np.zeros(5)
    g = Gains(0.72, 0.72, 0.55, 0.55, 0.9, 0.9)
    t = time.perf_counter()
    labc_control(states, zeros5, zeros5, g)
    per_numpy = (time.perf_counter() - t) / len(states)
    print(f"LABC law, one evaluation (u1, u2, D, N, xi2_ez and its derivatives): compiled {per_compiled * 1e9:.0f} ns,"
          f" NumPy on a batch of 100 000 {per_numpy * 1e9:.0f} ns per state")

    # Compile time of a fresh process, cold and warm cache.
    code = ("import time, labc; t = time.perf_counter(); "
            "labc.simulate(labc.load_scenario('paper-tracking').with_simulation(rtol=1e-8, atol=1e-10), "
            "engine='compiled'); print(time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        cold = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                    check=True).stdout.split()[-1])
        warm = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                    check=True).stdout.split()[-1])
    print(f"first compiled run of a fresh process: {cold:.2f} s with an empty cache (compiling), {warm:.2f} s from the "
          "disk cache")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory of this process: {peak:.0f} MB")


if __name__ == "__main__":
    main()
