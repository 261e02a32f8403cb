"""The uniform prior, a control: Eq. 4 with λ̂_i = 1/n is Eq. 1, so "imitating" under it is running
alone, on both engines, through imitate, the sweep and the study."""

import json
import math
import pytest

from mosaic_drake import SwingUpConfig, SwingUpRunner, Teacher
from mosaic_drake.experiments.priors import PRIORS
from mosaic_drake.storage.teacher import save_teacher

from ..cli.test_cli import cli


def test_the_uniform_prior_is_registered_and_offered_by_every_command(capsys):
    from mosaic_drake.cli import main

    assert "uniform" in PRIORS
    for command in ("imitate", "sweep", "study"):
        assert main([command, "--prior", "bogus"]) == 2
        assert "'uniform'" in capsys.readouterr().err


def test_imitate_with_the_uniform_prior_is_the_learner_alone(tmp_path):
    teacher = tmp_path / "teacher.npz"
    save_teacher(teacher, Teacher.from_result(SwingUpRunner(SwingUpConfig(duration=10.0)).run()))
    imitating = cli("imitate", "--teacher", str(teacher), "--prior", "uniform", "--duration", "8",
                    "--seed", "3", "--json")
    alone = cli("swingup", "--theta1", repr(math.pi / 12), "--duration", "8", "--seed", "3", "--json")
    assert imitating.returncode == 0 and alone.returncode == 0, imitating.stderr + alone.stderr
    a, b = json.loads(imitating.stdout), json.loads(alone.stdout)
    for key in ("symbols", "success", "time_to_goal", "peak_torque", "final_state"):
        assert a[key] == b[key], key


@pytest.mark.parametrize("engine", ["batched", "per-trial"])
def test_a_sweep_with_the_uniform_prior_has_the_imitating_cells_of_the_learner_alone(tmp_path, engine):
    proc = cli("sweep", "--prior", "uniform", "--engine", engine, "--R-values", "0.002", "--trials", "2",
               "--workers", "1", "--out", str(tmp_path), "--json", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    cells = {cell["imitation"]: cell for cell in json.loads(proc.stdout)["cells"]}
    assert set(cells) == {False, True}
    for key in ("successes", "mean_time", "peak_torque_median"):
        assert cells[True][key] == cells[False][key], key


def test_the_study_scores_the_uniform_prior_as_a_control(tmp_path):
    from mosaic_drake.experiments.study import LITERAL, StudySettings, run_study

    study = run_study([LITERAL], StudySettings(trials=2, candidates=3, duration=15.0, prior="uniform"),
                      tmp_path, workers=1)
    reading, = study["readings"]
    cells = reading["cells"]
    imitating = [label for label in cells if " imitating " in label]
    assert imitating  # the paper's claims read imitating cells
    for label in imitating:
        alone = label.split(" imitating ")[0]
        if alone in cells:  # the same learners alone: the same trials
            assert cells[label] == cells[alone], label
    assert study["settings"]["prior"] == "uniform"
    assert {c["id"] for c in reading["claims"]} >= {"imitation-rescues", "fails-alone-0.01"}
