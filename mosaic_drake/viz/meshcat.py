"""Watching MOSAIC in Meshcat: the plant, its responsibility bars, and a teacher's ghost.

Every view draws into a *target*: Drake's ``Meshcat`` for a live browser (``meshcat.web_url()``), or an
:class:`~mosaic_drake.viz.recording.HtmlRecording` for a standalone HTML page written without any
server (:func:`write_recording`). :func:`AddMosaicVisualizer` draws a plant and adds a
:class:`ResponsibilityBars` system that draws λ_1 … λ_n as bars in the modules' colours beside it. The
plant is either a :class:`~mosaic_drake.plants.base.PlantSpec` following a state port (the acrobot:
Drake's ``AcrobotGeometry``; 2-D render mode, neutral greys) or any ``SceneGraph`` of the diagram, e.g.
a ``MultibodyPlant``'s. :func:`AddTeacherGhost` adds a second, lighter and see-through copy replaying a
teacher beside it.

Everything a view draws lives under one path inside ``/drake`` (``/drake/mosaic`` by default:
``…/acrobot``, ``…/responsibility``, ``…/teacher``), so ``Meshcat.Delete()`` (or
:meth:`HtmlRecording.Delete`) clears it all. A state that stops being finite stops the simulation with
:class:`~mosaic_drake.core.errors.SimulationFailedError` before any view draws it.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Union

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (Box, IllustrationProperties, Meshcat, MeshcatVisualizer, MeshcatVisualizerParams,
                              QueryObject, Rgba, Role, RoleAssign, SceneGraph)
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder, LeafSystem, OutputPort

from ..core.errors import (InvalidParameterError, SimulationFailedError, check_finite_array, check_int,
                           check_positive, check_range)
from ..storage.files import atomic_write
from ..plants import PlantSpec
from .recording import HtmlRecording, SceneGraphRecorder, pose_in_world
from .style import GHOST_COLORS, LEARNER_COLORS, module_color

#: Where a view draws: a live ``Meshcat`` or a server-less :class:`HtmlRecording`.
Target = Union[Meshcat, HtmlRecording]

#: The path inside ``/drake`` the views draw under unless told otherwise.
DEFAULT_PREFIX = "mosaic"

_BAR_WIDTH = 0.25  # m
_BAR_HEIGHT = 1.5  # m at λ = 1
_BARS_ORIGIN = (2.4, 0.0, -1.9)  # m, the left bar's base, beside the acrobot
#: The λ values the bars' scale marks: a tick on the axis left of the bars and a line behind them.
SCALE_TICKS = (0.0, 0.5, 1.0)
_SCALE_COLOR = Rgba(0.35, 0.35, 0.35, 1.0)


def _check_target(meshcat) -> Target:
    if not isinstance(meshcat, (Meshcat, HtmlRecording)):
        raise InvalidParameterError(
            "meshcat", f"meshcat must be a pydrake Meshcat or an HtmlRecording, got {type(meshcat).__name__}.")
    return meshcat


def _check_prefix(prefix) -> str:
    """A path relative to ``/drake`` (``"mosaic"``, ``"runs/a"``): the views draw at ``/drake/<prefix>``."""
    parts = prefix.split("/") if isinstance(prefix, str) else []
    if not parts or any(not p or p in (".", "..") for p in parts):
        raise InvalidParameterError(
            "prefix", f"prefix must be a relative path inside /drake such as 'mosaic', got {prefix!r}.")
    return prefix


def _check_port(name: str, port) -> OutputPort:
    if not isinstance(port, OutputPort):
        raise InvalidParameterError(name, f"{name} must be a pydrake OutputPort, got {type(port).__name__}.")
    return port


class ResponsibilityBars(LeafSystem):
    """Draws λ as n coloured bars in Meshcat, live or into a recording.

    .. pydrake_system::

        name: ResponsibilityBars
        input_ports:
        - responsibility

    A periodic publish (every ``period`` s; also at initialization and when forced) scales bar i
    (module i's colour, left to right, at ``path/module_i``, ``origin`` the left bar's base [m]) to height
    λ_i·1.5 m at the context's time (a key frame of an :class:`HtmlRecording`, or of a live Meshcat's
    recording while it records). A grey scale stands beside them, at ``path/scale``: a vertical axis
    left of the first bar with a tick at each of :data:`SCALE_TICKS` (λ = 0, 0.5, 1) and a thin line
    at each behind the bars. In a recording the bars are unshaded, so they show exactly the
    legend's colours. A λ that is not finite stops the simulation with
    :class:`~mosaic_drake.core.errors.SimulationFailedError`.
    """

    def __init__(self, meshcat: Target, num_modules: int, *, period: float = 0.04,
                 path: str = f"/drake/{DEFAULT_PREFIX}/responsibility", origin=_BARS_ORIGIN):
        super().__init__()
        self._meshcat = _check_target(meshcat)
        self._n = check_int("num_modules", num_modules, minimum=1)
        self._path = path
        self._origin = check_finite_array("origin", origin, (3,))
        self._lam = self.DeclareVectorInputPort("responsibility", self._n)
        self.DeclarePeriodicPublishEvent(check_positive("period", period), 0.0, self._publish)
        self.DeclareInitializationPublishEvent(self._publish)
        self.DeclareForcedPublishEvent(self._publish)
        flat = {"lit": False} if isinstance(meshcat, HtmlRecording) else {}
        for i in range(self._n):
            r, g, b = module_color(i + 1)
            meshcat.SetObject(self._bar(i), Box(_BAR_WIDTH, 0.05, 1.0), Rgba(r, g, b, 1.0), **flat)
            base = Box(_BAR_WIDTH, 0.05, 0.02)
            meshcat.SetObject(f"{path}/base_{i + 1}", base, Rgba(0.2, 0.2, 0.2, 1.0))
            meshcat.SetTransform(f"{path}/base_{i + 1}", RigidTransform(self._x(i) + [0, 0, -0.01]))
        self._draw_scale(meshcat, flat)

    def _draw_scale(self, meshcat, flat) -> None:
        """The axis, its ticks and the lines behind the bars (y > 0 is behind, seen from the camera)."""
        scale = f"{self._path}/scale"
        left = self._origin[0] - _BAR_WIDTH / 2 - 0.12
        right = self._x(self._n - 1)[0] + _BAR_WIDTH / 2
        z0 = self._origin[2]
        meshcat.SetObject(f"{scale}/axis", Box(0.02, 0.02, _BAR_HEIGHT), _SCALE_COLOR, **flat)
        meshcat.SetTransform(f"{scale}/axis", RigidTransform([left, self._origin[1], z0 + _BAR_HEIGHT / 2]))
        for value in SCALE_TICKS:
            z = z0 + value * _BAR_HEIGHT
            name = f"{value:g}".replace(".", "_")
            meshcat.SetObject(f"{scale}/tick_{name}", Box(0.1, 0.02, 0.02), _SCALE_COLOR, **flat)
            meshcat.SetTransform(f"{scale}/tick_{name}", RigidTransform([left - 0.04, self._origin[1], z]))
            width = right - left
            meshcat.SetObject(f"{scale}/line_{name}", Box(width, 0.01, 0.008), _SCALE_COLOR, **flat)
            meshcat.SetTransform(f"{scale}/line_{name}",
                                 RigidTransform([(left + right) / 2, self._origin[1] + 0.1, z]))

    def _bar(self, i: int) -> str:
        return f"{self._path}/module_{i + 1}"

    def _x(self, i: int) -> np.ndarray:
        return self._origin + np.array([i * (_BAR_WIDTH + 0.1), 0.0, 0.0])

    def _publish(self, context):
        lam = self._lam.Eval(context)
        t = context.get_time()
        if not np.all(np.isfinite(lam)):
            raise SimulationFailedError(
                f"The responsibility drawn at {self._path} is not finite at t = {t:.2f} s: {np.asarray(lam).tolist()}.")
        for i in range(self._n):
            height = max(float(lam[i]), 1e-3) * _BAR_HEIGHT
            self._meshcat.SetTransform(self._bar(i), RigidTransform(self._x(i) + [0, 0, height / 2]), t)
            self._meshcat.SetProperty(self._bar(i), "scale", [1.0, 1.0, height], t)


class ScenePoseCheck(LeafSystem):
    """Stops the simulation before a live view draws a scene whose poses are not finite.

    .. pydrake_system::

        name: ScenePoseCheck
        input_ports:
        - query_object

    Publishes at initialization, every ``period`` s and when forced (added before the
    ``MeshcatVisualizer`` it guards, it publishes first): it asks the ``SceneGraph`` for the pose of
    every frame with illustration geometry and raises
    :class:`~mosaic_drake.core.errors.SimulationFailedError` where ``SceneGraph`` would refuse it (a
    ``RuntimeError``) or draw NaN. (A recording's :class:`SceneGraphRecorder` checks its poses itself.)
    """

    def __init__(self, *, period: float = 0.04, where: str = f"/drake/{DEFAULT_PREFIX}"):
        super().__init__()
        self._where = where
        self._query = self.DeclareAbstractInputPort("query_object", AbstractValue.Make(QueryObject()))
        self.DeclarePeriodicPublishEvent(check_positive("period", period), 0.0, self._check)
        self.DeclareInitializationPublishEvent(self._check)
        self.DeclareForcedPublishEvent(self._check)  # as MeshcatVisualizer's

    def _check(self, context):
        query = self._query.Eval(context)
        inspector = query.inspector()
        world = inspector.world_frame_id()
        frames = {inspector.GetFrameId(g) for g in inspector.GetAllGeometryIds(Role.kIllustration)} - {world}
        for frame_id in frames:
            pose_in_world(query, frame_id, context.get_time(), self._where)


@dataclass(frozen=True)
class TeacherGhost:
    """The teacher's plant :func:`AddTeacherGhost` added."""

    meshcat: Target
    visualizer: Union[MeshcatVisualizer, SceneGraphRecorder]
    offset: float
    opacity: float
    path: str = f"/drake/{DEFAULT_PREFIX}/teacher"

    def Restyle(self) -> None:
        """Re-applies the offset (call after the geometry exists, e.g. after Initialize: a live view
        deletes and redraws it there)."""
        self.meshcat.SetTransform(self.path, RigidTransform([self.offset, 0.0, 0.0]))


@dataclass(frozen=True)
class MosaicVisualizer:
    """The systems :func:`AddMosaicVisualizer` added; ``path`` is where they draw (``/drake/<prefix>``)."""

    meshcat: Target
    visualizer: Union[MeshcatVisualizer, SceneGraphRecorder]
    bars: Optional[ResponsibilityBars]
    path: str = f"/drake/{DEFAULT_PREFIX}"

    def StartRecording(self) -> None:
        """A live Meshcat starts its own recording; an :class:`HtmlRecording` always records."""
        if isinstance(self.visualizer, MeshcatVisualizer):
            self.visualizer.StartRecording(set_transforms_while_recording=False)

    def PublishRecording(self) -> None:
        if isinstance(self.visualizer, MeshcatVisualizer):
            self.visualizer.PublishRecording()

    def Delete(self) -> None:
        """Removes everything this view (and a ghost under the same prefix) drew from its target."""
        self.meshcat.Delete(self.path)


def _check_drawn(plant: PlantSpec) -> None:
    if not isinstance(plant, PlantSpec) or not plant.drawn:
        raise InvalidParameterError("plant", f"plant must be a drawable PlantSpec, got {plant!r}.")


def _check_colors(colors):
    if colors is None:
        return None
    if not (isinstance(colors, (tuple, list)) and len(colors) == 2 and all(isinstance(c, Rgba) for c in colors)):
        raise InvalidParameterError(
            "colors", f"colors must be two pydrake Rgba (fixed to the world, moving), got {colors!r}.")
    return tuple(colors)


def _check_bounds(view_bounds):
    if view_bounds is None:
        return None
    xmin, xmax, ymin, ymax = check_finite_array("view_bounds", view_bounds, (4,)).tolist()
    if not (xmin < xmax and ymin < ymax):
        raise InvalidParameterError(
            "view_bounds", f"view_bounds must be (xmin, xmax, ymin, ymax) with xmin < xmax and ymin < ymax, "
            f"got {tuple(view_bounds)!r}.")
    return xmin, xmax, ymin, ymax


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


def _system_name(base: str, meshcat: Target, prefix: str = DEFAULT_PREFIX) -> str:
    """A view's system name: a live view and a recording may share a diagram, and so may views under
    different prefixes."""
    if prefix != DEFAULT_PREFIX:
        base = f"{prefix.replace('/', '_')}_{base}"
    return f"{base}_recording" if isinstance(meshcat, HtmlRecording) else base


def _draw_scene(builder, scene_graph: SceneGraph, meshcat: Target, path: str, name: str, period: float,
                delete_on_init: bool):
    """Draws ``scene_graph`` at ``/drake/<path>``; a live view checks the poses are finite first (a
    recording's recorder checks them itself)."""
    if isinstance(meshcat, HtmlRecording):
        return SceneGraphRecorder.AddToBuilder(builder, scene_graph, meshcat, prefix=path,
                                               publish_period=period, name=f"{name}_recorder")
    # Added first, so it publishes before the visualizer.
    check = builder.AddNamedSystem(f"{name}_pose_check", ScenePoseCheck(period=period, where=f"/drake/{path}"))
    builder.Connect(scene_graph.get_query_output_port(), check.get_input_port())
    params = MeshcatVisualizerParams()
    params.prefix = path
    params.publish_period = period
    params.delete_on_initialization_event = delete_on_init
    return MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)


