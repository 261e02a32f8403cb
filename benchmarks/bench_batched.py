"""Fig. 8 workload on the batched MOSAIC prototype (issue 10; see benchmarks/batched_prototype.py).

7 R x {alone, imitating} x ``--trials`` seeds (default 50: 700 trials), learners from (π/12, 0, 0, 0),
30 s. An imitating learner's prior is the LOG λ_obs (``observe(...).log_lam``, finite) of the
R = 0.001, θ1 = π/6, seed-0 teacher observed with that learner's own modules (torque cost R).

Prints BatchedMosaic's time on 1 process, the numpy baseline's, their ratio, BatchedMosaic on 2
processes (fork, half the trials each), whether the engines agree bitwise, and per-cell success /
stays counts of both engines' batched runs. ``--reference`` also runs the per-trial engine
(``SwingUpRunner``, Drake's RandomSource noise: the same statistics, not the same noise draws) for the
same cells and seeds and prints its counts beside them.

Usage (from the repository root)::

    .venv/bin/python benchmarks/bench_batched.py [--trials 50] [--repeats 3] [--reference]
"""

import argparse
import multiprocessing as mp
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from batched_prototype import (  # noqa: E402
    LEARNER_X0, R_VALUES, make_spec, modules_at, numpy_baseline, observation_at, run_batched)

_SPEC = None  # set before forking, inherited by the workers
_REF = {}


def fig8_trials(seeds):
    """Trial j: R_VALUES[c], prior p (0 alone, 1 imitating: table c), seed s, ordered (c, p, s)."""
    return [dict(modules=modules_at(R), x0=LEARNER_X0, seed=s, prior=(c if p else None))
            for c, R in enumerate(R_VALUES) for p in (0, 1) for s in seeds]


def _half(idx):
    return run_batched(_SPEC.subset(idx))


def two_procs():
    halves = np.array_split(np.arange(_SPEC.N), 2)
    with mp.get_context("fork").Pool(2) as pool:
        parts = pool.map(_half, halves)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if parts[0][k] is not None}


def _reference_cell(args):
    """Per-trial engine: (successes, stays, seconds) of one cell over its seeds."""
    from mosaic_drake import SwingUpConfig, SwingUpRunner

    c, p, seeds = args
    R = R_VALUES[c]
    prior = observation_at(R).prior_trajectory() if p else None
    runner = SwingUpRunner(SwingUpConfig(R=R, initial_state=list(LEARNER_X0)), modules_at(R), prior=prior)
    t = time.perf_counter()
    succ = stays = 0
    for s in seeds:
        res = runner.run(seed=s)
        succ += res.success
        stays += res.stays
    return int(succ), int(stays), time.perf_counter() - t


def main():
    global _SPEC
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=50, help="seeds per cell (default 50: 700 trials)")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved timing repetitions (best is reported)")
    ap.add_argument("--reference", action="store_true", help="also run the per-trial engine (SwingUpRunner)")
    ap.add_argument("--workers", type=int, default=2, help="processes for the --reference runs")
    args = ap.parse_args()
    seeds = list(range(args.trials))
    t = time.perf_counter()
    tables = [observation_at(R).log_lam for R in R_VALUES]
    assert all(np.all(np.isfinite(tb)) for tb in tables)
    _SPEC = make_spec(fig8_trials(seeds), tables)
    N = _SPEC.N
    print(f"{N} trials; teacher + 7 observations + modules: {time.perf_counter() - t:.1f} s")

    # Interleaved repetitions (the prototype saw a slow mode in back-to-back runs of one engine).
    T = {"drake": [], "numpy": [], "drake2": []}
    out = {}
    for _ in range(args.repeats):
        for key, f in (("drake", lambda: run_batched(_SPEC)), ("numpy", lambda: numpy_baseline(_SPEC)),
                       ("drake2", two_procs)):
            t = time.perf_counter()
            out[key] = f()
            T[key].append(time.perf_counter() - t)
    r, b, r2 = out["drake"], out["numpy"], out["drake2"]
    print("all times [s]:", {k: [round(v, 3) for v in vs] for k, vs in T.items()})
    t_d, t_n, t_2 = min(T["drake"]), min(T["numpy"]), min(T["drake2"])
    print(f"BatchedMosaic, {N} trials, 1 process: {t_d:.3f} s")
    print(f"numpy baseline, {N} trials, 1 process: {t_n:.3f} s")
    print(f"ratio BatchedMosaic / numpy: {t_d / t_n:.3f}")
    print(f"BatchedMosaic, 2 processes (fork, {N // 2} each): {t_2:.3f} s")
    keys = ("final_state", "first_tick", "run_at_end", "peak_torque", "fail_tick")
    eq = lambda a, c: all(np.array_equal(a[k], c[k]) for k in keys)
    print("bitwise: numpy == BatchedMosaic:", eq(r, b), "; 2 processes == 1 process:", eq(r, r2))
    print(f"failed trials: BatchedMosaic {int(r['failed'].sum())}, numpy {int(b['failed'].sum())}")

    ref = {}
    if args.reference:
        cells = [(c, p, seeds) for c in range(len(R_VALUES)) for p in (0, 1)]
        for c in range(len(R_VALUES)):
            observation_at(R_VALUES[c])  # computed before forking
        t = time.perf_counter()
        with mp.get_context("fork").Pool(args.workers) as pool:
            for (c, p, _), res in zip(cells, pool.map(_reference_cell, cells, chunksize=1)):
                ref[c, p] = res
        print(f"per-trial engine (SwingUpRunner), {N} trials on {args.workers} processes: "
              f"{time.perf_counter() - t:.1f} s")

    n = args.trials
    head = f"cell: success/{n} (stays/{n}) -- BatchedMosaic | numpy baseline"
    print(head + (" | per-trial engine" if ref else ""))
    for c, R in enumerate(R_VALUES):
        for p in (0, 1):
            s = slice((2 * c + p) * n, (2 * c + p + 1) * n)
            line = (f"  R={R:<7} {'log prior' if p else 'alone    '}: "
                    f"{int(r['success'][s].sum()):3d} ({int(r['stays'][s].sum()):3d}) | "
                    f"{int(b['success'][s].sum()):3d} ({int(b['stays'][s].sum()):3d})")
            if ref:
                line += f" | {ref[c, p][0]:3d} ({ref[c, p][1]:3d})"
            print(line)


if __name__ == "__main__":
    main()
