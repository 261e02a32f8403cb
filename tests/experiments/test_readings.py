"""The study's readings of what the paper leaves open change what they say they change (tiny cases)."""

import math

import pytest

from mosaic_drake.core.errors import InvalidParameterError
from mosaic_drake.experiments.claims import REGISTRY, Cell, Claim
from mosaic_drake.experiments.study import Reading, StudySettings, swingup_config, _trial, run_reading
from mosaic_drake.plants import plant_spec

ACROBOT = plant_spec("acrobot")
SETTINGS = StudySettings(trials=3, duration=2.0)
FREE, FIXED = Cell(R=0.002), Cell(R=0.002, start=(0.1, 0.0, 0.0, 0.0))


def _spread(evidence, cell):
    """How many different final states the cell's trials (seeds 0, 1, 2) ended in."""
    return len({r.final_state for r in evidence.results(cell)})


PROBE = Claim("probe", "records what the cells ran", (FREE, FIXED),
              lambda evidence: {"holds": True, "spread": _spread(evidence, FREE)})


def test_learner_start_moves_the_cells_that_name_no_start_and_only_them():
    literal = run_reading(Reading(), SETTINGS, claims=[PROBE])
    moved = run_reading(Reading(learner_start=math.pi / 6), SETTINGS, claims=[PROBE])
    assert set(literal["cells"]) == {f"R=0.002 from {math.pi / 12:.4g}", "R=0.002 from 0.1"}
    assert set(moved["cells"]) == {f"R=0.002 from {math.pi / 6:.4g}", "R=0.002 from 0.1"}
    assert moved["cells"]["R=0.002 from 0.1"] == literal["cells"]["R=0.002 from 0.1"]


def test_teacher_start_moves_the_teachers_start():
    assert swingup_config(Reading(), SETTINGS, 0.001).initial()[0] == pytest.approx(math.pi / 6)
    moved = swingup_config(Reading(teacher_start=math.pi / 12), SETTINGS, 0.001).initial()
    assert list(moved) == [math.pi / 12, 0.0, 0.0, 0.0]


@pytest.mark.parametrize("noise, std", [("sqrt_dt", 0.1), ("dt", 0.01), ("unit", 1.0), ("none", 0.0)])
def test_noise_sets_the_torque_noise_of_learners_and_teachers(noise, std):
    reading = Reading(noise=noise)
    assert _trial((), (0.0,) * 4, 0, reading).noise_std == pytest.approx(std, rel=1e-15)
    teacher = swingup_config(reading, SETTINGS, 0.001)
    assert (teacher.noise_std if teacher.noise else 0.0) == pytest.approx(std, rel=1e-15)


def test_without_noise_every_seed_runs_the_same_trial_and_with_it_they_differ():
    quiet = run_reading(Reading(noise="none"), SETTINGS, claims=[PROBE])
    noisy = run_reading(Reading(), SETTINGS, claims=[PROBE])
    assert quiet["claims"][0]["spread"] == 1 and noisy["claims"][0]["spread"] == 3


@pytest.mark.parametrize("fields, parameter", [
    (dict(learner_start=float("nan")), "learner_start"),
    (dict(teacher_start="pi"), "teacher_start"),
    (dict(noise="pink"), "noise"),
])
def test_a_bad_reading_is_refused_by_name(fields, parameter):
    with pytest.raises(InvalidParameterError) as info:
        Reading(**fields)
    assert info.value.parameter == parameter


def test_the_probe_is_not_registered():
    assert "probe" not in REGISTRY
