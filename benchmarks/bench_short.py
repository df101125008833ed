"""Benchmark: wall and CPU time of a short ``labc`` command, each run a fresh process.

Run:  python benchmarks/bench_short.py [--repeats 5] [--before SRC] -- \
          run paper-tracking --no-figures --out /tmp/r --force

Runs ``python -m labc ARGS`` once to warm the caches (Numba's kernels, labc's reference
cache), then ``--repeats`` times, and prints the median wall time and the median CPU time
(user + system, of the process and its children). With ``--before SRC`` (the ``src`` folder
of another labc checkout, e.g. ``git archive <commit> src | tar -x -C /tmp/labc-before``)
it runs that labc too, the two interleaved so that both see the same load on the machine.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time


def once(args: list[str], env: dict[str, str]) -> tuple[float, float]:
    """(wall, CPU) seconds of one ``python -m labc ARGS`` in a new process."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "labc", *args], env=env, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, check=False)
    t1 = time.perf_counter()
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return t1 - t0, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--before", default=None, help="src folder of another labc to compare with")
    parser.add_argument("args", nargs=argparse.REMAINDER, help="the labc command line (after --)")
    opts = parser.parse_args()
    args = opts.args[1:] if opts.args[:1] == ["--"] else opts.args
    envs = {"this labc": dict(os.environ)}
    if opts.before:
        envs = {"before": {**os.environ, "PYTHONPATH": opts.before}, **envs}
    runs: dict[str, list[tuple[float, float]]] = {name: [] for name in envs}
    for env in envs.values():
        once(args, env)  # warm-up: caches filled
    for _ in range(opts.repeats):
        for name, env in envs.items():
            runs[name].append(once(args, env))
    print(f"python -m labc {' '.join(args)}: median of {opts.repeats}, warm caches, load {os.getloadavg()[0]:.1f}")
    for name, values in runs.items():
        walls = " ".join(f"{w:.2f}" for w, _ in values)
        print(f"  {name:10s} wall {statistics.median(w for w, _ in values):.2f} s, "
              f"CPU {statistics.median(c for _, c in values):.2f} s  (walls {walls})")


if __name__ == "__main__":
    main()
