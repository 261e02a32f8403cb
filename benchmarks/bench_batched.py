"""Speed of the Fig. 8 sweep on the batched engine, against a numpy script of the same method.

Prints, in one run:

* ``mosaic-drake sweep`` end to end from the shell (start-up, the teacher, the 7 observations, 700
  trials of 30 s on 2 workers), the issue's figure;
* the batched engine (:func:`mosaic_drake.experiments.batch.run_batch`) on the same 700 trials in this
  process, one core, on each of its paths: numpy (the reference) and, where numba imports, compiled
  (``MOSAIC_DRAKE_KERNEL``);
* :func:`numpy_sweep`, the fair baseline a user would write: the same method (ticks, the midpoint
  prediction with the previous torque, N(0, dt) noise per tick, the log prior, fixed-step RK3) as one
  numpy array program over all 700 trials, with broadcasting and ``einsum``, no Drake;
* the ratios engine / numpy script for both paths and the success counts per cell.

The timings alternate (numpy engine, compiled engine, script) and each is the best of ``--repeats``.

Usage: ``python benchmarks/bench_batched.py [--trials 50] [--repeats 3] [--no-cli]``.
"""

import argparse
import math
import os
import subprocess
import sys
import time

import numpy as np

from mosaic_drake import ObserveConfig, SwingUpConfig, SwingUpRunner, Teacher, observe, plant_spec
from mosaic_drake.experiments.batch import run_batch
from mosaic_drake.experiments.config import PAPER_R_VALUES
from mosaic_drake.systems import compiled
from mosaic_drake.systems.batched import BatchTrial

DT, DURATION = 0.01, 30.0
X0 = (math.pi / 12, 0.0, 0.0, 0.0)


def workload(trials: int):
    """The Fig. 8 trials: 7 R × {alone, imitating} × ``trials`` seeds, and the 7 log-prior tables."""
    acrobot = plant_spec("acrobot")
    modules = {R: tuple(acrobot.modules(R)) for R in PAPER_R_VALUES}
    teacher = Teacher.from_result(SwingUpRunner(SwingUpConfig(R=0.001)).run(seed=0))
    tables = [observe(teacher, config=ObserveConfig(R=R), modules=modules[R]).log_lam for R in PAPER_R_VALUES]
    cells = [(i, R, imitation) for i, R in enumerate(PAPER_R_VALUES) for imitation in (False, True)]
    batch = [BatchTrial(modules=modules[R], x0=X0, seed=s, prior=i if imitation else None)
             for i, R, imitation in cells for s in range(trials)]
    return cells, batch, tables


