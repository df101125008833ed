"""Benchmark: rest-to-rest plans of the study's initial states, member by member against batched.

Run:  python benchmarks/bench_plan.py [--samples 1000] [--repeat 5] [--single 100]

Measured side by side in this run, on ``--samples`` states of ``study-positioning`` (its
plan horizon), the median over ``--repeat`` runs of:

* ``per-member``: the former planner, a Python loop over the members with numpy.polynomial
  (the reference copy kept in ``tests/test_planner_batch.py``);
* ``batched``: ``plan_rest_to_rest`` on all members at once (what the study calls);
* ``batches of one``: ``plan_rest_to_rest`` called on ``--single`` members one at a time,
  scaled to ``--samples`` (the per-call cost of a single scenario's plan);

with the ratio to ``per-member``, and whether the plans are bit-for-bit identical.
The machine may be shared: only the ratios of one run are meaningful.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for tests.test_planner_batch

from labc.analysis.study import sample_initial_states, study_settings  # noqa: E402
from labc.references.planner import plan_rest_to_rest  # noqa: E402
from labc.scenario import load_scenario  # noqa: E402
from tests.test_planner_batch import outcome, reference_plan, same_bits  # noqa: E402


def _median_seconds(fn: Callable[[], Any], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=1000, help="members (default 1000, as the study)")
    parser.add_argument("--repeat", type=int, default=5, help="runs per timing, the median is shown (default 5)")
    parser.add_argument("--single", type=int, default=100, help="members timed as batches of one (default 100)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    settings = study_settings(load_scenario("study-positioning"))
    states = sample_initial_states(settings, args.samples, args.seed)
    xi, xi_dot, T = states[:, :3], states[:, 3:], settings.plan_horizon

    plan_rest_to_rest(xi[:2], xi_dot[:2], T)  # warm up
    t_ref = _median_seconds(lambda: reference_plan(xi, xi_dot, T), args.repeat)
    t_batch = _median_seconds(lambda: plan_rest_to_rest(xi, xi_dot, T), args.repeat)
    n1 = min(args.single, args.samples)
    t_one = _median_seconds(lambda: [plan_rest_to_rest(xi[i], xi_dot[i], T) for i in range(n1)],
                            args.repeat) * args.samples / n1

    want, got = reference_plan(xi, xi_dot, T), outcome(plan_rest_to_rest, xi, xi_dot, T)
    identical = all(same_bits(got[k], want[k]) for k in ("xi1", "xi2", "xi3", "excursion", "epsilon"))
    ones = [outcome(plan_rest_to_rest, xi[i], xi_dot[i], T) for i in range(n1)]
    identical_one = all(same_bits(o["epsilon"], want["epsilon"][i])
                        and same_bits(o["xi2"], want["xi2"][i, : o["xi2"].shape[-1]])
                        and not np.any(want["xi2"][i, o["xi2"].shape[-1]:]) for i, o in enumerate(ones))

    print(f"rest-to-rest plans of {args.samples} study-positioning states (T = {T:g} s), "
          f"median of {args.repeat} runs")
    print(f"{'path':>15} | {'seconds':>8} | {'per member':>10} | {'speed-up':>8} | identical")
    for name, t, same in (("per-member", t_ref, True), ("batched", t_batch, identical),
                          ("batches of one", t_one, identical_one)):
        print(f"{name:>15} | {t:8.4f} | {t / args.samples * 1e6:8.1f}us | {t_ref / t:7.1f}x | {same}")


if __name__ == "__main__":
    main()
