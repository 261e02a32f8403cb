"""What the study's full grid would cost: a seeded sample of its readings, each timed at the full grid's
trials per cell, and the whole grid's time on ``--workers`` cores extrapolated from their mean.

The full grid is 720 readings at 200 trials per cell (``mosaic-drake study --grid full``); running it
takes the better part of an hour on 2 cores, so this times a sample in one process, one reading after
another (the study runs one reading per worker, so W workers take about 720·mean/W), and prints each
reading's time beside it. The batched engine's path is ``MOSAIC_DRAKE_KERNEL`` (default here: ``auto``).

Usage: ``python benchmarks/bench_full_grid.py [--sample 6] [--trials 200] [--workers 2] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import os
import random
import time


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sample", type=int, default=6, help="how many readings to time")
    parser.add_argument("--trials", type=int, default=200, help="trials per cell (the full grid's: 200)")
    parser.add_argument("--workers", type=int, default=2, help="the cores to extrapolate to")
    parser.add_argument("--seed", type=int, default=0, help="which readings the sample draws")
    args = parser.parse_args()
    os.environ.setdefault("MOSAIC_DRAKE_KERNEL", "auto")
    from mosaic_drake.experiments.study import StudySettings, grid, run_reading

    readings = grid("full")
    sample = random.Random(args.seed).sample(readings, args.sample)
    run_reading(sample[0], StudySettings(trials=1, duration=1.0))  # imports, numba's cache
    times = []
    for reading in sample:
        start = time.perf_counter()
        run_reading(reading, StudySettings(trials=args.trials))
        times.append(time.perf_counter() - start)
        print(f"{times[-1]:7.2f} s  {reading}")
    mean = sum(times) / len(times)
    print(f"mean {mean:.2f} s per reading at {args.trials} trials per cell, one process; the {len(readings)} "
          f"readings on {args.workers} workers: about {len(readings) * mean / args.workers / 60:.0f} min")


if __name__ == "__main__":
    main()