def AddMosaicVisualizer(
    builder: DiagramBuilder,
    *,
    meshcat: Target,
    plant: Optional[PlantSpec] = None,
    plant_state: Optional[OutputPort] = None,
    scene_graph: Optional[SceneGraph] = None,
    responsibility: Optional[OutputPort] = None,
    prefix: str = DEFAULT_PREFIX,
    publish_period: float = 0.04,
    view_bounds: Optional[tuple[float, float, float, float]] = None,
    colors: Optional[tuple[Rgba, Rgba]] = None,
    bars_origin=_BARS_ORIGIN,
) -> MosaicVisualizer:
    """Draws a plant and, given ``responsibility``, its λ bars into ``meshcat``: a live ``Meshcat`` or
    an :class:`HtmlRecording`, all under ``/drake/<prefix>``.

    The plant is one of:

    * ``plant`` (a drawable :class:`~mosaic_drake.plants.base.PlantSpec`) and ``plant_state`` (the port
      its geometry follows): a scene of its own is added, drawn at ``/drake/<prefix>/<plant.name>`` in
      ``colors`` (default: neutral greys), in its ``view_bounds`` (default: the spec's).
    * ``scene_graph``: any ``SceneGraph`` already in ``builder`` (e.g. a ``MultibodyPlant``'s), drawn
      at ``/drake/<prefix>/plant`` in its own colours, or ``colors`` (fixed to the world, moving; this
      changes the scene's illustration colours); ``view_bounds`` (xmin, xmax, ymin, ymax) [m] sets
      Meshcat's 2-D mode (default: the camera is left as it is).

    ``responsibility`` is any vector output port (n ≥ 1 entries): bar i, in module i's colour, at
    ``/drake/<prefix>/responsibility/module_i``, the left bar's base at ``bars_origin`` [m].

    Choose ``publish_period`` as the controller tick times a power of two (the default 0.04 s is
    4 × 0.01 s): then every publish time is exactly a tick time, the simulator takes no extra step, and
    a watched run is bit-for-bit the run without the visualizer (0.05 s = 5 × 0.01 s is not: its
    publish times miss the ticks by a rounding error, and the chaotic swing-up then diverges).

    A plant state (or a λ) that is not finite stops the simulation with
    :class:`~mosaic_drake.core.errors.SimulationFailedError` before any view draws it.
    """
    _check_target(meshcat)
    prefix = _check_prefix(prefix)
    period = check_positive("publish_period", publish_period)
    colors = _check_colors(colors)
    bounds = _check_bounds(view_bounds)
    bars_origin = check_finite_array("bars_origin", bars_origin, (3,))
    if responsibility is not None:
        _check_port("responsibility", responsibility)
    if (plant is None) == (scene_graph is None):
        raise InvalidParameterError(
            "scene_graph", "Give either plant= (a PlantSpec) with plant_state=, or scene_graph= (any SceneGraph).")
    if plant is not None:  # everything is checked before anything is added
        _check_drawn(plant)
        state = _check_port("plant_state", plant_state)
        name = _system_name(plant.name, meshcat, prefix)
        scene_graph = plant.add_scene(builder, state, name)
        colors = LEARNER_COLORS if colors is None else colors
        bounds = plant.view_bounds if bounds is None else bounds
        path = f"{prefix}/{plant.name}"
    else:
        if not isinstance(scene_graph, SceneGraph):
            raise InvalidParameterError(
                "scene_graph", f"scene_graph must be a pydrake SceneGraph, got {type(scene_graph).__name__}.")
        if plant_state is not None:
            raise InvalidParameterError(
                "plant_state", "plant_state goes with plant=; a scene_graph's geometry follows its own sources.")
        name = _system_name("plant", meshcat, prefix)
        path = f"{prefix}/plant"
    if colors is not None:
        _recolor(scene_graph, colors)
    if bounds is not None:
        xmin, xmax, ymin, ymax = bounds
        meshcat.Set2dRenderMode(xmin=xmin, xmax=xmax, ymin=ymin, ymax=ymax)
    visualizer = _draw_scene(builder, scene_graph, meshcat, path, name, period, True)
    bars = None
    if responsibility is not None:
        bars = builder.AddNamedSystem(
            _system_name("responsibility_bars", meshcat, prefix),
            ResponsibilityBars(meshcat, responsibility.size(), period=period,
                               path=f"/drake/{prefix}/responsibility", origin=bars_origin),
        )
        builder.Connect(responsibility, bars.get_input_port())
    return MosaicVisualizer(meshcat=meshcat, visualizer=visualizer, bars=bars, path=f"/drake/{prefix}")


