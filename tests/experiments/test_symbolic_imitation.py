"""Imitation by symbols' claims (README, "Imitation by symbols"), on the per-trial engine (``imitate``, the reference),
and one check that the batched engine agrees with it in statistics.

The teacher is the paper's (R = 0.001 from θ1 = π/6, seed 0); "2.5× slower" is that teacher with its
``t`` multiplied by 2.5. Learners start at rest from θ1 = π/12, seeds 0–9, at R = 0.0001 and 0.005.
The 70 per-trial runs go to two worker processes (about 40 s in all)."""

import math
import os
import warnings

import numpy as np
import pytest

from mosaic_drake import (ObserveConfig, SwingUpConfig, SwingUpRunner, Teacher, imitate, learner_config,
                          observe, plant_spec)
from mosaic_drake.core.symbolic import symbolic_schedule
from mosaic_drake.experiments.batch import run_batch
from mosaic_drake.experiments.pool import worker_pool
from mosaic_drake.storage.teacher import TeacherResolutionWarning
from mosaic_drake.systems.batched import BatchTrial

# The must-hold benchmark: 70 per-trial imitations, built once (one xdist worker runs the file: --dist loadgroup).
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("symbolic-imitation")]

THETA1 = math.pi / 12
SEEDS = range(10)
R_VALUES = (0.0001, 0.005)
SLOWER = 2.5

_teachers = {}


def _teacher(factor: float) -> Teacher:
    if factor not in _teachers:
        if 1.0 not in _teachers:
            _teachers[1.0] = Teacher.from_result(SwingUpRunner(SwingUpConfig(R=0.001)).run(seed=0))
        paper = _teachers[1.0]
        _teachers[factor] = Teacher(t=paper.t * factor, x=paper.x, source=f"paper teacher, t × {factor:g}")
    return _teachers[factor]


def _run(job):
    """One per-trial imitation: (warp factor, R, prior, seed) → (success, time to goal, peak |u|)."""
    factor, R, prior, seed = job
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TeacherResolutionWarning)  # ×2.5 is 2.5× coarser than the tick
        result = imitate(_teacher(factor),
                         config=learner_config(R=R, seed=seed, initial_state=[THETA1, 0.0, 0.0, 0.0]),
                         prior=prior).swingup
    return bool(result.success), result.time_to_goal, float(result.peak_torque)


JOBS = ([(SLOWER, R, prior, s) for R in R_VALUES for prior in ("time", "symbolic") for s in SEEDS]
        + [(1.0, R, "symbolic", s) for R in R_VALUES for s in SEEDS]
        + [(1.0, 0.0001, "time", s) for s in SEEDS])


@pytest.fixture(scope="module")
def runs():
    _teacher(SLOWER)  # built before the fork, so every worker has it
    with worker_pool(min(2, os.cpu_count() or 1)) as pool:
        outcomes = list(pool.map(_run, JOBS))
    return dict(zip(JOBS, outcomes))


def _successes(runs, factor, prior, R_values=R_VALUES):
    return sum(runs[(factor, R, prior, s)][0] for R in R_values for s in SEEDS)


def test_slower_teacher_symbolic_at_least_as_often_and_16_of_20(runs):
    time_wins, symbolic_wins = _successes(runs, SLOWER, "time"), _successes(runs, SLOWER, "symbolic")
    for R in R_VALUES:
        print(f"teacher t × {SLOWER}, R = {R:g}: time-indexed {_successes(runs, SLOWER, 'time', (R,))}/10, "
              f"symbolic {_successes(runs, SLOWER, 'symbolic', (R,))}/10")
    print(f"teacher t × {SLOWER}, both R: time-indexed {time_wins}/20, symbolic {symbolic_wins}/20")
    assert symbolic_wins >= time_wins
    assert symbolic_wins >= 16


def test_original_teacher_symbolic_18_of_20(runs):
    wins = _successes(runs, 1.0, "symbolic")
    for R in R_VALUES:
        print(f"paper's teacher, R = {R:g}: symbolic {_successes(runs, 1.0, 'symbolic', (R,))}/10")
    print(f"paper's teacher, both R: symbolic {wins}/20")
    assert wins >= 18


def test_peak_torque_lower_with_the_symbolic_prior_at_R_1e_4(runs):
    peak = {prior: float(np.median([runs[(1.0, 0.0001, prior, s)][2] for s in SEEDS]))
            for prior in ("time", "symbolic")}
    print(f"paper's teacher, R = 0.0001, median peak |u| over seeds 0-9: time-indexed {peak['time']:.0f} N·m, "
          f"symbolic {peak['symbolic']:.0f} N·m")
    assert peak["symbolic"] < peak["time"]


def test_batched_engine_agrees_with_the_per_trial_engine(runs):
    R, trials = 0.0001, 20
    modules = tuple(plant_spec("acrobot").modules(R))
    log_lam = observe(_teacher(1.0), config=ObserveConfig(R=R), modules=modules).log_lam
    schedule = tuple(tuple(v.tolist()) for v in symbolic_schedule(log_lam, 0.01))
    batch = [BatchTrial(modules=modules, x0=(THETA1, 0.0, 0.0, 0.0), seed=s, schedule=schedule)
             for s in range(trials)]
    k_batch, n_batch = sum(r.success for r in run_batch(batch, plant="acrobot")), trials
    k_single, n_single = _successes(runs, 1.0, "symbolic", (R,)), len(SEEDS)
    pooled = (k_batch + k_single) / (n_batch + n_single)
    se = math.sqrt(pooled * (1 - pooled) * (1 / n_batch + 1 / n_single))
    z = 0.0 if se == 0 else (k_batch / n_batch - k_single / n_single) / se
    print(f"symbolic prior, R = {R:g}, from π/12: batched {k_batch}/{n_batch}, per-trial {k_single}/{n_single}, "
          f"z = {z:.2f}")
    assert abs(z) < 2.58
