"""The figures show every module and both times: pixel tests on the rendered PNG (matplotlib's Agg,
read back with pillow), against λ and times made by hand."""

import io
from dataclasses import replace

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from PIL import Image

from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpResult, SwingUpRunner
from mosaic_drake.viz.plots import SETTLE_MARGIN, figure_png, figure_swingup
from mosaic_drake.viz.style import module_color


def _pixels(fig):
    FigureCanvasAgg(fig)
    with Image.open(io.BytesIO(figure_png(fig))) as image:
        return np.asarray(image.convert("RGB")).astype(int)


def _panel(fig, pixels, index: int = 1):
    """The pixels inside axes ``index`` (the λ panel), a few pixels in from its frame."""
    box = fig.axes[index].get_window_extent()
    height = pixels.shape[0]
    return pixels[int(height - box.y1) + 3:int(height - box.y0) - 3, int(box.x0) + 3:int(box.x1) - 3]


def _share(panel, i: int) -> float:
    """The fraction of the panel's pixels in module i's colour."""
    rgb = np.array(module_color(i)) * 255
    return float(np.mean(np.all(np.abs(panel - rgb) <= 2, axis=-1)))


def _hand_made(lam, *, dt=0.01, first=None, settle=None):
    n = len(lam)
    t = np.arange(n) * dt
    x = np.zeros((n, 4))
    return SwingUpResult(config=SwingUpConfig(duration=n * dt), t=t, x=x, lam=lam, u=np.zeros(n),
                         errors=np.zeros_like(lam), final_state=x[-1], symbols="1-3-1-4",
                         success=first is not None, time_to_goal=first, stays=settle is not None,
                         peak_torque=0.0, settle_time=settle)


def test_module_1_is_visible_in_a_runs_lambda_panel():
    """A real run whose symbols start with 1: module 1's colour is in the λ panel."""
    result = SwingUpRunner(SwingUpConfig(duration=8.0)).run()
    assert result.symbols.startswith("1")
    fig = figure_swingup(result)
    assert _share(_panel(fig, _pixels(fig)), 1) > 0.002


def test_each_modules_area_is_its_share_of_lambda():
    """λ made by hand over 10 s: module 1 alone for 2 s while modules 3 and 4 alternate on top of it in
    a line plot; stacked, each module's colour covers its share of the time × [0, 1] panel."""
    n = 1000
    lam = np.zeros((n, 4))
    lam[:, 2] = 1.0
    lam[200:400] = [1.0, 0.0, 0.0, 0.0]       # module 1 alone, 2 s
    lam[600:1000] = [0.0, 0.0, 0.5, 0.5]     # 3 and 4 share, 4 s
    fig = figure_swingup(_hand_made(lam))
    panel = _panel(fig, _pixels(fig))
    expected = {1: 0.2, 2: 0.0, 3: 0.4 + 0.2, 4: 0.2}
    for i, share in expected.items():
        assert _share(panel, i) == pytest.approx(share, abs=0.03), i


def test_time_panels_run_to_the_settle_time_and_a_margin_or_to_the_end():
    n = 3000
    lam = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    settled = figure_swingup(_hand_made(lam, first=2.62, settle=10.75))
    for ax in settled.axes[1:]:
        assert ax.get_xlim() == pytest.approx((0.0, 10.75 + SETTLE_MARGIN))
    unsettled = figure_swingup(_hand_made(lam, first=2.62, settle=None))
    for ax in unsettled.axes[1:]:
        assert ax.get_xlim()[1] == pytest.approx(29.99)
    title = settled.texts[0].get_text() if settled.texts else settled._suptitle.get_text()
    assert "2.62" in title and "10.75" in title


def test_the_cartpoles_input_panel_is_a_force_in_newtons():
    result = SwingUpRunner(SwingUpConfig(plant="cartpole", duration=2.0)).run()
    fig = figure_swingup(result)
    assert fig.axes[3].get_ylabel() == "force u [N]"
    assert fig.axes[3].get_title().endswith(" N)")
