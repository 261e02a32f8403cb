"""Regressions from review: misuse is refused clearly, and edge cases give right answers."""

import subprocess
import sys

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from mosaic_drake.plants.acrobot import AddAcrobot, acrobot_modules
from mosaic_drake.systems.controller import AddMosaicController
from mosaic_drake.core.errors import InvalidParameterError
from mosaic_drake.experiments.imitate import imitate
from mosaic_drake.core.modules import synthesize_controller
from mosaic_drake.experiments.sweep import SweepConfig
from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner
from mosaic_drake.storage.teacher import Teacher, TeacherFileError, load_teacher


@pytest.mark.parametrize("duration", [0.7, 2.3])
def test_every_tick_of_an_odd_duration_is_there(duration):
    runner = SwingUpRunner(SwingUpConfig(duration=duration))
    result = runner.run()
    assert len(result.t) == round(duration / 0.01)
    plant = runner.plant.GetMyContextFromRoot(runner.simulator.get_context())
    assert runner.simulator.get_context().get_time() == pytest.approx(duration)
    np.testing.assert_array_equal(result.final_state, plant.get_continuous_state_vector().CopyToVector())


def report_duration(runner, seed):
    """A trial that reports which diagram it ran on."""
    return {"symbols": f"{runner.config.duration}"}


def test_a_second_sweep_in_the_same_process_gets_its_own_diagram():
    from mosaic_drake.experiments.sweep import _run_task

    outcomes = [
        _run_task((SweepConfig(R_values=[0.01], duration=d), 0.01, False, None, [0], report_duration))[0]
        for d in (2.0, 3.0, 2.0)
    ]
    assert [o.symbols for o in outcomes] == ["2.0", "3.0", "2.0"]


def test_nearly_symmetric_q_does_not_abort_drake():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K, *_ = synthesize_controller(A, B, [[1e6, 1e-5], [0.0, 1.0]], 1.0)
    assert np.all(np.isfinite(K))


def test_imitating_a_failed_run_is_refused():
    failed = SwingUpRunner(SwingUpConfig(duration=1.0, noise=False)).run()
    assert not failed.success
    with pytest.raises(TeacherFileError, match="successful run"):
        imitate(Teacher.from_result(failed))


def test_a_second_controller_of_the_same_name_is_refused_not_aborted():
    builder = DiagramBuilder()
    modules = acrobot_modules(0.002)
    plant = AddAcrobot(builder)
    AddMosaicController(builder, plant_state=plant.get_output_port(), plant_torque=plant.get_input_port(),
                        modules=modules)
    other = AddAcrobot(builder, name="acrobot_2")
    with pytest.raises(InvalidParameterError, match="'mosaic'"):  # two of one name: Drake would abort
        AddMosaicController(builder, plant_state=other.get_output_port(),
                            plant_torque=other.get_input_port(), modules=modules)
    with pytest.raises(InvalidParameterError) as error:
        AddMosaicController(builder, plant_state=other.get_output_port(),
                            plant_torque=other.get_input_port(), modules=modules, name="")
    assert error.value.parameter == "name"
    with pytest.raises(InvalidParameterError, match="already connected"):
        AddMosaicController(builder, plant_state=plant.get_output_port(),
                            plant_torque=plant.get_input_port(), modules=modules)
    with pytest.raises(InvalidParameterError, match="not in this builder"):
        AddMosaicController(DiagramBuilder(), plant_state=plant.get_output_port(),
                            plant_torque=other.get_input_port(), modules=modules)
    with pytest.raises(InvalidParameterError) as error:
        AddMosaicController(builder, plant_state=None, plant_torque=other.get_input_port(),
                            modules=modules)
    assert error.value.parameter == "plant_state"


def test_teacher_edge_cases(tmp_path):
    t, x = np.linspace(0, 1, 5), np.zeros((5, 4))
    np.savez(tmp_path / "bytes.npz", t=t, x=x, config=np.array(b'{"R": 0.002}'))
    assert load_teacher(tmp_path / "bytes.npz").config == {"R": 0.002}
    np.savez(tmp_path / "neg.npz", t=t, x=x, lam=-np.ones((5, 4)))
    with pytest.raises(TeacherFileError, match="negative"):
        load_teacher(tmp_path / "neg.npz")


@pytest.mark.parametrize(
    "args, words",
    [(["swingup", "--duration", "2", "--plot", "{tmp}"], "folder"),
     (["swingup", "--duration", "2", "--out", "{tmp}/file"], "is a file"),
     (["sweep", "--trials", "1", "--R-values", "0.01", "--out", "{tmp}/file"], "not a folder"),
     (["swingup", "--plant", "pendulum", "--theta2", "1"], "one joint")],
)
def test_unwritable_outputs_fail_before_running(tmp_path, args, words):
    (tmp_path / "file").write_text("")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    proc = subprocess.run([sys.executable, "-m", "mosaic_drake", *args], capture_output=True, text=True,
                          cwd=tmp_path, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], proc.stderr
    assert proc.stdout == ""  # nothing ran