def numpy_sweep(batch, tables, dt=DT, duration=DURATION):
    """The same method as a plain numpy program over all trials; returns (success, stays) per trial."""
    acrobot = plant_spec("acrobot")
    f = acrobot.derivative
    N, n = len(batch), len(batch[0].modules)
    xi = np.array([[m.x for m in t.modules] for t in batch])            # (N, n, 4)
    A = np.array([[m.A for m in t.modules] for t in batch])             # (N, n, 4, 4)
    B = np.array([[m.B[:, 0] for m in t.modules] for t in batch])       # (N, n, 4)
    c = np.array([[m.c for m in t.modules] for t in batch])
    K = np.array([[m.K[0] for m in t.modules] for t in batch])
    log_prior = np.zeros((N, max(len(p) for p in tables), n))
    for j, t in enumerate(batch):
        if t.prior is not None:
            p = tables[t.prior]
            log_prior[j, :len(p)], log_prior[j, len(p):] = p, p[-1]
    ticks = int(round(duration / dt))
    noise = np.stack([math.sqrt(dt) * np.random.default_rng(t.seed).standard_normal(ticks + 1) for t in batch], 1)
    wrap = lambda d: np.concatenate([np.pi - np.mod(np.pi - d[..., :2], 2 * np.pi), d[..., 2:]], -1)
    x = np.array([t.x0 for t in batch], dtype=float)                     # (N, 4)
    x_prev = x - dt * f(x.T, np.zeros((1, N))).T
    u_prev = np.zeros(N)
    first, run, T = np.full(N, -1), np.zeros(N, dtype=int), len(log_prior[0])

    def inside(x):
        return ((np.abs(wrap(x - acrobot.goal)[:, :2]) < 0.3).all(1) & (np.abs(x[:, 2:]) < 1.5).all(1))

    for k in range(ticks + 1):
        ins = inside(x)
        first = np.where(ins & (first < 0), k, first)
        run = np.where(ins, run + 1, 0)
        if k == ticks:
            break
        xdot = (x - x_prev) / dt
        d = wrap(0.5 * (x + x_prev)[:, None, :] - xi)
        r = c + np.einsum("Nnij,Nnj->Nni", A, d) + B * u_prev[:, None, None] - xdot[:, None, :]
        logits = log_prior[:, min(k, T - 1)] - (r * r).sum(-1) / 2.0
        lam = np.exp(logits - logits.max(1, keepdims=True))
        lam /= lam.sum(1, keepdims=True)
        u = -(lam * np.einsum("Nnj,Nnj->Nn", K, wrap(x[:, None, :] - xi))).sum(1)
        applied = (u + noise[k])[None, :]
        x_prev, u_prev = x, u
        k1 = f(x.T, applied)                                            # fixed-step RK3 (Drake's tableau)
        k2 = f(x.T + 0.5 * dt * k1, applied)
        k3 = f(x.T - dt * k1 + 2 * dt * k2, applied)
        x = (x.T + dt / 6 * (k1 + 4 * k2 + k3)).T
    return first >= 0, run >= int(round(3.0 / dt))


def best(repeats, fn):
    times, value = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - start)
    return min(times), value


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-cli", action="store_true", help="skip the end-to-end command")
    args = parser.parse_args()
    if not args.no_cli:
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "mosaic_drake", "sweep", "--no-progress", "--trials",
                               str(args.trials), "--workers", "2", "--out", "/tmp/bench_batched_sweep"],
                              capture_output=True, text=True)
        wall = time.perf_counter() - start
        assert proc.returncode == 0, proc.stderr
        print(f"mosaic-drake sweep ({14 * args.trials} trials, 2 workers), end to end: {wall:6.2f} s")
    cells, batch, tables = workload(args.trials)
    kernels = ["numpy"] + (["compiled"] if compiled.available() else [])

    def engine(kernel):
        os.environ[compiled.KERNEL_VARIABLE] = kernel
        try:
            return run_batch(batch, tables, plant="acrobot")
        finally:
            del os.environ[compiled.KERNEL_VARIABLE]

    if "compiled" in kernels:
        engine("compiled")  # compiled, or loaded from numba's cache, before the timings
    times, results = {k: [] for k in kernels + ["script"]}, {}
    for _ in range(args.repeats):
        for kernel in kernels:
            t, results[kernel] = best(1, lambda: engine(kernel))
            times[kernel].append(t)
        t, results["script"] = best(1, lambda: numpy_sweep(batch, tables))
        times["script"].append(t)
    baseline = min(times["script"])
    for kernel in kernels:
        print(f"batched engine ({kernel + ')':9s} {len(batch)} trials, 1 process: {min(times[kernel]):6.2f} s")
    print(f"numpy script of the same method, 1 process:      {baseline:6.2f} s")
    for kernel in kernels:
        print(f"ratio engine ({kernel}) / numpy script:{' ' * (12 - len(kernel))}{min(times[kernel]) / baseline:6.2f}")
    success, stays = results["script"]
    print(f"{'R':>8} {'imitation':>9}  " + "  ".join(f"{k:>8} success (stays)" for k in kernels)
          + "   script success (stays)")
    for c, (i, R, imitation) in enumerate(cells):
        part = slice(c * args.trials, (c + 1) * args.trials)
        line = f"{R:8g} {str(imitation):>9}  "
        for kernel in kernels:
            ours = results[kernel][part]
            line += f"{sum(r.success for r in ours):16d} ({sum(r.stays for r in ours):3d})  "
        print(line + f"{int(success[part].sum()):16d} ({int(stays[part].sum()):3d})")


if __name__ == "__main__":
    main()
