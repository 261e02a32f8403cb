"""Progress by trials: a running task reports how far it has got (here and in worker processes), the
batched engine reports its ticks without changing a number, and a sweep's bar moves within a batch."""

import numpy as np
import pytest

from mosaic_drake import SweepConfig, plant_spec, run_sweep
from mosaic_drake.core.errors import InvalidParameterError
from mosaic_drake.experiments import sweep as sweep_module
from mosaic_drake.experiments.batch import run_batch
from mosaic_drake.experiments.pool import report_progress, run_tasks
from mosaic_drake.systems.batched import BatchTrial

STEPS = (0.25, 0.5, 0.75)


def _reporting_task(task):
    for fraction in STEPS:
        report_progress(fraction)
    return task * 10


@pytest.mark.parametrize("workers", [1, 2])
def test_a_tasks_reports_reach_the_caller_before_it_is_done(workers):
    events = []
    run_tasks([1, 2, 3], _reporting_task, workers=workers,
              on_done=lambda task, result: events.append((task, "done", result)),
              on_lost=lambda task, reason: pytest.fail(reason),
              on_progress=lambda task, fraction: events.append((task, "progress", fraction)))
    for task in (1, 2, 3):
        mine = [e for e in events if e[0] == task]
        assert mine == [(task, "progress", f) for f in STEPS] + [(task, "done", task * 10)]


def test_reports_without_a_listener_are_dropped():
    seen = []
    run_tasks([1], _reporting_task, workers=2, on_done=lambda task, result: seen.append(result),
              on_lost=lambda task, reason: pytest.fail(reason))
    assert seen == [10]
    report_progress(0.5)  # nobody listens here: nothing happens


def test_the_batched_engine_reports_its_ticks_and_changes_no_number():
    spec = plant_spec("acrobot")
    modules = tuple(spec.modules(0.002))
    trials = [BatchTrial(modules=modules, x0=(0.5 + 0.01 * j, 0.0, 0.0, 0.0), seed=j) for j in range(5)]
    fractions = []
    reported = run_batch(trials, plant="acrobot", duration=3.0, progress=fractions.append)
    assert reported == run_batch(trials, plant="acrobot", duration=3.0)  # bitwise: BatchResult compares every field
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and 90 <= len(fractions) <= 300
    with pytest.raises(InvalidParameterError) as info:
        run_batch(trials, plant="acrobot", duration=1.0, progress=3)
    assert info.value.parameter == "progress"


class _Bar:
    def __init__(self, total, enabled, initial=0):
        self.total, self.n, self.updates = total, initial, []

    def update(self, n):
        self.n += n
        self.updates.append(n)

    def close(self):
        pass


def test_a_sweeps_bar_moves_by_trials_within_one_batch(monkeypatch):
    bars = []
    monkeypatch.setattr(sweep_module, "_progress", lambda *a, **k: bars.append(_Bar(*a, **k)) or bars[-1])
    config = SweepConfig(R_values=[0.01], trials=10, workers=1)
    result = run_sweep(config, progress=True)
    (bar,) = bars
    assert bar.n == bar.total == 20 == len(result.trials)
    assert len(bar.updates) > 10 and all(n > 0 for n in bar.updates)  # one batch, many moves
    quiet = run_sweep(config, progress=False)
    assert [(o.seed, o.success, o.time_to_goal, o.settle_time, o.peak_torque) for o in quiet.trials] == \
        [(o.seed, o.success, o.time_to_goal, o.settle_time, o.peak_torque) for o in result.trials]
