"""Stage-1 measurement of the compiled (numba) tick on the Fig. 8 workload, in one process.

Times, alternating and best of ``--repeats``, on the benchmark's "700 trials" (``workload(50)``):

* (a) the batched engine on its numpy path (``MOSAIC_DRAKE_KERNEL=numpy``, :func:`run_batch`);
* (b) :func:`bench_batched.numpy_sweep`, the numpy script of the same method;
* (c) the batched engine on its compiled path (``MOSAIC_DRAKE_KERNEL=compiled``);
* (d) the same compiled kernels stepped by a plain loop with the same RK3, without Drake (a lower bound
  for any design that keeps this tick and these derivatives);

and, in fresh subprocesses, numba's import time and the compiled path's first-call time cold (an empty
numba cache directory) and warm (the cache that the first one wrote). It also reports which of
:mod:`mosaic_drake.core.tick`'s array functions numba compiles unchanged.

Usage: ``chrt -f 50 python benchmarks/proto_numba.py [--trials 50] [--repeats 3]``.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_batched import best, numpy_sweep, workload  # noqa: E402

from mosaic_drake.experiments.batch import run_batch  # noqa: E402

FIRST_CALL = """
import time
start = time.perf_counter()
import numba
imported = time.perf_counter()
import math
from mosaic_drake.experiments.batch import run_batch
from mosaic_drake.systems.batched import BatchTrial
from mosaic_drake import plant_spec
loaded = time.perf_counter()
trial = BatchTrial(modules=tuple(plant_spec("acrobot").modules(0.002)), x0=(math.pi / 12, 0, 0, 0), seed=0)
begin = time.perf_counter()
run_batch([trial], [], plant="acrobot", duration=0.02)
print(imported - start, time.perf_counter() - begin)
"""


def first_call(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, MOSAIC_DRAKE_KERNEL="compiled")
    out = subprocess.run([sys.executable, "-c", FIRST_CALL], env=env, capture_output=True, text=True, check=True)
    return [float(v) for v in out.stdout.split()]


def unchanged():
    """Which tick.py array functions numba compiles from their code as they stand, with their numpy
    primitives (``_min0``, ``_max0``, ``_per_input``) compiled as they stand too."""
    import numba

    from mosaic_drake.core import tick

    rng = np.random.default_rng(0)
    E, c = rng.random((4, 5)), np.full(5, 0.5)
    calls = {"squared_errors": (rng.random((4, 4, 5)),), "brief_average": (E, E, c), "logits": (E, c, np.log(E)),
             "softmax": (E,), "log_softmax": (E,), "mixed_torque": (E, E), "clip_torque": (E[0], c)}
    namespace = dict(vars(tick))
    for helper in ("_ordered_sum", "_min0", "_max0", "_per_input"):  # the numpy primitives as they are
        namespace[helper] = numba.njit(types.FunctionType(getattr(tick, helper).__code__, namespace))
    report = {}
    for name, args in calls.items():
        fn = getattr(tick, name)
        try:
            numba.njit(types.FunctionType(fn.__code__, namespace, name, fn.__defaults__))(*args)
            report[name] = "compiles"
        except Exception as error:  # numba's typing errors
            lines = [line.strip() for line in str(error).splitlines() if ">>>" in line or "Untyped" in line]
            report[name] = f"does not compile: {lines[0][:110] if lines else str(error)[:110]}"
    return report


def without_drake(batch, tables, duration=30.0, dt=0.01):
    """(d) The compiled path's kernels driven by a plain loop with the same fixed-step RK3 (Drake's
    tableau) instead of Drake's Simulator and its Python callbacks: what the kernels cost alone (no
    failure freezing of the state; the Fig. 8 trials do not fail)."""
    from mosaic_drake import plant_spec
    from mosaic_drake.experiments.config import SuccessRegion
    from mosaic_drake.systems.batched import BatchedMosaic

    ticks = int(round(duration / dt))
    system = BatchedMosaic(batch, tables, plant=plant_spec("acrobot"), success=SuccessRegion(), dt=dt,
                           ticks=ticks, kernel="compiled")
    core = system.core
    S, S_new = core.initial(), np.empty((core.F, len(batch)))
    x = system.spec.x0.copy()
    k1, k2, k3 = (np.empty_like(x) for _ in range(3))
    for k in range(ticks):
        x, _ = core.tick(k, x, S, S_new)
        S, S_new = S_new, S
        core.derivative_into(x, S, k1)
        core.derivative_into(x + 0.5 * dt * k1, S, k2)
        core.derivative_into(x - dt * k1 + 2.0 * dt * k2, S, k3)
        x = x + dt / 6.0 * (k1 + 4.0 * k2 + k3)
    return core.final(x, S)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        cold = first_call(cache)
        warm = first_call(cache)
    print(f"numba import: {cold[0]:.2f} s; compiled path's first call (1 trial, 2 ticks): cold cache "
          f"{cold[1]:.2f} s, warm cache {warm[1]:.2f} s")
    cells, batch, tables = workload(args.trials)

    def engine(kernel):
        os.environ["MOSAIC_DRAKE_KERNEL"] = kernel
        try:
            return run_batch(batch, tables, plant="acrobot")
        finally:
            del os.environ["MOSAIC_DRAKE_KERNEL"]

    engine("compiled")  # compiled (or loaded from the cache) before the timings
    without_drake(batch[:2], tables, duration=0.05)
    times = {"numpy engine": [], "numpy script": [], "compiled engine": [], "kernels, no Drake": []}
    outcomes = {}
    for _ in range(args.repeats):
        for label, fn in (("numpy engine", lambda: engine("numpy")), ("numpy script", lambda: numpy_sweep(batch, tables)),
                          ("compiled engine", lambda: engine("compiled")),
                          ("kernels, no Drake", lambda: without_drake(batch, tables))):
            t, outcomes[label] = best(1, fn)
            times[label].append(t)
    script = min(times["numpy script"])
    for label, ts in times.items():
        print(f"{label:16s} {len(batch)} trials: best {min(ts):6.2f} s of {', '.join(f'{t:.2f}' for t in ts)}"
              f"   ratio to the numpy script {min(ts) / script:5.2f}")
    a, c = outcomes["numpy engine"], outcomes["compiled engine"]
    gap = max(float(np.abs(np.subtract(x.final_state, y.final_state)).max()) for x, y in zip(a, c))
    print(f"successes: numpy engine {sum(r.success for r in a)}, compiled {sum(r.success for r in c)}, "
          f"script {int(outcomes['numpy script'][0].sum())}, no-Drake loop {int((outcomes['kernels, no Drake']['first_tick'] >= 0).sum())}; stays: {sum(r.stays for r in a)}, "
          f"{sum(r.stays for r in c)}, {int(outcomes['numpy script'][1].sum())}; "
          f"trials with identical results {sum(x == y for x, y in zip(a, c))}/{len(a)}, largest final-state gap {gap:.3g}")
    for name, verdict in unchanged().items():
        print(f"core.tick.{name} under njit, unchanged: {verdict}")


if __name__ == "__main__":
    main()
