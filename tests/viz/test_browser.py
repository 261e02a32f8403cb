"""The Meshcat recording in a real browser: headless Chromium loads it without JavaScript errors,
draws the acrobot in greys, the λ bars in the legend's colours and the teacher as a light ghost. Skips (saying why) without Chromium, except in CI."""

import os
import shutil
import signal
import subprocess
import time

import numpy as np
import pytest
from PIL import Image

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


#: The browser tests run one after another on one xdist worker, so no two headless Chromiums run at once
#: (the default --dist loadfile keeps a file on one worker; the mark does it under --dist loadgroup).
pytestmark = pytest.mark.xdist_group("browser")


@pytest.fixture(scope="module")
def chromium():
    if CHROMIUM is None:
        if os.environ.get("CI"):
            pytest.fail("CI must run the browser test, but no chromium is on PATH (.ci/run installs it).")
        pytest.skip("headless Chromium is not installed (Debian: apt-get install chromium)")
    return CHROMIUM


def screenshot(chromium, page, png, tmp_path, attempts=4, patience=20.0):
    """Loads ``page`` headless, saves a screenshot, returns Chromium's log (console messages).

    A headless Chromium process now and then hangs, before or after writing its screenshot (about one
    launch in ten here, quiet or busy; a good load takes 3-9 s on a quiet machine). Once the
    screenshot is written and has stopped growing, the page is done: Chromium gets a few seconds to exit
    and is then ended with its child processes. One that writes nothing in ``patience`` seconds is
    ended and tried again with a fresh profile (up to ``attempts`` tries).
    """
    for attempt in range(attempts):
        # Its own process group, so that a hang is ended with all of Chromium's child processes.
        proc = subprocess.Popen(
            [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / f'profile{attempt}'}", "--enable-unsafe-swiftshader",
             "--use-angle=swiftshader", "--window-size=1000,700", "--virtual-time-budget=4000",
             "--enable-logging=stderr", "--v=0", f"--screenshot={png}", f"file://{page}"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        )
        start, written, size = time.monotonic(), None, -1
        while True:
            try:
                _, stderr = proc.communicate(timeout=0.5)  # a retry after a timeout loses no output
                break
            except subprocess.TimeoutExpired:
                pass
            now = time.monotonic()
            current = png.stat().st_size if png.exists() else 0
            if current > 0 and current == size:
                written = written or now
            size = current
            if (written and now - written > 3.0) or (not written and now - start > patience):
                os.killpg(proc.pid, signal.SIGKILL)
                _, stderr = proc.communicate()
                break
        if png.exists() and png.stat().st_size > 0:
            return stderr
        png.unlink(missing_ok=True)
    pytest.fail(f"headless Chromium wrote no screenshot of {page.name} in {patience:g} s, {attempts} times")


