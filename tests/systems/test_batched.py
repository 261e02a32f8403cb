"""The batched engine: a single run's semantics, bitwise independence of trials, failure isolation,
agreement with the per-trial engine, and sweeps on a real Dask cluster."""

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mosaic_drake import SweepConfig, SwingUpConfig, plant_spec, run_sweep
from mosaic_drake.experiments.batch import run_batch
from mosaic_drake.experiments.config import SuccessRegion
from mosaic_drake.systems.batched import BatchedMosaic, BatchTrial

from ..paper_equations import paper_dynamics

ACROBOT = plant_spec("acrobot")
MODULES = {R: tuple(ACROBOT.modules(R)) for R in (0.0005, 0.002, 0.01)}


def _trials(count, rng):
    out = []
    for j in range(count):
        R = (0.0005, 0.002, 0.01)[j % 3]
        out.append(BatchTrial(
            modules=MODULES[R], x0=(math.pi / 12 + rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), 0.0, 0.0),
            seed=int(rng.integers(2**31)), sigma=float(rng.choice([0.5, 1.0, 2.0])),
            epsilon=float(rng.choice([0.0, 0.02])), torque_limit=[None, 50.0][j % 2],
            prior=[None, 0][j % 2]))
    return out


@pytest.fixture(scope="module")
def table():
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(500, 4)) * 30
    return logits - np.log(np.exp(logits - logits.max(1, keepdims=True)).sum(1, keepdims=True)) - logits.max(1, keepdims=True)


def test_a_trial_is_bitwise_the_same_alone_anywhere_in_any_batch(table):
    rng = np.random.default_rng(1)
    trials = _trials(60, rng)
    for j in (3, 17, 40):  # some imitate by symbols, with schedules of different lengths
        trials[j] = BatchTrial(modules=trials[j].modules, x0=trials[j].x0, seed=trials[j].seed,
                               schedule=((1, 3, 4), (0.2, 0.3, 1.0)) if j == 3 else
                               ((1,), (1.0,)) if j == 17 else ((1, 2, 1, 3, 4), (0.2, 0.2, 0.2, 0.3, 1.0)))
    full = run_batch(trials, [table], plant="acrobot", duration=6.0)
    for j in (0, 3, 7, 17, 31, 40, 59):
        assert run_batch([trials[j]], [table], plant="acrobot", duration=6.0)[0] == full[j]
    order = rng.permutation(60)[:25]
    part = run_batch([trials[j] for j in order], [table], plant="acrobot", duration=6.0)
    assert all(part[q] == full[p] for q, p in enumerate(order))
    assert len({r.final_state for r in full}) == 60  # they are 60 different runs


def test_a_diverging_trial_fails_alone_and_changes_no_other_by_a_bit(table):
    rng = np.random.default_rng(2)
    trials = _trials(20, rng)
    blowing = BatchTrial(modules=MODULES[0.002], x0=(0.1, 0.0, 999.0, -999.0), seed=3)
    nan_prior = np.vstack([table[:5], np.full((5, 4), -np.inf)])  # every module excluded from tick 5
    poisoned = BatchTrial(modules=MODULES[0.002], x0=(0.3, 0.0, 0.0, 0.0), seed=4, prior=1)
    with_bad = run_batch(trials[:10] + [blowing, poisoned] + trials[10:], [table, nan_prior], plant="acrobot", duration=4.0)
    clean = run_batch(trials, [table, nan_prior], plant="acrobot", duration=4.0)
    assert with_bad[:10] + with_bad[12:] == clean
    assert with_bad[10].error and "state" in with_bad[10].error and not with_bad[10].success
    assert with_bad[11].error and "torque" in with_bad[11].error and "t = 0.05 s" in with_bad[11].error
    assert all(np.isfinite(with_bad[k].final_state).all() for k in (10, 11))  # frozen, last finite


@pytest.mark.parametrize("limit", [None, 100.0])
def test_an_infinite_torque_fails_the_trial_at_once_on_both_engines_even_under_a_torque_limit(limit):
    # Module 1's gain on θ1 alone is 1.7e308, so at θ1 = 1.2 its torque overflows to -inf (not NaN)
    # while it holds the responsibility, and so does Σ λ_i·u_i; a limit must not clip that into a finite
    # ±limit and go on as if nothing had happened.
    import dataclasses

    from mosaic_drake.core.errors import SimulationFailedError
    from mosaic_drake.experiments.swingup import SwingUpRunner

    K = np.zeros_like(MODULES[0.002][0].K)
    K[0, 0] = 1.7e308
    huge = tuple(dataclasses.replace(m, K=K) if m.index == 1 else m for m in MODULES[0.002])
    start = (1.2, 0.0, 0.0, 0.0)
    result, = run_batch([BatchTrial(modules=huge, x0=start, seed=0, torque_limit=limit)], plant="acrobot", duration=1.0)
    assert result.error and "torque became non-finite at t = 0.00 s" in result.error, result
    with pytest.raises(SimulationFailedError, match="t = 0.00 s.*not finite"):
        SwingUpRunner(SwingUpConfig(duration=1.0, torque_limit=limit, initial_state=start), modules=huge).run()


