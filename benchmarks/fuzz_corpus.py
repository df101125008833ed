"""Run the whole corpus of hostile scenario files against the labc command line.

The default test suite runs a sample of 40 cases (tests/test_fuzz.py); this runs every
generator ``--per-kind`` times, slow cases (SymPy time limits) included, and prints the
pass/fail count of each kind, the failures, and the slowest cases::

    python benchmarks/fuzz_corpus.py                 # 20 cases of each of 11 kinds
    python benchmarks/fuzz_corpus.py --per-kind 100 --seed 7 --jobs 4

A case passes when the exit code is one of 0-4 (exactly 2 for bad input), stderr is one
line without a traceback, nothing is written outside the output folder, and it ends within
``--timeout`` seconds (each case in its own process, with a 2 GB address space). Exit
status: 0 when every case passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests import fuzzing  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--per-kind", type=int, default=20, help="cases of each kind (default 20)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the generator (default 1)")
    parser.add_argument("--jobs", type=int, default=2, help="cases run at once (default 2)")
    parser.add_argument("--timeout", type=float, default=fuzzing.CASE_TIMEOUT, help="seconds per case (default 60)")
    parser.add_argument("--kinds", default="", help="comma-separated kinds to run (default: all)")
    args = parser.parse_args(argv)
    cases = fuzzing.corpus(args.seed, args.per_kind)
    if args.kinds:
        wanted = set(args.kinds.split(","))
        unknown = wanted - set(fuzzing.GENERATORS)
        if unknown:
            parser.error(f"unknown kinds {sorted(unknown)}; use {', '.join(fuzzing.GENERATORS)}")
        cases = [c for c in cases if c.kind in wanted]
    start = time.monotonic()
    outcomes = fuzzing.run_cases(cases, jobs=args.jobs, timeout=args.timeout)
    elapsed = time.monotonic() - start
    counts: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for o in outcomes:
        counts[o.case.kind]["passed" if o.passed else "failed"] += 1
        counts[o.case.kind][f"exit {o.returncode}"] += 1
    print(f"{'kind':20s} {'passed':>7s} {'failed':>7s}  exit codes")
    for kind in fuzzing.GENERATORS:
        c = counts.get(kind)
        if not c:
            continue
        codes = ", ".join(f"{k[5:]}: {v}" for k, v in sorted(c.items()) if k.startswith("exit "))
        print(f"{kind:20s} {c['passed']:7d} {c['failed']:7d}  {codes}")
    failed = [o for o in outcomes if not o.passed]
    print(f"total: {len(outcomes) - len(failed)} passed, {len(failed)} failed, {len(outcomes)} cases in "
          f"{elapsed:.0f} s (seed {args.seed}, {args.jobs} at a time)")
    for o in failed:
        print("FAILED", o.describe())
    print("slowest:")
    for o in sorted(outcomes, key=lambda o: -o.seconds)[:5]:
        print(f"  {o.seconds:5.1f} s  [{o.case.kind}] {o.case.name[:60]!r} ({o.case.command}, exit {o.returncode})")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
