"""How the Fig. 8 sweep's cost grows with the number of trials, on 1 and on 2 workers.

Runs ``mosaic-drake sweep --no-progress --trials T --workers W`` end to end from the shell (start-up,
the teacher, the 7 observations and 14·T trials of 30 s) for each T and W, under ``/usr/bin/time``, and
prints the wall time, the cost per trial-tick after the fixed start-up (the 1-trial-per-cell run's time),
the cost relative to the smallest T, and the largest resident set of any one process (the batches are
streamed, so it should not grow with T). The batched engine's path is ``MOSAIC_DRAKE_KERNEL`` (default
here: ``auto``, the compiled path where numba imports).

Usage: ``python benchmarks/bench_scale.py [--trials 50 500 5000] [--workers 1 2] [--kernel auto]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

TICKS = 3000  # 30 s at dt = 0.01 s


def run(trials: int, workers: int, kernel: str, out: str) -> tuple[float, float]:
    """(wall s, largest resident set of one process [MB]) of one sweep."""
    env = dict(os.environ, MOSAIC_DRAKE_KERNEL=kernel)
    command = ["/usr/bin/time", "-f", "%e %M", sys.executable, "-m", "mosaic_drake", "sweep", "--no-progress",
               "--trials", str(trials), "--workers", str(workers), "--out", out]
    start = time.perf_counter()
    proc = subprocess.run(command, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"sweep --trials {trials} --workers {workers} failed:\n{proc.stderr}")
    _, rss_kb = proc.stderr.strip().splitlines()[-1].split()
    return wall, int(rss_kb) / 1024


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, nargs="+", default=[50, 500, 5000], help="trials per cell")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--kernel", default="auto", help="MOSAIC_DRAKE_KERNEL for the sweeps")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        run(1, 1, args.kernel, os.path.join(scratch, "warm"))  # numba's cache, the page cache
        print(f"{'trials':>8} {'workers':>7} {'wall [s]':>9} {'per trial-tick [µs]':>20} {'vs smallest':>11} "
              f"{'largest RSS [MB]':>16}")
        for workers in args.workers:
            fixed, _ = run(1, workers, args.kernel, os.path.join(scratch, f"fixed{workers}"))
            first = None
            for trials in args.trials:
                wall, rss = run(trials, workers, args.kernel, os.path.join(scratch, f"t{trials}w{workers}"))
                n = 14 * trials
                per = (wall - fixed) / (n * TICKS) * 1e6
                first = first or per
                print(f"{n:8d} {workers:7d} {wall:9.2f} {per:20.3f} {per / first:11.2f} {rss:16.0f}")
            print(f"(start-up on {workers} worker(s), the 14-trial sweep: {fixed:.2f} s)")


if __name__ == "__main__":
    main()