def test_the_first_tick_is_a_single_runs_first_tick():
    # Tick 0: x_{-1} = x_0 − dt·f(x_0, 0) (Appendix 1's f written out), u_{-1} = 0, λ from Eq. 1,
    # u from Eqs. 13 and 18.
    trial = BatchTrial(modules=MODULES[0.002], x0=(0.5, 0.1, 0.2, -0.3), seed=0, noise_std=0.0)
    system = BatchedMosaic([trial], [], plant=ACROBOT, success=SuccessRegion(), dt=0.01, ticks=1)
    context = system.CreateDefaultContext()
    system.SetInitialState(context)
    x0 = np.array(trial.x0)
    S = context.get_discrete_state_vector().CopyToVector().reshape(system.core.F, 1)
    x_prev = x0 - 0.01 * paper_dynamics(x0, 0.0)
    np.testing.assert_allclose(S[:4, 0], x_prev, rtol=1e-12)
    S_new = np.empty_like(S)
    system.core.tick(0, x0[:, None].copy(), S, S_new)
    measured = (x0 - x_prev) / 0.01
    e = np.array([np.sum((m.A @ _wrap(0.5 * (x0 + x_prev) - m.x) - measured) ** 2) for m in MODULES[0.002]])
    lam = np.exp(-(e - e.min()) / 2.0)
    lam /= lam.sum()
    u = sum(lam[i] * -(m.K[0] @ _wrap(x0 - m.x)) for i, m in enumerate(MODULES[0.002]))
    np.testing.assert_allclose(S_new[system.core.E:system.core.E + 4, 0], e, rtol=1e-9)
    assert S_new[system.core.UPREV, 0] == pytest.approx(u, rel=1e-9)


def _wrap(d):
    d = np.array(d, dtype=float)
    d[:2] = np.pi - np.mod(np.pi - d[:2], 2 * np.pi)
    return d


def _two_proportion_z(k1, n1, k2, n2):
    p = (k1 + k2) / (n1 + n2)
    if p in (0.0, 1.0):
        return 0.0
    return (k1 / n1 - k2 / n2) / math.sqrt(p * (1 - p) * (1 / n1 + 1 / n2))


@pytest.mark.slow
def test_the_batched_and_per_trial_engines_agree_in_statistics():
    config = dict(R_values=[0.002, 0.01], trials=100, seed=100)
    batched = run_sweep(SweepConfig(engine="batched", **config), progress=False)
    reference = run_sweep(SweepConfig(engine="per-trial", **config), progress=False)
    for b, r in zip(batched.cells, reference.cells):
        print(b.R, b.imitation, "batched", b.successes, b.mean_time, "per-trial", r.successes, r.mean_time)
        assert (b.R, b.imitation) == (r.R, r.imitation)
        assert abs(_two_proportion_z(b.successes, b.trials, r.successes, r.trials)) < 2.58  # 1 % level
        if b.mean_time is not None and r.mean_time is not None and min(b.successes, r.successes) >= 20:
            assert abs(b.mean_time - r.mean_time) < 0.35 * max(b.mean_time, r.mean_time)


def test_every_plant_with_a_derivative_runs_batched():
    for name in ("pendulum", "cartpole"):
        spec = plant_spec(name)
        trials = [BatchTrial(modules=tuple(spec.modules(spec.default_R)), x0=spec.default_initial_state,
                             seed=s) for s in range(3)]
        results = run_batch(trials, plant=name, duration=20.0 if name == "pendulum" else 30.0)
        print(name, results)
        assert sum(r.success and r.stays for r in results) >= 2


# --- Dask ---------------------------------------------------------------------------------------

def _start(args, log):
    # Its own process group, and it dies with the test process even if pytest is killed (PR_SET_PDEATHSIG:
    # tests/test_no_survivors.py).
    from ..storage.test_lost_work import _start as start_dying_with_us

    return start_dying_with_us(args, stdout=log, stderr=subprocess.STDOUT)


