"""Benchmark: what the first use of each compiled kernel family costs, from an empty Numba cache.

Run:  python benchmarks/bench_compile.py

Starts one fresh Python process with ``NUMBA_CACHE_DIR`` (and ``LABC_CACHE_DIR``, the
reference cache) set to new empty temporary folders, and in it times, in this order, the
first call and a second call of:

1. ``labc.simulate(paper-tracking)``: the continuous LABC kernel (DOP853);
2. a batch of 8 ``study-positioning`` members of the paper variant over 10 s: the batch
   LABC kernel (what the first ``labc study`` compiles);
3. ``labc.simulate(paper-positioning-sampled)``: the sampled LABC kernel;
4. ``labc.simulate`` of the cascade law on ``paper-tracking`` (its continuous kernel);
5. a batch of the sigma-process baseline: the baselines' batch kernel.

Kernels share compiled pieces, so each time is that of what the earlier calls had not
compiled yet. The second call of each shows the cost once compiled. ``docs/performance.md``
("First compile and the on-disk cache") records the figures.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

_CHILD = r'''
import time
t0 = time.perf_counter()
import labc
from labc.analysis import study as S
from labc.analysis.compare import scenario_for
from labc.simulate import closed_loop, run_batch
print(f"import labc: {time.perf_counter() - t0:.1f} s", flush=True)


def timed(name, call):
    start = time.perf_counter(); call(); first = time.perf_counter() - start
    start = time.perf_counter(); call(); again = time.perf_counter() - start
    print(f"{name:60s} first {first:6.1f} s   again {again:5.2f} s", flush=True)


timed("labc.simulate(paper-tracking): continuous LABC", lambda: labc.simulate(labc.load_scenario("paper-tracking")))
sc = labc.load_scenario("study-positioning")
settings = S.study_settings(sc)
options = S.batch_options(sc, settings)
states = S.sample_initial_states(settings, 8, seed=0)
loop = S.variant_loop(sc, settings, "paper", states)
timed("batch of 8 study-positioning members: batch LABC",
      lambda: run_batch(loop, loop.plant.from_chained(states), (0.0, 10.0), options, engine="compiled"))
timed("labc.simulate(paper-positioning-sampled): sampled LABC",
      lambda: labc.simulate(labc.load_scenario("paper-positioning-sampled")))
tracking = labc.load_scenario("paper-tracking")
timed("labc.simulate(cascade on paper-tracking): continuous cascade",
      lambda: labc.simulate(scenario_for(tracking, "cascade")))
sigma = closed_loop(scenario_for(sc, "sigma"))
timed("batch of 8 members, sigma-process: baselines' batch",
      lambda: run_batch(sigma, sigma.plant.from_chained(states), (0.0, 10.0), options, engine="compiled"))
'''


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="labc-bench-numba-") as numba_dir, \
            tempfile.TemporaryDirectory(prefix="labc-bench-refs-") as reference_dir:
        env = {**os.environ, "NUMBA_CACHE_DIR": numba_dir, "LABC_CACHE_DIR": reference_dir}
        print(f"fresh process, empty NUMBA_CACHE_DIR and LABC_CACHE_DIR; {os.cpu_count()} CPUs", flush=True)
        return subprocess.run([sys.executable, "-c", _CHILD], env=env, check=False).returncode


if __name__ == "__main__":
    raise SystemExit(main())
