"""Watching MOSAIC in Meshcat: the plant, its responsibility bars, and a teacher's ghost.

:func:`AddMosaicVisualizer` draws the plant as its :class:`~mosaic_drake.plants.base.PlantSpec` says
(the acrobot: Drake's ``AcrobotGeometry`` and ``MeshcatVisualizer``, 2-D render mode), and adds a
:class:`ResponsibilityBars` system that draws λ_1 … λ_n as coloured bars beside it.
:func:`AddTeacherGhost` adds a second copy replaying a teacher beside it. Both work
live in a browser (``meshcat.web_url()``) and in a recording saved as one standalone HTML page
(:func:`write_recording`).
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
from pydrake.geometry import Box, Meshcat, MeshcatVisualizer, Rgba
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder, LeafSystem, OutputPort

from ..core.errors import InvalidParameterError, check_positive
from ..io.files import atomic_write
from ..plants import PlantSpec
from .style import module_color

_BAR_WIDTH = 0.25  # m
_BAR_HEIGHT = 1.5  # m at λ = 1
_BARS_ORIGIN = np.array([2.4, 0.0, -1.9])  # m, the left bar's base, beside the acrobot


class ResponsibilityBars(LeafSystem):
    """Draws λ as n coloured bars in Meshcat, live and into a recording.

    .. pydrake_system::

        name: ResponsibilityBars
        input_ports:
        - responsibility

    A periodic publish (every ``period`` s) scales bar i to height λ_i·1.5 m; while the Meshcat is
    recording, each update is also stored in the animation at the context's time.
    """

    def __init__(self, meshcat: Meshcat, num_modules: int, *, period: float = 0.04,
                 path: str = "/responsibility"):
        super().__init__()
        self._meshcat = meshcat
        self._n = int(num_modules)
        self._path = path
        self._lam = self.DeclareVectorInputPort("responsibility", self._n)
        self.DeclarePeriodicPublishEvent(check_positive("period", period), 0.0, self._publish)
        self.DeclareInitializationPublishEvent(self._publish)
        for i in range(self._n):
            r, g, b = module_color(i + 1)
            meshcat.SetObject(self._bar(i), Box(_BAR_WIDTH, 0.05, 1.0), Rgba(r, g, b, 1.0))
            base = Box(_BAR_WIDTH, 0.05, 0.02)
            meshcat.SetObject(f"{path}/base_{i + 1}", base, Rgba(0.2, 0.2, 0.2, 1.0))
            meshcat.SetTransform(f"{path}/base_{i + 1}", RigidTransform(self._x(i) + [0, 0, -0.01]))

    def _bar(self, i: int) -> str:
        return f"{self._path}/module_{i + 1}"

    def _x(self, i: int) -> np.ndarray:
        return _BARS_ORIGIN + np.array([i * (_BAR_WIDTH + 0.1), 0.0, 0.0])

    def _publish(self, context):
        lam = self._lam.Eval(context)
        t = context.get_time()
        for i in range(self._n):
            height = max(float(lam[i]), 1e-3) * _BAR_HEIGHT
            self._meshcat.SetTransform(self._bar(i), RigidTransform(self._x(i) + [0, 0, height / 2]), t)
            self._meshcat.SetProperty(self._bar(i), "scale", [1.0, 1.0, height], t)


@dataclass(frozen=True)
class TeacherGhost:
    """The teacher's acrobot :func:`AddTeacherGhost` added."""

    meshcat: Meshcat
    visualizer: MeshcatVisualizer
    offset: float
    opacity: float
    path: str = "/drake/teacher"

    def Restyle(self) -> None:
        """Re-applies the offset and opacity (call after the geometry exists, e.g. after Initialize)."""
        self.meshcat.SetTransform(self.path, RigidTransform([self.offset, 0.0, 0.0]))
        self.meshcat.SetProperty(self.path, "modulated_opacity", self.opacity)


@dataclass(frozen=True)
class MosaicVisualizer:
    """The systems :func:`AddMosaicVisualizer` added."""

    meshcat: Meshcat
    visualizer: MeshcatVisualizer
    bars: Optional[ResponsibilityBars]

    def StartRecording(self) -> None:
        self.visualizer.StartRecording(set_transforms_while_recording=False)

    def PublishRecording(self) -> None:
        self.visualizer.PublishRecording()


def _check_drawn(plant: PlantSpec) -> None:
    if not isinstance(plant, PlantSpec) or not plant.drawn:
        raise InvalidParameterError("plant", f"plant must be a drawable PlantSpec, got {plant!r}.")


