"""Benchmark: the batch engine's prediction of the zeros of D, member by member against all at once.

Run:  python benchmarks/bench_batch_zeros.py [--samples 1000] [--timed 100]

For each variant of ``study-positioning`` (and a tracking batch of ``paper-tracking``),
measured side by side in this run: seconds for the zeros of ``--timed`` members one by
one (``denominator_trajectory(...).zeros()``, scaled to ``--samples`` members), seconds
for all ``--samples`` members at once (``denominator_trajectories(...).zeros()``, what
``run_batch`` calls), their ratio, and whether the timed members' zeros are identical.
The Numba kernels are compiled (or loaded from the disk cache) before timing.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import labc
from labc.analysis.study import sample_initial_states, study_settings, variant_loop
from labc.simulate.loop import ClosedLoop


def _same(a, b) -> bool:
    return len(a) == len(b) and all(repr(x) == repr(y) for x, y in zip(a, b))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=1000, help="members of the batched prediction (default 1000)")
    parser.add_argument("--timed", type=int, default=100, help="members timed one by one (default 100)")
    args = parser.parse_args()

    scenario = labc.load_scenario("study-positioning")
    settings = study_settings(scenario)
    states = sample_initial_states(settings, args.samples, seed=0)
    loops = {v: (variant_loop(scenario, settings, v, states), scenario.duration) for v in settings.variants}
    tracking = labc.load_scenario("paper-tracking")
    rng = np.random.default_rng(0)
    spread = np.array([2.0, 0.5, 0.5, 0.5, 0.1, 0.1])
    tracked = np.array([40.0, 0, 0, 0, 0, 0]) + rng.normal(size=(args.samples, 6)) * spread
    loops["tracking"] = (ClosedLoop(tracking.build_plant(), tracking.build_controller(), tracking.references(),
                                    "tracking"), tracking.duration)
    initial = {v: loop.plant.from_chained(states) for v, (loop, _) in loops.items() if v != "tracking"}
    initial["tracking"] = loops["tracking"][0].plant.from_chained(tracked)

    warm = loops["paper"][0]
    warm.controller.denominator_trajectories(warm.references, 0.0, warm.controller_state(initial["paper"][:2]),
                                             1.0).zeros()  # compile or load the kernels

    print(f"zeros of D for {args.samples} members ({args.timed} timed one by one, scaled)")
    print(f"{'variant':>9} | {'one by one (s)':>14} | {'batched (s)':>11} | {'ratio':>6} | identical")
    for name, (loop, duration) in loops.items():
        c, x0 = loop.controller, loop.controller_state(initial[name])
        start = time.perf_counter()
        single = [c.denominator_trajectory(loop.references.member(i), 0.0, x0[i], duration).zeros()
                  for i in range(args.timed)]
        t_single = (time.perf_counter() - start) * args.samples / args.timed
        start = time.perf_counter()
        batched = c.denominator_trajectories(loop.references, 0.0, x0, duration).zeros()
        t_batched = time.perf_counter() - start
        same = all(_same(a, b) for a, b in zip(single, batched))
        print(f"{name:>9} | {t_single:14.2f} | {t_batched:11.3f} | {t_single / t_batched:6.1f} | {same}")


if __name__ == "__main__":
    main()