@pytest.fixture
def dask_cluster(tmp_path):
    pytest.importorskip("distributed")
    dask = str(Path(sys.executable).with_name("dask"))
    file = tmp_path / "scheduler.json"
    log = open(tmp_path / "cluster.log", "w")
    procs = [_start([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--dashboard-address",
                     "127.0.0.1:0", "--scheduler-file", str(file)], log)]
    deadline = time.time() + 60
    while not file.exists() and time.time() < deadline:
        time.sleep(0.2)
    assert file.exists(), (tmp_path / "cluster.log").read_text()
    for _ in range(2):
        # --no-nanny: one process per worker, which PR_SET_PDEATHSIG covers (a nanny's worker would not die).
        procs.append(_start([dask, "worker", "--scheduler-file", str(file), "--nthreads", "1", "--no-nanny",
                             "--host", "127.0.0.1", "--dashboard-address", "127.0.0.1:0"], log))
    import json

    from distributed import Client

    address = json.loads(file.read_text())["address"]
    with Client(address, timeout="30s") as client:
        client.wait_for_workers(2, timeout=60)
    try:
        yield address, procs
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)
        log.close()


@pytest.mark.slow
def test_a_sweep_on_a_dask_cluster_equals_the_local_sweep_even_when_a_worker_dies(dask_cluster):
    address, procs = dask_cluster
    config = SweepConfig(R_values=[0.002, 0.01], trials=12, seed=7, batch_size=4)
    local = run_sweep(config, progress=False)
    killed = []

    def kill_one_worker(outcomes):
        if not killed:
            os.killpg(procs[1].pid, signal.SIGKILL)  # the worker (no nanny): gone for good
            killed.append(True)

    remote = run_sweep(config, progress=False, scheduler=address, on_trials=kill_one_worker)
    assert killed and procs[1].wait(timeout=30) is not None
    assert remote.cells == local.cells
    assert remote.trials == local.trials


def test_the_batched_symbolic_prior_is_the_core_rule_tick_by_tick():
    # Drive the engine's tick with a recorded movement and compare its belief with SymbolicBelief's,
    # run on the very errors the engine computed (the prior before E_k, E_k used once, the fallback).
    from mosaic_drake import SwingUpRunner
    from mosaic_drake.core.symbolic import SymbolicBelief
    from mosaic_drake.systems.batched import _Tick

    run = SwingUpRunner(SwingUpConfig(R=0.002, duration=4.0)).run(seed=1)
    schedule = ((1, 3, 4), (0.3, 0.2, 1.0))
    trials = [BatchTrial(modules=MODULES[0.002], x0=tuple(run.x[0]), seed=0, schedule=schedule),
              BatchTrial(modules=MODULES[0.0005], x0=tuple(run.x[0]), seed=1)]  # a trial without one
    spec = BatchedMosaic(trials, [], plant=ACROBOT, success=SuccessRegion(), dt=0.01, ticks=400).spec
    core = _Tick(spec, ACROBOT, SuccessRegion(), 0.01, 400, 1e6, False)
    S = core.initial()
    errors, beliefs = [], []
    for k in range(len(run.x)):
        S_new = np.empty_like(S)
        core.tick(k, np.repeat(run.x[k][:, None], 2, axis=1), S, S_new)
        S = S_new
        errors.append(S[core.E:core.E + 4, 0].copy())
        beliefs.append(S[core.BELIEF:core.BELIEF + 3, 0].copy())
    reference = SymbolicBelief(*schedule, 4, dt=0.01, sigma=1.0)
    _, states = reference.run(np.array(errors))
    for k, (ours, theirs) in enumerate(zip(beliefs, states)):
        np.testing.assert_allclose(ours, theirs.log_belief, rtol=1e-9, atol=1e-9, err_msg=f"tick {k}")
    assert len({s.position for s in states}) == 3  # it moved through the whole sequence


def test_a_finished_batch_leaves_no_arrays_behind():
    """pydrake never frees a Python system with ports or events (drake#22515), so run_batch releases the
    batch's arrays itself: after three batches no tick state (noise table, trials) is left in memory."""
    import gc

    from mosaic_drake.experiments.batch import run_batch
    from mosaic_drake.systems.batched import _Tick

    def ticks_alive():
        gc.collect()
        return sum(isinstance(o, _Tick) for o in gc.get_objects())

    before = ticks_alive()
    trials = [BatchTrial(modules=tuple(ACROBOT.modules(0.002)), x0=(0.3, 0.0, 0.0, 0.0), seed=s) for s in range(3)]
    for _ in range(3):
        assert all(r.error is None for r in run_batch(trials, plant="acrobot", duration=0.2))
    assert ticks_alive() == before
