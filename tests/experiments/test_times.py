"""The two times of a swing-up: the first entry into the goal region and the settle time (inside from
then to the end of the run), on hand-made trajectories, in both engines, in a sweep's cells and in
the command line's sentence."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from mosaic_drake import plant_spec
from mosaic_drake.cli import _outcome
from mosaic_drake.core.errors import InvalidParameterError
from mosaic_drake.experiments.batch import run_batch
from mosaic_drake.experiments.config import SuccessRegion
from mosaic_drake.experiments.swingup import goal_times
from mosaic_drake.experiments.sweep import TrialOutcome, summarize
from mosaic_drake.systems.batched import BatchTrial

ACROBOT = plant_spec("acrobot")
UP = np.array([np.pi, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("inside, first, settle", [
    ([False, False, True, False, True, True], 1.0, 2.0),   # in for a tick at t = 1, for good from t = 2
    ([False, True, True, True], 0.5, 0.5),                 # in for good at the first entry
    ([True, True, True], 0.0, 0.0),
    ([False, True, False, True, False], 0.5, None),        # outside at the end: never settled
    ([False, False, False], None, None),
    ([False, False, True], 1.0, 1.0),                      # only the last tick
])
def test_goal_times_of_hand_made_flags(inside, first, settle):
    assert goal_times(inside, 0.5) == (first, settle)


def test_goal_times_refuses_bad_input():
    with pytest.raises(InvalidParameterError) as info:
        goal_times([[True]], 0.01)
    assert info.value.parameter == "inside"
    with pytest.raises(InvalidParameterError) as info:
        goal_times([True], 0.0)
    assert info.value.parameter == "dt"


def test_goal_times_of_a_hand_made_acrobot_trajectory():
    """Upright but moving too fast at t = 0.03 (outside), upright at 0.02 and from 0.05 on: the
    region's angle is 0.3 rad and its velocity 1.5 rad/s."""
    dt = 0.01
    x = np.array([
        [0.0, 0.0, 0.0, 0.0],            # t = 0: hanging
        [np.pi - 0.5, 0.0, 0.0, 0.0],    # 0.01: θ1 0.5 rad short of upright
        [np.pi - 0.1, 0.1, 0.5, 0.0],    # 0.02: inside (first entry)
        [np.pi, 0.0, 2.0, 0.0],          # 0.03: upright, θ̇1 too fast
        [np.pi, 0.4, 0.0, 0.0],          # 0.04: θ2 0.4 rad off
        [-np.pi + 0.05, 0.0, 0.0, 1.0],  # 0.05: inside (−π + 0.05 wraps to within 0.05 of π)
        [np.pi + 0.2, -0.2, -1.0, 1.4],  # 0.06: inside
        [3 * np.pi, 0.0, 0.0, 0.0],      # 0.07: inside (one turn more)
    ])
    inside = SuccessRegion().inside(x, ACROBOT)
    assert inside.tolist() == [False, False, True, False, False, True, True, True]
    assert goal_times(inside, dt) == (0.02, 0.05)


def test_the_batched_engine_settles_by_the_same_definition():
    """Each trial's times from the engine's running statistics equal goal_times of its own recorded
    states (x_0 … x_{ticks−1} and the final state), tick for tick."""
    dt, duration = 0.01, 20.0
    modules = {R: tuple(ACROBOT.modules(R)) for R in (0.0001, 0.0009)}
    trials = [BatchTrial(modules=modules[R], x0=(math.pi / 6, 0.0, 0.0, 0.0), seed=seed)
              for R in (0.0001, 0.0009) for seed in range(4)]
    success = SuccessRegion()
    results = run_batch(trials, plant="acrobot", success=success, dt=dt, duration=duration, states=True)
    kinds = set()
    for j, r in enumerate(results):
        assert r.error is None, r.error
        states = np.vstack([r.states, np.array(r.final_state)[None, :]])
        assert len(states) == round(duration / dt) + 1
        first, settle = goal_times(success.inside(states, ACROBOT), dt)
        assert (r.time_to_goal, r.settle_time) == (first, settle), j
        assert r.success == (first is not None)
        kinds.add("never" if first is None else "unsettled" if settle is None else
                  "at once" if settle == first else "later")
    # The trials show every case: settled at the first entry, settled later, out again at the end.
    assert {"at once", "later", "unsettled"} <= kinds, kinds


def test_a_single_run_settles_by_the_same_definition():
    from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner

    runner = SwingUpRunner(SwingUpConfig(duration=12.0, R=0.0009))
    for seed in (0, 1, 2):
        r = runner.run(seed=seed)
        states = np.vstack([r.x, r.final_state[None, :]])
        assert (r.time_to_goal, r.settle_time) == goal_times(r.config.success.inside(states, ACROBOT), 0.01)
        assert r.summary()["settle_time"] == r.settle_time


def test_a_cells_times_are_the_means_over_its_successes_and_settled_trials():
    outcomes = [
        TrialOutcome(R=0.01, imitation=False, seed=0, success=True, time_to_goal=1.0, settle_time=4.0),
        TrialOutcome(R=0.01, imitation=False, seed=1, success=True, time_to_goal=2.0, settle_time=None),
        TrialOutcome(R=0.01, imitation=False, seed=2, success=True, time_to_goal=3.0, settle_time=3.0),
        TrialOutcome(R=0.01, imitation=False, seed=3, success=False),
    ]
    cell = summarize(0.01, False, outcomes)
    assert cell.mean_time == pytest.approx(2.0) and cell.median_time == pytest.approx(2.0)
    assert cell.mean_settle_time == pytest.approx(3.5) and cell.median_settle_time == pytest.approx(3.5)
    assert cell.settled == 2 and cell.successes == 3


def _run(first, settle, stays=True):
    return SimpleNamespace(success=first is not None, time_to_goal=first, settle_time=settle, stays=stays)


def test_the_sentence_names_both_times():
    text = _outcome(_run(2.62, 10.75))
    assert "first reached the goal at t = 2.62 s" in text and "settled there from t = 10.75 s" in text
    assert text.endswith("stays up")
    assert "never left" in _outcome(_run(1.31, 1.31))
    assert "outside it at the end" in _outcome(_run(4.0, None, stays=False))
    assert _outcome(_run(None, None, stays=False)).startswith("never reached the goal")
