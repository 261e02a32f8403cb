"""Plots, Meshcat recordings and the main job write valid, non-empty files."""

import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from mosaic_drake.viz.plots import figure_swingup
from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "mosaic_drake", *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd)


def _check_png(path, size):
    with Image.open(path) as image:
        assert image.format == "PNG" and image.size == size
        pixels = np.asarray(image.convert("L"))
    assert pixels.std() > 10, "the figure is blank"


def test_swingup_figure_has_the_papers_panels():
    result = SwingUpRunner(SwingUpConfig(duration=4.0)).run()
    fig = figure_swingup(result)
    labels = [(ax.get_xlabel(), ax.get_ylabel()) for ax in fig.axes]
    assert labels == [("θ1 [rad]", "θ2 [rad]"), ("t [s]", "responsibility λ (stacked)"),
                      ("t [s]", "tip height [m]"), ("t [s]", "torque u [N·m]")]
    phase = fig.axes[0]
    assert {t.get_text() for t in phase.get_legend().get_texts()} <= {f"module {i}" for i in range(1, 5)}
    assert [t.get_text() for t in fig.axes[1].get_legend().get_texts()] == [f"λ{i}" for i in range(1, 5)]
    assert len(fig.axes[1].collections) == 4  # one stacked area per module


def test_swingup_plot_and_html_files(tmp_path):
    png, html = tmp_path / "run.png", tmp_path / "run.html"
    proc = cli("swingup", "--duration", "4", "--json", "--plot", str(png), "--html", str(html))
    assert proc.returncode == 0, proc.stderr
    json.loads(proc.stdout)  # still exactly one JSON object on stdout
    _check_png(png, (1100, 800))
    text = html.read_text()
    assert len(text) > 100_000 and "<html" in text.lower() and "module 4 (upright)" in text


def test_observe_and_imitate_plots(tmp_path):
    teacher = tmp_path / "teacher.npz"
    assert cli("swingup", "--R", "0.001", "--duration", "5", "--json", "--save", str(teacher)).returncode == 0
    proc = cli("observe", str(teacher), "--plot", str(tmp_path / "obs.png"), "--json")
    assert proc.returncode == 0, proc.stderr
    _check_png(tmp_path / "obs.png", (1100, 420))
    proc = cli("imitate", "--teacher", str(teacher), "--duration", "5", "--json",
               "--plot", str(tmp_path / "imi.png"), "--html", str(tmp_path / "imi.html"))
    assert proc.returncode == 0, proc.stderr
    _check_png(tmp_path / "imi.png", (1100, 800))
    assert (tmp_path / "imi.html").stat().st_size > 100_000


@pytest.mark.parametrize("target", ["meshcat", "recording"])
def test_imitation_view_has_the_teacher_ghost_and_the_bars(target):
    from pydrake.geometry import Meshcat

    from mosaic_drake.experiments.imitate import imitate, learner_config
    from mosaic_drake.storage.teacher import Teacher
    from mosaic_drake.viz.recording import HtmlRecording

    teacher = Teacher.from_result(SwingUpRunner(SwingUpConfig(R=0.001, duration=3.0)).run())
    view = Meshcat() if target == "meshcat" else HtmlRecording()
    imitate(teacher, config=learner_config(duration=3.0), **{target: view})
    for path in ("/drake/mosaic/teacher", "/drake/mosaic/acrobot", "/drake/mosaic/responsibility/module_1",
                 "/drake/mosaic/responsibility/module_4"):
        assert view.HasPath(path), path
    assert not view.HasPath("/drake/nothing") and not view.HasPath("/responsibility")
    view.Delete()  # everything the views drew lives inside /drake
    for path in ("/drake/mosaic", "/drake/mosaic/teacher", "/drake/mosaic/responsibility"):
        assert not view.HasPath(path), path


def test_the_main_job_writes_its_plot_and_recording(tmp_path):
    proc = cli("swingup", "--duration", "4", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Symbol sequence: " in proc.stdout
    for name in ("swingup.png", "swingup.html"):
        assert (tmp_path / "mosaic-output" / name).stat().st_size > 10_000
        assert f"mosaic-output/{name}" in proc.stdout


def test_watching_a_run_does_not_change_it():
    from pydrake.geometry import Meshcat

    from mosaic_drake.viz.recording import HtmlRecording

    config = SwingUpConfig(duration=12.0)
    plain = SwingUpRunner(config).run()
    watched = SwingUpRunner(config, meshcat=Meshcat(), recording=HtmlRecording()).run(record=True)
    np.testing.assert_array_equal(plain.x, watched.x)


def test_live_meshcat_prints_its_url_and_legend(tmp_path):
    proc = cli("swingup", "--duration", "1", "--meshcat", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    json.loads(proc.stdout)
    assert "Meshcat: http://" in proc.stderr and "module 4 purple (upright)" in proc.stderr
