"""The Meshcat recording in a real browser: headless Chromium loads it without JavaScript errors
and draws the acrobot on its canvas. Skips (saying why) without Chromium, except in CI."""

import os
import shutil
import signal
import subprocess

import numpy as np
import pytest
from PIL import Image

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def chromium():
    if CHROMIUM is None:
        if os.environ.get("CI"):
            pytest.fail("CI must run the browser test, but no chromium is on PATH (.ci/run installs it).")
        pytest.skip("headless Chromium is not installed (Debian: apt-get install chromium)")
    return CHROMIUM


def screenshot(chromium, page, png, tmp_path, attempts=2):
    """Loads ``page`` headless, saves a screenshot, returns Chromium's log (console messages).

    A headless Chromium process now and then fails to exit (one full CI-like run took 180 s more than
    usual, the old timeout); such a hang is the browser's, not the page's, so it is retried once with
    a fresh profile after 60 s.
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
        try:
            _, stderr = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
            png.unlink(missing_ok=True)
            continue
        assert png.exists(), stderr[-2000:]
        return stderr
    pytest.fail(f"headless Chromium did not finish loading {page.name} in 60 s, {attempts} times")


def js_errors(log: str) -> list[str]:
    return [line for line in log.splitlines() if "CONSOLE" in line and ("Uncaught" in line or "Error" in line
            and "GL Driver Message" not in line)]


def test_the_harness_sees_a_javascript_error(chromium, tmp_path):
    page = tmp_path / "broken.html"
    page.write_text("<html><body><script>undefinedFunction();</script></body></html>")
    log = screenshot(chromium, page, tmp_path / "broken.png", tmp_path)
    assert js_errors(log), "the check for JavaScript errors cannot fail"


def test_the_recording_loads_without_errors_and_draws_the_acrobot(chromium, tmp_path):
    from pydrake.geometry import Meshcat

    from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner
    from mosaic_drake.viz.meshcat import legend_html, write_recording

    meshcat = Meshcat()
    SwingUpRunner(SwingUpConfig(duration=3.0), meshcat=meshcat).run(record=True)
    page = write_recording(meshcat, tmp_path / "swingup.html", legend=legend_html(4))
    png = tmp_path / "shot.png"
    log = screenshot(chromium, page, png, tmp_path)
    assert not js_errors(log), js_errors(log)
    rgb = np.asarray(Image.open(png).convert("RGB")).astype(int)
    rgb[:130, :260] = 255  # leave out the HTML legend: only the WebGL canvas counts
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    red_link = np.sum((r > 180) & (g < 90) & (b < 90))
    blue_link = np.sum((b > 180) & (r < 120) & (g < 90))
    drawn = np.mean(rgb.sum(axis=-1) < 720)
    assert red_link > 300 and blue_link > 300, (red_link, blue_link)
    assert drawn > 0.005, f"only {drawn:.4f} of the canvas is drawn"
