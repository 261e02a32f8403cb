"""Watching MOSAIC in Meshcat: the plant, its responsibility bars, and a teacher's ghost.

Every view draws into a *target*: Drake's ``Meshcat`` for a live browser (``meshcat.web_url()``), or an
:class:`~mosaic_drake.viz.recording.HtmlRecording` for a standalone HTML page written without any
server (:func:`write_recording`). :func:`AddMosaicVisualizer` draws the plant as its
:class:`~mosaic_drake.plants.base.PlantSpec`'s ``SceneGraph`` holds it (the acrobot: Drake's
``AcrobotGeometry``; 2-D render mode) in neutral greys, and adds a :class:`ResponsibilityBars` system
that draws λ_1 … λ_n as bars in the modules' colours beside it. :func:`AddTeacherGhost` adds a second,
lighter and see-through copy replaying a teacher beside it.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Union

import numpy as np
from pydrake.geometry import (Box, IllustrationProperties, Meshcat, MeshcatVisualizer, MeshcatVisualizerParams,
                              Rgba, Role, RoleAssign, SceneGraph)
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder, LeafSystem, OutputPort

from ..core.errors import InvalidParameterError, check_positive, check_range
from ..io.files import atomic_write
from ..plants import PlantSpec
from .recording import HtmlRecording, SceneGraphRecorder
from .style import GHOST_COLORS, LEARNER_COLORS, module_color

#: Where a view draws: a live ``Meshcat`` or a server-less :class:`HtmlRecording`.
Target = Union[Meshcat, HtmlRecording]

_BAR_WIDTH = 0.25  # m
_BAR_HEIGHT = 1.5  # m at λ = 1
_BARS_ORIGIN = np.array([2.4, 0.0, -1.9])  # m, the left bar's base, beside the acrobot


def _check_target(meshcat) -> Target:
    if not isinstance(meshcat, (Meshcat, HtmlRecording)):
        raise InvalidParameterError(
            "meshcat", f"meshcat must be a pydrake Meshcat or an HtmlRecording, got {type(meshcat).__name__}.")
    return meshcat


class ResponsibilityBars(LeafSystem):
    """Draws λ as n coloured bars in Meshcat, live or into a recording.

    .. pydrake_system::

        name: ResponsibilityBars
        input_ports:
        - responsibility

    A periodic publish (every ``period`` s) scales bar i to height λ_i·1.5 m at the context's time (a
    key frame of an :class:`HtmlRecording`, or of a live Meshcat's recording while it records). In a
    recording the bars are unshaded, so they show exactly the legend's colours.
    """

    def __init__(self, meshcat: Target, num_modules: int, *, period: float = 0.04,
                 path: str = "/responsibility"):
        super().__init__()
        self._meshcat = _check_target(meshcat)
        self._n = int(num_modules)
        self._path = path
        self._lam = self.DeclareVectorInputPort("responsibility", self._n)
        self.DeclarePeriodicPublishEvent(check_positive("period", period), 0.0, self._publish)
        self.DeclareInitializationPublishEvent(self._publish)
        flat = {"lit": False} if isinstance(meshcat, HtmlRecording) else {}
        for i in range(self._n):
            r, g, b = module_color(i + 1)
            meshcat.SetObject(self._bar(i), Box(_BAR_WIDTH, 0.05, 1.0), Rgba(r, g, b, 1.0), **flat)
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
    """The teacher's plant :func:`AddTeacherGhost` added."""

    meshcat: Target
    visualizer: Union[MeshcatVisualizer, SceneGraphRecorder]
    offset: float
    opacity: float
    path: str = "/drake/teacher"

    def Restyle(self) -> None:
        """Re-applies the offset (call after the geometry exists, e.g. after Initialize: a live view
        deletes and redraws it there)."""
        self.meshcat.SetTransform(self.path, RigidTransform([self.offset, 0.0, 0.0]))


@dataclass(frozen=True)
class MosaicVisualizer:
    """The systems :func:`AddMosaicVisualizer` added."""

    meshcat: Target
    visualizer: Union[MeshcatVisualizer, SceneGraphRecorder]
    bars: Optional[ResponsibilityBars]

    def StartRecording(self) -> None:
        """A live Meshcat starts its own recording; an :class:`HtmlRecording` always records."""
        if isinstance(self.visualizer, MeshcatVisualizer):
            self.visualizer.StartRecording(set_transforms_while_recording=False)

    def PublishRecording(self) -> None:
        if isinstance(self.visualizer, MeshcatVisualizer):
            self.visualizer.PublishRecording()


def _check_drawn(plant: PlantSpec) -> None:
    if not isinstance(plant, PlantSpec) or not plant.drawn:
        raise InvalidParameterError("plant", f"plant must be a drawable PlantSpec, got {plant!r}.")


