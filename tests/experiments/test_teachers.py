"""The one rule that chooses a teacher (experiments.teachers.select_teacher), for the sweep and the study."""

import numpy as np
import pytest

from mosaic_drake.core.errors import InvalidParameterError, MosaicError
from mosaic_drake.experiments.batch import run_batch, trial_from_config
from mosaic_drake.experiments.config import SwingUpConfig
from mosaic_drake.experiments.teachers import select_teacher

CONFIG = SwingUpConfig(R=0.001, duration=20.0)
SEEDS = list(range(100, 107))


def test_median_picks_the_good_candidate_of_median_time_and_first_the_first():
    modules = tuple(CONFIG.plant_spec().modules(CONFIG.R))
    runs = run_batch([trial_from_config(CONFIG, modules, s) for s in SEEDS], plant="acrobot", duration=CONFIG.duration)
    good = [(r.time_to_goal, s) for s, r in zip(SEEDS, runs) if r.success and r.stays]
    assert len(good) >= 3, runs  # the R = 0.001 controller from π/6 mostly swings up and stays
    median = select_teacher(CONFIG, SEEDS, engine="batched", rule="median")
    first = select_teacher(CONFIG, SEEDS, engine="batched", rule="first")
    times = sorted(good)
    assert (median.time_to_goal, median.seed) == times[(len(times) - 1) // 2]
    assert first.seed == good[0][1] and first.successful == median.successful == len(good)
    assert {s["seed"] for s in median.skipped} == set(SEEDS) - {s for _, s in good}
    # The teacher is the chosen run's states, tick by tick, from the plant's start.
    assert median.teacher.x.shape == (round(CONFIG.duration / CONFIG.dt), 4)
    np.testing.assert_allclose(median.teacher.x[0], CONFIG.initial())


def test_on_the_per_trial_engine_first_stops_at_the_first_good_candidate():
    choice = select_teacher(CONFIG, SEEDS, engine="per-trial", rule="first")
    assert choice.successful == 1 and all(s["seed"] < choice.seed for s in choice.skipped)
    assert choice.result.success and choice.result.stays
    assert choice.teacher.u is not None  # a full swing-up: torques and λ kept


def test_no_good_candidate_is_refused_with_every_reason():
    weak = SwingUpConfig(R=0.001, duration=3.0, torque_limit=0.5)
    with pytest.raises(MosaicError, match=r"seed 100: did not swing up; seed 101: did not swing up.*raise it"):
        select_teacher(weak, [100, 101], engine="batched", hint="raise it")


@pytest.mark.parametrize("kwargs, parameter", [
    (dict(engine="gpu"), "engine"),
    (dict(rule="best"), "rule"),
    (dict(seeds=[]), "seeds"),
    (dict(seeds=[-1]), "seeds"),
])
def test_bad_arguments_are_refused_by_name(kwargs, parameter):
    arguments = dict(seeds=SEEDS) | kwargs
    with pytest.raises(InvalidParameterError) as info:
        select_teacher(CONFIG, arguments.pop("seeds"), **arguments)
    assert info.value.parameter == parameter
