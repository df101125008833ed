"""Benchmark: many closed loops one by one (adaptive DOP853) against one batch (RK4).

Run:  python benchmarks/bench_batch.py [--samples 40]

Prints, measured side by side in this run: seconds per closed-loop run for the adaptive
single-run simulator and for the batch simulator at two batch sizes, their ratio, and the
largest difference of the final states between the two on the common sample.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import labc
from labc.analysis.study import batch_options, sample_initial_states, study_settings, variant_loop
from labc.simulate.batch import run_batch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=40, help="runs timed one by one (default 40)")
    parser.add_argument("--batch", type=int, default=1000, help="size of the large batch (default 1000)")
    args = parser.parse_args()

    base = labc.load_scenario("study-positioning")
    settings = study_settings(base)
    horizon = settings.plan_horizon
    duration = 80.0
    states = sample_initial_states(settings, max(args.samples, args.batch), seed=1)

    t0 = time.perf_counter()
    singles = []
    for row in states[: args.samples]:
        data = base.to_dict()
        data.pop("study")
        data.update(duration=duration, initial={"xi": list(row[:3]), "xi_dot": list(row[3:])},
                    plan={"horizon": horizon})
        data["simulation"]["output_step"] = duration  # only the end is compared
        res = labc.simulate(labc.scenario_from_dict(data), engine="python")
        singles.append([res[k][-1] for k in ("xi1", "xi2", "xi3", "xi1_dot", "xi2_dot", "xi3_dot")])
    t_single = (time.perf_counter() - t0) / args.samples

    sc = labc.scenario_from_dict({**base.to_dict(), "duration": duration})
    timings = {}
    for size in (args.samples, args.batch):
        loop = variant_loop(sc, settings, "planned", states[:size])
        t0 = time.perf_counter()
        record = run_batch(loop, states[:size], (0.0, duration), batch_options(sc, settings))
        timings[size] = (time.perf_counter() - t0) / size
        if size == args.samples:
            diff = float(np.max(np.abs(record.final_state - np.array(singles))))

    print(f"planned positioning, {duration:g} s horizon, plan {horizon:g} s")
    print(f"adaptive DOP853, one run at a time : {t_single * 1e3:9.2f} ms per run ({args.samples} runs)")
    for size, t in timings.items():
        print(f"batch RK4 (step {batch_options(sc, settings).step:g} s), {size:5d} runs : {t * 1e3:9.2f} ms per run"
              f"   speed-up x{t_single / t:7.1f}")
    print(f"max |final state difference| batch vs adaptive on the {args.samples} common runs: {diff:.2e}")


if __name__ == "__main__":
    main()