def AddMosaicVisualizer(
    builder: DiagramBuilder,
    *,
    plant: PlantSpec,
    plant_state: OutputPort,
    meshcat: Meshcat,
    responsibility: Optional[OutputPort] = None,
    publish_period: float = 0.04,
) -> MosaicVisualizer:
    """Draws the plant following ``plant_state`` (2-D render mode) and, given ``responsibility``, its λ bars.

    Choose ``publish_period`` as the controller tick times a power of two (the default 0.04 s is
    4 × 0.01 s): then every publish time is exactly a tick time, the simulator takes no extra step, and
    a watched run is bit-for-bit the run without the visualizer (0.05 s = 5 × 0.01 s is not: its
    publish times miss the ticks by a rounding error, and the chaotic swing-up then diverges).
    """
    _check_drawn(plant)
    xmin, xmax, ymin, ymax = plant.view_bounds
    meshcat.Set2dRenderMode(xmin=xmin, xmax=xmax, ymin=ymin, ymax=ymax)
    visualizer = plant.add_view(builder, plant_state, meshcat, plant.name, publish_period, True)
    bars = None
    if responsibility is not None:
        bars = builder.AddNamedSystem(
            "responsibility_bars",
            ResponsibilityBars(meshcat, responsibility.size(), period=publish_period),
        )
        builder.Connect(responsibility, bars.get_input_port())
    return MosaicVisualizer(meshcat=meshcat, visualizer=visualizer, bars=bars)


def AddTeacherGhost(
    builder: DiagramBuilder,
    *,
    plant: PlantSpec,
    teacher_state: OutputPort,
    meshcat: Meshcat,
    offset: float = -2.4,
    opacity: float = 0.35,
    publish_period: float = 0.04,
) -> TeacherGhost:
    """Adds a copy of the plant replaying ``teacher_state``, ``offset`` m to the side of the learner.

    It asks Meshcat to draw it at ``opacity``; the standalone HTML page (``StaticHtml``) ignores that
    and draws it solid, so the offset is what tells the two apart there. Call the returned ghost's
    ``Restyle()`` once its geometry exists (after ``Simulator.Initialize``).
    """
    _check_drawn(plant)
    visualizer = plant.add_view(builder, teacher_state, meshcat, "teacher", publish_period, False)
    ghost = TeacherGhost(meshcat=meshcat, visualizer=visualizer, offset=offset, opacity=opacity)
    ghost.Restyle()
    return ghost


_LEGEND = """<div style="position:fixed;top:8px;left:8px;z-index:10;background:rgba(255,255,255,.85);
font:13px sans-serif;padding:6px 10px;border-radius:4px">
<b>{title}</b><br>responsibility λ (bars, right):<br>{rows}</div>"""


_COLOR_NAMES = ["orange", "blue", "green", "purple", "yellow", "cyan"]


def _named(i: int, names) -> str:
    return f" ({names[i - 1]})" if i <= len(names) else ""


def legend_text(num_modules: int, names=("hanging", "link 2 up", "link 1 up", "upright"),
                plant: str = "acrobot") -> str:
    """The legend in words, for a live view (the browser shows no HTML legend there); ``names``: the
    modules' names (a plant's ``module_names``; the default is the acrobot's)."""
    rows = [f"module {i} {_COLOR_NAMES[(i - 1) % len(_COLOR_NAMES)]}{_named(i, names)}"
            for i in range(1, num_modules + 1)]
    return f"λ bars, right of the {plant}, left to right: " + ", ".join(rows)


def legend_html(num_modules: int, title: str = "MOSAIC swing-up",
                names=("hanging", "link 2 up", "link 1 up", "upright")) -> str:
    """The legend as HTML for a recording (see :func:`legend_text` for ``names``)."""
    rows = "<br>".join(
        f'<span style="display:inline-block;width:10px;height:10px;background:rgb'
        f'{tuple(int(255 * c) for c in module_color(i))}"></span> module {i}{_named(i, names)}'
        for i in range(1, num_modules + 1)
    )
    return _LEGEND.format(title=title, rows=rows)


def write_recording(meshcat: Meshcat, path, *, legend: Optional[str] = None) -> Path:
    """Writes Meshcat's scene and published recording as one standalone HTML page, atomically."""
    html = meshcat.StaticHtml()
    if legend:
        html = html.replace("<body>", "<body>" + legend, 1)
    return atomic_write(path, html)