def _recolor(scene_graph: SceneGraph, colors: tuple[Rgba, Rgba]) -> None:
    """Gives the scene's illustration geometry the view's colours: ``colors[0]`` for what is fixed to
    the world (a base, a rail), ``colors[1]`` for what moves (the links)."""
    inspector = scene_graph.model_inspector()
    world = inspector.world_frame_id()
    sources = {inspector.GetName(s): s for s in inspector.GetAllSourceIds()}
    for gid in inspector.GetAllGeometryIds(Role.kIllustration):
        props = IllustrationProperties(inspector.GetIllustrationProperties(gid))
        rgba = colors[0] if inspector.GetFrameId(gid) == world else colors[1]
        props.UpdateProperty("phong", "diffuse", rgba)
        source = sources[inspector.GetOwningSourceName(gid)]
        scene_graph.RemoveRole(source, gid, Role.kIllustration)  # (kReplace warns of a visualizer not yet built)
        scene_graph.AssignRole(source, gid, props, RoleAssign.kNew)


def _system_name(base: str, meshcat: Target) -> str:
    """A view's system name: a live view and a recording may share a diagram."""
    return f"{base}_recording" if isinstance(meshcat, HtmlRecording) else base


def _add_drawing(builder, plant: PlantSpec, state: OutputPort, meshcat: Target, prefix: str, period: float,
                 colors, delete_on_init: bool):
    name = _system_name(prefix, meshcat)
    scene_graph = plant.add_scene(builder, state, name)
    _recolor(scene_graph, colors)
    if isinstance(meshcat, HtmlRecording):
        return SceneGraphRecorder.AddToBuilder(builder, scene_graph, meshcat, prefix=prefix,
                                               publish_period=period, name=f"{name}_recorder")
    params = MeshcatVisualizerParams()
    params.prefix = prefix
    params.publish_period = period
    params.delete_on_initialization_event = delete_on_init
    return MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)


def AddMosaicVisualizer(
    builder: DiagramBuilder,
    *,
    plant: PlantSpec,
    plant_state: OutputPort,
    meshcat: Target,
    responsibility: Optional[OutputPort] = None,
    publish_period: float = 0.04,
) -> MosaicVisualizer:
    """Draws the plant following ``plant_state`` (2-D render mode) and, given ``responsibility``, its λ bars,
    into ``meshcat``: a live ``Meshcat`` or an :class:`HtmlRecording`.

    Choose ``publish_period`` as the controller tick times a power of two (the default 0.04 s is
    4 × 0.01 s): then every publish time is exactly a tick time, the simulator takes no extra step, and
    a watched run is bit-for-bit the run without the visualizer (0.05 s = 5 × 0.01 s is not: its
    publish times miss the ticks by a rounding error, and the chaotic swing-up then diverges).
    """
    _check_drawn(plant)
    _check_target(meshcat)
    xmin, xmax, ymin, ymax = plant.view_bounds
    meshcat.Set2dRenderMode(xmin=xmin, xmax=xmax, ymin=ymin, ymax=ymax)
    visualizer = _add_drawing(builder, plant, plant_state, meshcat, plant.name,
                              check_positive("publish_period", publish_period), LEARNER_COLORS, True)
    bars = None
    if responsibility is not None:
        bars = builder.AddNamedSystem(
            _system_name("responsibility_bars", meshcat),
            ResponsibilityBars(meshcat, responsibility.size(), period=publish_period),
        )
        builder.Connect(responsibility, bars.get_input_port())
    return MosaicVisualizer(meshcat=meshcat, visualizer=visualizer, bars=bars)


def AddTeacherGhost(
    builder: DiagramBuilder,
    *,
    plant: PlantSpec,
    teacher_state: OutputPort,
    meshcat: Target,
    offset: float = -2.4,
    opacity: float = 0.35,
    publish_period: float = 0.04,
) -> TeacherGhost:
    """Adds a lighter, see-through (``opacity``) copy of the plant replaying ``teacher_state``, ``offset`` m
    to the side of the learner. The colour carries the opacity, so a recording keeps it. Call the
    returned ghost's ``Restyle()`` once its geometry exists (after ``Simulator.Initialize``).
    """
    _check_drawn(plant)
    _check_target(meshcat)
    offset = check_range("offset", offset, -100.0, 100.0, unit=" m")
    opacity = check_positive("opacity", opacity)
    if opacity > 1:
        raise InvalidParameterError("opacity", f"opacity must be in (0, 1], got {opacity}.")
    colors = tuple(Rgba(c.r(), c.g(), c.b(), opacity) for c in GHOST_COLORS)
    visualizer = _add_drawing(builder, plant, teacher_state, meshcat, "teacher", publish_period, colors, False)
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


def write_recording(meshcat: Target, path, *, legend: Optional[str] = None) -> Path:
    """Writes the scene and recording of ``meshcat`` (an :class:`HtmlRecording`, or a live Meshcat after
    its ``PublishRecording``) as one standalone HTML page, atomically."""
    html = _check_target(meshcat).StaticHtml()
    if legend:
        html = html.replace("<body>", "<body>" + legend, 1)
    return atomic_write(path, html)