def dump_dom(chromium, page, tmp_path, attempts=4, patience=20.0, budget_ms=4000) -> str:
    """The page's DOM after ``budget_ms`` of virtual time (``--dump-dom``), a hung Chromium ended and
    tried again."""
    for attempt in range(attempts):
        proc = subprocess.Popen(
            [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
             f"--user-data-dir={tmp_path / f'dom{attempt}'}", "--enable-unsafe-swiftshader",
             "--use-angle=swiftshader", f"--virtual-time-budget={budget_ms}", "--dump-dom", f"file://{page}"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            out, _ = proc.communicate(timeout=patience)
            return out
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    pytest.fail(f"headless Chromium did not dump {page.name} in {patience:g} s, {attempts} times")


def js_errors(log: str) -> list[str]:
    return [line for line in log.splitlines() if "CONSOLE" in line and ("Uncaught" in line or "Error" in line
            and "GL Driver Message" not in line)]


def test_the_harness_sees_a_javascript_error(chromium, tmp_path):
    page = tmp_path / "broken.html"
    page.write_text("<html><body><script>undefinedFunction();</script></body></html>")
    log = screenshot(chromium, page, tmp_path / "broken.png", tmp_path)
    assert js_errors(log), "the check for JavaScript errors cannot fail"


def _shot(chromium, tmp_path, page) -> np.ndarray:
    png = tmp_path / f"{page.stem}.png"
    log = screenshot(chromium, page, png, tmp_path)
    assert not js_errors(log), js_errors(log)
    return np.asarray(Image.open(png).convert("RGB")).astype(int)


# Screen columns of the 1000-px-wide shot: the view spans x = -4.6 … 4.0 m, the learner's pivot is at
# 0 m, the teacher's ghost at -2.4 m, the λ bars from 2.4 m.
GHOST, LEARNER, BARS = slice(100, 400), slice(400, 760), slice(780, 1000)
CANVAS = slice(130, 700)  # rows below the HTML legend


def _grey(rgb):
    return (rgb.max(axis=-1) - rgb.min(axis=-1)) < 25


def test_the_recording_loads_without_errors_and_draws_the_acrobot(chromium, tmp_path):
    from pydrake.geometry import Rgba, Sphere

    from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner
    from mosaic_drake.viz.meshcat import legend_html, write_recording
    from mosaic_drake.viz.recording import HtmlRecording
    from mosaic_drake.viz.style import module_color

    recording = HtmlRecording()
    # A name that would end the page's script (or open a comment that swallows it) if written as is.
    recording.SetObject("/names/<!--<script>", Sphere(0.01), Rgba(0.3, 0.3, 0.3, 1.0))
    SwingUpRunner(SwingUpConfig(duration=3.0), recording=recording).run()
    rgb = _shot(chromium, tmp_path, write_recording(recording, tmp_path / "swingup.html", legend=legend_html(4)))
    learner = rgb[CANVAS, LEARNER]
    dark_links = np.sum(_grey(learner) & (learner.sum(axis=-1) < 400))
    assert dark_links > 300, f"only {dark_links} dark grey link pixels"
    # The links take no colour a module could own: nothing left of the bars is saturated.
    scene = rgb[CANVAS, :780]
    assert np.sum(~_grey(scene)) == 0, f"{np.sum(~_grey(scene))} coloured pixels left of the bars"
    colours = np.array([[int(255 * c) for c in module_color(i)] for i in range(1, 5)])
    # The bars show the legend's colours: the commonest coloured bar pixel is a module colour, exactly
    # (within rounding), and so is that module's swatch in the legend.
    bars = rgb[CANVAS, BARS].reshape(-1, 3)
    coloured = bars[~_grey(bars.reshape(-1, 1, 3)).ravel()]
    values, counts = np.unique(coloured, axis=0, return_counts=True)
    top = values[np.argmax(counts)]
    module = int(np.argmin(np.linalg.norm(colours - top, axis=1)))
    assert counts.max() > 500 and np.abs(top - colours[module]).max() <= 3, (top, colours[module])
    legend = rgb[:130, :260].reshape(-1, 3)
    assert np.any(np.abs(legend - colours[module]).max(axis=1) <= 1), "the legend has no such swatch"


@pytest.mark.slow  # a long real-process run: a headless browser (the slow tier)
def test_the_imitation_recording_draws_the_teacher_as_a_light_ghost(chromium, tmp_path):
    from mosaic_drake.experiments.imitate import imitate, learner_config
    from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner
    from mosaic_drake.storage.teacher import Teacher
    from mosaic_drake.viz.meshcat import legend_html, write_recording
    from mosaic_drake.viz.recording import HtmlRecording

    teacher = Teacher.from_result(SwingUpRunner(SwingUpConfig(R=0.001, duration=6.0)).run())
    recording = HtmlRecording()
    imitate(teacher, config=learner_config(duration=3.0), recording=recording)
    rgb = _shot(chromium, tmp_path, write_recording(recording, tmp_path / "imitation.html", legend=legend_html(4)))
    ghost, learner = rgb[CANVAS, GHOST], rgb[CANVAS, LEARNER]
    light = lambda part: np.sum(_grey(part) & (part.mean(axis=-1) > 150) & (part.mean(axis=-1) < 245))
    dark = lambda part: np.sum(_grey(part) & (part.mean(axis=-1) < 130))
    assert light(ghost) > 200 and dark(ghost) < 0.1 * light(ghost), (light(ghost), dark(ghost))
    assert dark(learner) > 300 and light(learner) < dark(learner), (light(learner), dark(learner))


@pytest.mark.slow  # a long real-process run: a headless browser (the slow tier)
def test_recorded_shapes_have_drakes_sizes(chromium, tmp_path):
    from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, Rgba, Sphere
    from pydrake.math import RigidTransform

    from mosaic_drake.viz.meshcat import write_recording
    from mosaic_drake.viz.recording import HtmlRecording

    # Along z (up on screen) and x: Drake's sizes, each shape in its own pure colour, unshaded.
    shapes = {  # colour: (shape, its x on screen [m], its (width, height) on screen [m])
        (255, 0, 0): (Capsule(0.3, 1.2), -3.0, (0.6, 1.8)),
        (0, 0, 255): (Ellipsoid(0.5, 0.2, 1.0), -1.2, (1.0, 2.0)),
        (0, 255, 0): (Cylinder(0.25, 1.6), 0.6, (0.5, 1.6)),
        (255, 0, 255): (Box(0.8, 0.3, 1.4), 2.2, (0.8, 1.4)),
        (0, 255, 255): (Sphere(0.4), 3.6, (0.8, 0.8)),
    }
    recording = HtmlRecording()
    recording.Set2dRenderMode(xmin=-4.6, xmax=4.6, ymin=-3.0, ymax=3.0)
    for i, (colour, (shape, x, _)) in enumerate(shapes.items()):
        recording.SetObject(f"/shapes/{i}", shape, Rgba(*(c / 255 for c in colour), 1.0), lit=False)
        recording.SetTransform(f"/shapes/{i}", RigidTransform([x, 0.0, 0.0]))
    rgb = _shot(chromium, tmp_path, write_recording(recording, tmp_path / "shapes.html"))
    scale = rgb.shape[0] / 6.0  # pixels per metre: the canvas's height is the view's 6 m
    for colour, (shape, _, (width, height)) in shapes.items():
        ys, xs = np.nonzero(np.all(np.abs(rgb - colour) <= 2, axis=-1))
        assert abs((xs.max() - xs.min() + 1) / scale - width) < 0.05, (type(shape).__name__, "width")
        assert abs((ys.max() - ys.min() + 1) / scale - height) < 0.05, (type(shape).__name__, "height")


@pytest.mark.slow  # a long real-process run: a headless browser (the slow tier)
def test_a_multibody_acrobot_recording_draws_the_plant_and_its_bars(chromium, tmp_path):
    """Drake's Acrobot.urdf as a MultibodyPlant, its own SceneGraph drawn, λ from any port: the links in
    the learner's greys, one bar per module in its colour, each as tall as its λ."""
    from mosaic_drake.viz.meshcat import legend_html, write_recording
    from mosaic_drake.viz.recording import HtmlRecording
    from mosaic_drake.viz.style import LEARNER_COLORS, module_color
    from tests.viz.test_views_any_plant import run, urdf_acrobot_diagram

    lam = [0.1, 0.2, 0.3, 0.4]
    recording = HtmlRecording()
    diagram, plant, _ = urdf_acrobot_diagram([recording], lam=lam, colors=LEARNER_COLORS)
    run(diagram, plant, [0.2, 0.0], 1.0)
    page = write_recording(recording, tmp_path / "urdf_acrobot.html", legend=legend_html(4, "Acrobot.urdf", names=()))
    rgb = _shot(chromium, tmp_path, page)
    learner = rgb[CANVAS, LEARNER]
    dark_links = np.sum(_grey(learner) & (learner.sum(axis=-1) < 400))
    assert dark_links > 300, f"only {dark_links} dark grey link pixels"
    scene = rgb[CANVAS, :780]
    assert np.sum(~_grey(scene)) == 0, f"{np.sum(~_grey(scene))} coloured pixels left of the bars"
    bars = rgb[CANVAS, BARS]
    heights = []
    for i in range(len(lam)):
        mask = np.all(np.abs(bars - [int(255 * c) for c in module_color(i + 1)]) <= 3, axis=-1)
        assert mask.sum() > 200, f"module {i + 1}'s bar has only {mask.sum()} pixels of its colour"
        rows = np.nonzero(mask.any(axis=1))[0]
        heights.append(rows.max() - rows.min() + 1)
    np.testing.assert_allclose(np.array(heights) / heights[-1], np.array(lam) / lam[-1], atol=0.08)


@pytest.mark.slow  # a long real-process run: a headless browser (the slow tier)
def test_the_recording_shows_the_time_and_the_bars_scale(chromium, tmp_path):
    """The time readout is drawn (dark text at the top right) and reads the end of the animation once it
    has played; grey scale ticks stand left of the first bar."""
    import re

    from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner
    from mosaic_drake.viz.meshcat import legend_html, write_recording
    from mosaic_drake.viz.recording import HtmlRecording

    recording = HtmlRecording()
    SwingUpRunner(SwingUpConfig(duration=1.0), recording=recording).run()
    page = write_recording(recording, tmp_path / "timed.html", legend=legend_html(4))
    # The animation's clock moves with the frames Chromium draws, and a loaded machine draws fewer in
    # the same virtual time (a CI run read 0.72 s after a 4 s budget): the budget doubles until the
    # readout has reached the end. Whatever the budget, it never reads past the 1 s run's end.
    readings = []
    for budget_ms in (4000, 8000, 16000, 32000):
        dom = dump_dom(chromium, page, tmp_path / f"budget{budget_ms}", patience=20.0 + budget_ms / 500,
                       budget_ms=budget_ms)
        shown = re.search(r'id="mosaic-time"[^>]*>t = ([0-9.]+) s<', dom)
        assert shown, dom[-500:]
        readings.append(float(shown.group(1)))
        assert 0.0 <= readings[-1] <= 1.0 + 0.04, readings  # the animation holds its end (one frame)
        if readings[-1] >= 0.95:
            break
    assert readings[-1] == pytest.approx(1.0, abs=0.05), f"the readout never reached the end: {readings}"
    rgb = _shot(chromium, tmp_path, page)
    readout = rgb[:60, 860:]
    assert np.sum(readout.mean(axis=-1) < 100) > 30, "no readout text at the top right"
    axis = rgb[CANVAS, 780:805]
    assert np.sum(_grey(axis) & (axis.mean(axis=-1) < 140)) > 100, "no scale left of the bars"
