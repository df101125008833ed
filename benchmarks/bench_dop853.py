"""Benchmark: SciPy's solve_ivp(DOP853) against the Numba port (labc.compiled.dop853).

Run:  python benchmarks/bench_dop853.py [--repeats 7] [--t-end 50]

Prints, measured side by side in this run on the Van der Pol oscillator (mu = 5, output
every 0.01 s, rtol 1e-10, atol 1e-12):

* the median wall time of several repeats after a warm-up, for ``solve_ivp`` with a
  Python right-hand side and for the port driven as a caller drives it (calls of 1000
  steps), the steps each took and the largest difference of their outputs;
* the time to import the port and make its first call, in fresh processes: with an empty
  Numba cache (``NUMBA_CACHE_DIR`` pointed to a new temporary folder: everything is
  compiled) and then with that cache filled (everything is loaded).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

MU = 5.0
RTOL, ATOL = 1e-10, 1e-12

# Run in a fresh process: import the port, compile (or load) a right-hand side and a check, call.
FIRST_CALL = r"""
import json, time
t0 = time.perf_counter()
import numba, numpy as np
t1 = time.perf_counter()
from labc.compiled import dop853
t2 = time.perf_counter()

@numba.njit(cache=True, error_model="numpy")
def rhs(t, y, fp, ip, out):
    out[0] = y[1]
    out[1] = fp[0] * (1.0 - y[0] * y[0]) * y[1] - y[0]

@numba.njit(cache=True, error_model="numpy")
def check(t, y, f, fp, ip):
    return 0

fp, ip, y, e = np.array([5.0]), np.zeros(1, np.int64), np.array([2.0, 0.0]), np.empty(0)
f, h = dop853.initial_state(rhs, fp, ip, 0.0, y, 1.0, 1e-6, 1e-9, np.inf, 0.0)
dop853.advance(rhs, check, fp, ip, 0.0, y, f, h, 1.0, 1e-6, 1e-9, np.inf, 10, e, 0, np.empty((0, 2)), e, 0,
               dop853.work_array(2), -1, 0, dop853.component)
t3 = time.perf_counter()
print(json.dumps({"numba": t1 - t0, "import": t2 - t1, "first_call": t3 - t2}))
"""


def first_call_times(folder: str) -> dict:
    """Seconds to import numba, to import the port, and for the first call, in a new process."""
    script = os.path.join(folder, "first_call.py")  # a file: Numba caches nothing defined in ``-c``
    with open(script, "w", encoding="utf-8") as handle:
        handle.write(FIRST_CALL)
    env = {**os.environ, "NUMBA_CACHE_DIR": os.path.join(folder, "numba-cache")}
    out = subprocess.run([sys.executable, script], env=env, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def scipy_fun(t, y):
    # The same floating-point operations as the Numba right-hand side below.
    return np.array([y[1], MU * (1.0 - y[0] * y[0]) * y[1] - y[0]])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed repeats after one warm-up (default 7)")
    parser.add_argument("--t-end", type=float, default=50.0, help="horizon, seconds (default 50)")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as cache:
        cold = first_call_times(cache)
        warm = first_call_times(cache)

    import numba
    from scipy.integrate import solve_ivp

    from labc.compiled import dop853

    @numba.njit(cache=True, error_model="numpy")
    def rhs(t, y, fp, ip, out):
        out[0] = y[1]
        out[1] = fp[0] * (1.0 - y[0] * y[0]) * y[1] - y[0]

    @numba.njit(cache=True, error_model="numpy")
    def check(t, y, f, fp, ip):
        return 0

    t_end = args.t_end
    t_eval = np.linspace(0.0, t_end, int(round(t_end / 0.01)) + 1)
    y0 = np.array([2.0, 0.0])
    fp, ip, none = np.array([MU]), np.zeros(1, np.int64), np.empty(0)

    def run_scipy():
        return solve_ivp(scipy_fun, (0.0, t_end), y0, method="DOP853", t_eval=t_eval, rtol=RTOL, atol=ATOL)

    def run_port():
        y = y0.copy()
        f, h = dop853.initial_state(rhs, fp, ip, 0.0, y, t_end, RTOL, ATOL, np.inf, 0.0)
        work = dop853.work_array(y.size)
        y_out = np.empty((t_eval.size, y.size))
        t, i_out, steps = 0.0, 0, 0
        while True:  # as a caller does: pieces of 1000 steps
            status, t, _, h, i_out, n_acc, *_ = dop853.advance(rhs, check, fp, ip, t, y, f, h, t_end, RTOL, ATOL,
                                                               np.inf, 1000, t_eval, i_out, y_out, none, 0, work, -1, 0,
                                                               dop853.component)
            steps += n_acc
            if status != 1:
                return status, steps, y_out

    def median_time(fn):
        fn()  # warm-up
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            result = fn()
            times.append(time.perf_counter() - t0)
        return statistics.median(times), result

    t_scipy, ref = median_time(run_scipy)
    t_port, (status, steps, y_out) = median_time(run_port)
    assert ref.status == 0 and status == 0
    # t_eval does not change the steps: count them on a run without it (not timed).
    n_scipy = solve_ivp(scipy_fun, (0.0, t_end), y0, method="DOP853", rtol=RTOL, atol=ATOL).t.size - 1
    diff = float(np.max(np.abs(y_out - ref.y.T)))

    print(f"Van der Pol mu={MU:g}, t in [0, {t_end:g}], {t_eval.size} outputs, rtol={RTOL:g}, atol={ATOL:g}")
    print(f"  solve_ivp DOP853 (Python rhs) : {t_scipy * 1e3:9.2f} ms   {n_scipy:6d} accepted steps")
    print(f"  labc.compiled.dop853          : {t_port * 1e3:9.2f} ms   {steps:6d} accepted steps"
          f"   speed-up x{t_scipy / t_port:.0f}")
    print(f"  largest difference of the outputs: {diff:.3g}" + ("  (bit for bit)" if diff == 0 else ""))
    print("import and first call, fresh process (numba import / module import / first call):")
    for name, t in (("cold cache (compiles)", cold), ("warm cache (loads)   ", warm)):
        print(f"  {name}: {t['numba']:6.2f} s / {t['import']:6.2f} s / {t['first_call']:6.2f} s")


if __name__ == "__main__":
    main()
