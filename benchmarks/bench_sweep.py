"""Speed of the Fig. 8 sweep.

Runs the sweep with 1 worker and with ``--workers`` (default 2) and prints the wall time, the cost per
trial (30 s simulated each) and the scaling. The default grid is the paper's (7 R × 2 conditions ×
``--trials``); ``--trials 50`` is the full 700-trial sweep (about a minute and a half in all here).
Usage: ``python benchmarks/bench_sweep.py [--trials 10] [--workers 2]``.
"""

from __future__ import annotations

import argparse
import time

from mosaic_drake.experiments.sweep import SweepConfig, run_sweep


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    timings = {}
    for workers in sorted({1, args.workers}):
        config = SweepConfig(trials=args.trials, workers=workers)
        start = time.perf_counter()
        result = run_sweep(config, progress=False)
        timings[workers] = time.perf_counter() - start
        n = len(result.trials)
        failed = sum(t.error is not None for t in result.trials)
        print(f"{workers} worker(s): {n} trials x {config.duration:g} s in {timings[workers]:6.1f} s "
              f"= {timings[workers] / n * 1e3:5.1f} ms per trial ({failed} failed trials)")
    if len(timings) > 1:
        print(f"scaling 1 -> {args.workers} workers: {timings[1] / timings[args.workers]:.2f}x")


if __name__ == "__main__":
    main()