def AddTeacherGhost(
    builder: DiagramBuilder,
    *,
    plant: PlantSpec,
    teacher_state: OutputPort,
    meshcat: Target,
    offset: float = -2.4,
    opacity: float = 0.35,
    publish_period: float = 0.04,
    prefix: str = DEFAULT_PREFIX,
) -> TeacherGhost:
    """Adds a lighter, see-through (``opacity``) copy of the plant replaying ``teacher_state``, ``offset`` m
    to the side of the learner, at ``/drake/<prefix>/teacher``. The colour carries the opacity, so a
    recording keeps it. Call the returned ghost's ``Restyle()`` once its geometry exists (after
    ``Simulator.Initialize``).
    """
    _check_drawn(plant)
    _check_target(meshcat)
    prefix = _check_prefix(prefix)
    state = _check_port("teacher_state", teacher_state)
    offset = check_range("offset", offset, -100.0, 100.0, unit=" m")
    opacity = check_positive("opacity", opacity)
    if opacity > 1:
        raise InvalidParameterError("opacity", f"opacity must be in (0, 1], got {opacity}.")
    period = check_positive("publish_period", publish_period)
    colors = tuple(Rgba(c.r(), c.g(), c.b(), opacity) for c in GHOST_COLORS)
    name = _system_name("teacher", meshcat, prefix)
    scene_graph = plant.add_scene(builder, state, name)
    _recolor(scene_graph, colors)
    path = f"{prefix}/teacher"
    visualizer = _draw_scene(builder, scene_graph, meshcat, path, name, period, False)
    ghost = TeacherGhost(meshcat=meshcat, visualizer=visualizer, offset=offset, opacity=opacity,
                         path=f"/drake/{path}")
    ghost.Restyle()
    return ghost


_LEGEND = """<div style="position:fixed;top:8px;left:8px;z-index:10;background:rgba(255,255,255,.85);
font:13px sans-serif;padding:6px 10px;border-radius:4px">
<b>{title}</b><br>responsibility λ (bars, right; grey ticks at λ = 0, 0.5, 1):<br>{rows}</div>"""


_COLOR_NAMES = ["orange", "blue", "green", "purple", "yellow", "cyan"]


def _named(i: int, names) -> str:
    return f" ({names[i - 1]})" if i <= len(names) else ""


def legend_text(num_modules: int, names=(), plant: str = "plant") -> str:
    """The legend in words, for a live view (the browser shows no HTML legend there); ``names``: the
    modules' names (a plant's ``module_names``), ``plant``: its name."""
    rows = [f"module {i} {_COLOR_NAMES[(i - 1) % len(_COLOR_NAMES)]}{_named(i, names)}"
            for i in range(1, num_modules + 1)]
    return (f"λ bars, right of the {plant}, left to right: " + ", ".join(rows)
            + "; the grey ticks beside them mark λ = 0, 0.5 and 1")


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
