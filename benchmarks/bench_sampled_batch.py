"""Benchmark: a sampled batch (``run_batch`` with a sample time) against a loop of ``labc.simulate``.

Run:  python benchmarks/bench_sampled_batch.py [--members 200] [--repeats 3] [--engine auto] [--workers 1 2]
      python benchmarks/bench_sampled_batch.py --engine python     # the python sampled engine's members

The members are ``paper-positioning-sampled`` (the digital LABC law, T0 = 0.1 s, 150 s) from
initial states drawn in ``study-positioning``'s ``[study]`` box as
``labc.analysis.study.sample_initial_states`` draws them (seed 0). Each configuration (the
loop of ``labc.simulate`` calls; the batch with each number of workers, and with ``workers``
left to its default) runs in a fresh process, after a warm-up there (imports, Numba's cached kernels); the figures are of the
timed part only: its wall time, and the CPU time of the process tree (the process, and its
pool's processes with their start-up: ``getrusage`` of the process and of its children once
the forkserver, the parent of the pool's processes, has ended and been waited for). Printed: medians over the
repeats, runs per second of wall time, and whether every configuration gave the same
statuses and final states, float for float.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

SCENARIO, BOX = "paper-positioning-sampled", "study-positioning"


def _case(members: int):
    import labc
    from labc.analysis.study import sample_initial_states, study_settings
    from labc.simulate import closed_loop

    sc = labc.load_scenario(SCENARIO)
    states = sample_initial_states(study_settings(labc.load_scenario(BOX)), members, 0)
    loop = closed_loop(sc)
    return sc, states, loop, loop.initial_state(0.0, loop.plant.from_chained(states))


def _member(sc, x: np.ndarray):
    import labc

    data = sc.to_dict()
    data["initial"] = {"xi": list(x[:3]), "xi_dot": list(x[3:])}
    return labc.scenario_from_dict(data, sc.source)


def child(kind: str, members: int, engine: str) -> dict[str, Any]:
    """One configuration in this (fresh) process: ``simulate`` or ``batch-W`` (W workers)."""
    import labc
    from labc.simulate import BatchOptions, run_batch

    sc, states, loop, x0 = _case(members)
    sim = sc.simulation
    span = (0.0, sc.duration)

    def batch(rows: np.ndarray, workers: int | None):
        options = BatchOptions(sample_time=sim.sample_time, on_singularity=sim.on_singularity,
                               divergence_bound=sim.divergence_bound, workers=workers)
        return run_batch(loop, rows, span, options, engine=engine)

    # Warm-up: imports, the kernels from Numba's cache, first calls (in this process only).
    labc.simulate(_member(sc, states[0]), engine=engine)
    batch(x0[:2], 1)
    before = _tree_cpu()
    started = time.perf_counter()
    if kind == "simulate":
        results = [labc.simulate(_member(sc, x), engine=engine) for x in states]
        status = [r.status.value for r in results]
        final = np.array([[r.signals[n][-1] for n in loop.state_names] for r in results])
    else:
        workers = kind.split("-")[1]
        record = batch(x0, None if workers == "default" else int(workers))
        status, final = list(record.status), record.final_state
    wall = time.perf_counter() - started
    _stop_forkserver()  # its pool processes' CPU reaches this process's children's rusage once it is reaped
    cpu = _tree_cpu() - before
    digest = hashlib.sha256(json.dumps(status).encode() + np.ascontiguousarray(final).tobytes()).hexdigest()[:16]
    return {"wall": wall, "cpu": cpu, "digest": digest}


def _tree_cpu() -> float:
    """CPU seconds of this process and of its children that ended (and were waited for)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _stop_forkserver() -> None:
    """End and wait for multiprocessing's forkserver (the parent of a pool's processes), if it runs."""
    from multiprocessing import forkserver

    stop = getattr(getattr(forkserver, "_forkserver", None), "_stop", None)
    if stop is not None:
        stop()


def measure(kind: str, members: int, engine: str) -> dict[str, Any]:
    """``child`` in a fresh process."""
    out = subprocess.run([sys.executable, __file__, "--child", kind, "--members", str(members), "--engine", engine],
                         check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=200, help="initial states (default 200)")
    parser.add_argument("--repeats", type=int, default=3, help="fresh processes per configuration (default 3)")
    parser.add_argument("--engine", default="auto", choices=("auto", "python", "compiled"))
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="pool sizes (default 1 2)")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child is not None:
        print(json.dumps(child(args.child, args.members, args.engine)))
        return
    kinds = ["simulate", *[f"batch-{w}" for w in args.workers], "batch-default"]
    runs: dict[str, list[dict[str, Any]]] = {k: [] for k in kinds}
    for _ in range(args.repeats):
        for kind in kinds:  # the configurations take turns: others' load falls on all alike
            runs[kind].append(measure(kind, args.members, args.engine))
    print(f"{args.members} members of {SCENARIO} (initial states from {BOX}'s box, seed 0), engine {args.engine!r}, "
          f"medians of {args.repeats} fresh processes")
    print(f"{'configuration':<32}{'wall, s':>10}{'CPU, s':>10}{'runs/s (wall)':>16}")
    for kind in kinds:
        wall = statistics.median(r["wall"] for r in runs[kind])
        cpu = statistics.median(r["cpu"] for r in runs[kind])
        name = "loop of labc.simulate" if kind == "simulate" else f"run_batch, workers={kind.split('-')[1]}"
        name = name.replace("workers=default", "workers not given")
        print(f"{name:<32}{wall:>10.3f}{cpu:>10.3f}{args.members / wall:>16.1f}")
    digests = {r["digest"] for rs in runs.values() for r in rs}
    print("same statuses and final states everywhere:", "yes" if len(digests) == 1 else f"NO ({sorted(digests)})")


if __name__ == "__main__":
    main()
