"""A Meshcat recording without a Meshcat server: the scene and its animation, written as one HTML page.

pydrake's ``Meshcat`` always starts a web server, even when all one wants is the standalone page of
``StaticHtml()``. :class:`HtmlRecording` keeps the same scene (the subset of ``Meshcat``'s methods the
views use: ``SetObject``, ``SetTransform``, ``SetProperty``, ``Set2dRenderMode``, ``HasPath``, ``Delete``)
in memory and writes it with Drake's own viewer page and script (``meshcat.html``, ``meshcat.js`` from
pydrake), its commands inlined; no port is opened. :class:`SceneGraphRecorder` is its ``MeshcatVisualizer``: it
draws a ``SceneGraph``'s illustration geometry and records the frames' poses at each publish.
"""

import json
import uuid
from pathlib import Path
from typing import Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, QueryObject, Rgba, Role, SceneGraph, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from ..core.errors import InvalidParameterError, SimulationFailedError, check_finite_array, check_positive

def _viewer_files() -> tuple[str, str]:
    """Drake's viewer page and script, as installed with pydrake."""
    import pydrake

    share = Path(pydrake.__file__).resolve().parent / "share" / "drake" / "geometry"
    return (share / "meshcat.html").read_text(encoding="utf-8"), (share / "meshcat.js").read_text(encoding="utf-8")


_NAMESPACE = uuid.UUID("6d6f7361-6963-2d64-7261-6b652d726563")  # fixed: the same scene, the same page


def _uuid(*parts) -> str:
    return str(uuid.uuid5(_NAMESPACE, "/".join(map(str, parts))))


def _matrix(X: RigidTransform) -> list[float]:
    """A pose as three.js's column-major 4x4 list."""
    return [float(v) for v in X.GetAsMatrix4().flatten(order="F")]


def _hex(rgba: Rgba) -> int:
    r, g, b = (int(255 * min(max(c, 0.0), 1.0)) for c in (rgba.r(), rgba.g(), rgba.b()))  # as Drake's
    return (r << 16) + (g << 8) + b


def _geometry(shape, gid: str) -> tuple[dict, Optional[list[float]]]:
    """three.js geometry JSON for a Drake shape, and the object matrix that orients it (None: identity)."""
    if isinstance(shape, Box):  # Drake's depth is y, three.js's height is y
        return {"type": "BoxGeometry", "uuid": gid, "width": shape.width(), "height": shape.depth(),
                "depth": shape.height()}, None
    turn = _matrix(RigidTransform(RotationMatrix.MakeXRotation(np.pi / 2)))  # three.js's y is Drake's z
    if isinstance(shape, Cylinder):
        return {"type": "CylinderGeometry", "uuid": gid, "radiusTop": shape.radius(),
                "radiusBottom": shape.radius(), "height": shape.length(), "radialSegments": 50}, turn
    if isinstance(shape, Capsule):
        return {"type": "CapsuleGeometry", "uuid": gid, "radius": shape.radius(), "height": shape.length(),
                "capSegments": 10, "radialSegments": 50}, turn
    if isinstance(shape, Sphere):
        return {"type": "SphereGeometry", "uuid": gid, "radius": shape.radius(), "widthSegments": 20,
                "heightSegments": 20}, None
    if isinstance(shape, Ellipsoid):
        scale = [shape.a(), 0, 0, 0, 0, shape.b(), 0, 0, 0, 0, shape.c(), 0, 0, 0, 0, 1]
        return {"type": "SphereGeometry", "uuid": gid, "radius": 1.0, "widthSegments": 20,
                "heightSegments": 20}, scale
    raise InvalidParameterError(
        "shape", f"shape must be a Box, Capsule, Cylinder, Sphere or Ellipsoid for a recording, got "
        f"{type(shape).__name__}.")


def _path(path) -> str:
    """A Meshcat path, absolute as Drake's ``Meshcat`` makes it (a relative one lives under /drake)."""
    if not isinstance(path, str) or not path.strip("/"):
        raise InvalidParameterError("path", f"path must be a non-empty string such as '/drake/a', got {path!r}.")
    path = path.rstrip("/")
    return path if path.startswith("/") else f"/drake/{path}"


def _finite(name: str, path: str, values, shape=None) -> list[float]:
    """:func:`~mosaic_drake.core.errors.check_finite_array`, the path named in its message."""
    try:
        return check_finite_array(name, values, shape).ravel().tolist()
    except InvalidParameterError as exc:
        raise InvalidParameterError(name, f"{exc} (at {path})") from None


class HtmlRecording:
    """A Meshcat scene and its animation kept in memory, written by :meth:`StaticHtml` as one page.

    It answers the ``Meshcat`` calls the views make; a call with ``time_in_recording`` becomes a key
    frame of the animation (at ``fps`` frames per second; the page plays it once and holds the end).
    Nothing is served: the page needs no connection. A page with an animation shows its time in a
    readout at the top right, under the viewer's controls (``<div id="mosaic-time">``: "t = 1.24 s"), the time the viewer's own
    Animations panel shows, so it follows a replay or a scrub there too.
    """

    _ANIMATED = {"scale": (".scale", "vector")}

    def __init__(self, fps: float = 25.0):
        if isinstance(fps, bool):
            raise InvalidParameterError("fps", f"fps must be a number of frames per second, got {fps!r}.")
        self._fps = check_positive("fps", fps)
        self._commands: dict = {}  # (kind, path, property) -> command, in first-set order
        self._tracks: dict = {}  # path -> {track name: (type, {frame: value})}

    # --- the Meshcat calls ------------------------------------------------------------------------

    def SetObject(self, path: str, shape, rgba: Rgba = Rgba(0.9, 0.9, 0.9, 1.0), *, lit: bool = True) -> None:
        """Draws ``shape`` at ``path`` in ``rgba`` (alpha < 1: see-through); ``lit=False``: unshaded, so the
        colour on screen is exactly ``rgba`` (as in a legend)."""
        path = _path(path)
        if not isinstance(rgba, Rgba):
            raise InvalidParameterError("rgba", f"rgba must be a pydrake Rgba, got {type(rgba).__name__}.")
        geometry, matrix = _geometry(shape, _uuid(path, "geometry"))
        material = {"uuid": _uuid(path, "material"), "type": "MeshPhongMaterial" if lit else "MeshBasicMaterial",
                    "color": _hex(rgba), "opacity": float(rgba.a()), "transparent": rgba.a() < 1.0,
                    "depthWrite": rgba.a() >= 1.0, "side": 2}
        if lit:
            material["reflectivity"] = 0.5
        else:
            material["toneMapped"] = False  # the viewer's tone mapping would lighten it
        obj = {"uuid": _uuid(path, "object"), "type": "Mesh", "geometry": geometry["uuid"],
               "material": material["uuid"]}
        if matrix is not None:
            obj["matrix"] = matrix
        self._set(("set_object", path, None), {
            "type": "set_object", "path": path,
            "object": {"metadata": {"type": "Object", "version": 4.5}, "geometries": [geometry],
                       "materials": [material], "object": obj}})

    def SetTransform(self, path: str, X_ParentPath: RigidTransform, time_in_recording: Optional[float] = None) -> None:
        """Poses ``path`` in its parent; with ``time_in_recording``, as a key frame of the animation."""
        path = _path(path)
        if not isinstance(X_ParentPath, RigidTransform):
            raise InvalidParameterError(
                "X_ParentPath", f"X_ParentPath must be a pydrake RigidTransform, got {type(X_ParentPath).__name__}.")
        matrix = _finite("X_ParentPath", path, _matrix(X_ParentPath))
        if time_in_recording is None:
            self._set(("set_transform", path, None), {"type": "set_transform", "path": path, "matrix": matrix})
            return
        frame = self._frame(time_in_recording)
        q = X_ParentPath.rotation().ToQuaternion()
        self._key(path, ".position", "vector3", frame, matrix[12:15])
        self._key(path, ".quaternion", "quaternion", frame, [q.x(), q.y(), q.z(), q.w()])

    def SetProperty(self, path: str, property: str, value, time_in_recording: Optional[float] = None) -> None:
        """Sets a property of ``path`` (e.g. ``visible``); ``scale`` may also be a key frame."""
        path = _path(path)
        if not isinstance(property, str) or not property:
            raise InvalidParameterError("property", f"property must be a non-empty name, got {property!r}.")
        if time_in_recording is None:
            self._set(("set_property", path, property),
                      {"type": "set_property", "path": path, "property": property, "value": _plain(path, value)})
            return
        if property not in self._ANIMATED:
            raise InvalidParameterError(
                "property", f"property must be one of {sorted(self._ANIMATED)} to animate, got {property!r}.")
        name, kind = self._ANIMATED[property]
        self._key(path, name, kind, self._frame(time_in_recording), _finite("value", path, value, (3,)))

    def Set2dRenderMode(self, X_WC: Optional[RigidTransform] = None, xmin: float = -1.0, xmax: float = 1.0,
                        ymin: float = -1.0, ymax: float = 1.0) -> None:
        """Looks along +y with an orthographic camera spanning [xmin, xmax] × [ymin, ymax] (Drake's 2-D mode)."""
        X_WC = RigidTransform([0.0, -1.0, 0.0]) if X_WC is None else X_WC
        for hidden in ("/Axes", "/Background", "/Grid"):
            self.SetProperty(hidden, "visible", False)
        self.SetTransform("/Cameras/default", X_WC)
        self._set(("set_object", "/Cameras/default/rotated", None), {
            "type": "set_object", "path": "/Cameras/default/rotated",
            "object": {"object": {"type": "OrthographicCamera", "left": xmin, "right": xmax, "top": ymax,
                                  "bottom": ymin, "near": -1000.0, "far": 1000.0, "zoom": 1.0}}})
        self.SetProperty("/Cameras/default/rotated/<object>", "position", [0.0, 0.0, 0.0])

    def HasPath(self, path: str) -> bool:
        path = _path(path)
        drawn = [p for _, p, _ in self._commands] + list(self._tracks)
        return any(_under(p, path) for p in drawn)

    def Delete(self, path: str = "") -> None:
        """Deletes ``path`` and everything under it, its key frames too; as ``Meshcat.Delete``, the
        default ``""`` is ``/drake``, where every view draws (the camera settings stay)."""
        path = "/drake" if path == "" else _path(path)
        self._commands = {key: c for key, c in self._commands.items() if not _under(key[1], path)}
        self._tracks = {p: tracks for p, tracks in self._tracks.items() if not _under(p, path)}

    # --- the page ---------------------------------------------------------------------------------

    def StaticHtml(self) -> str:
        """The scene and its animation as one standalone HTML page (Drake's viewer, inlined)."""
        html, script = _viewer_files()
        begin, end = "<!-- CONNECTION BLOCK BEGIN -->", "<!-- CONNECTION BLOCK END -->"
        head, _, rest = html.partition(begin)
        _, _, tail = rest.partition(end)
        if not tail:
            raise RuntimeError("pydrake's meshcat.html has no connection block to replace (a new Drake?).")
        commands = list(self._commands.values())
        if self._tracks:
            commands.append(self._animation())
        calls = "\n".join(f"viewer.handle_command({_js(c)});" for c in commands)
        if self._tracks:
            calls += "\n" + _TIME_SCRIPT
            head = head.replace("<body>", "<body>\n" + _TIME_READOUT, 1)
        page = head + "// The recorded scene (mosaic_drake's HtmlRecording): no connection.\n" + calls + "\n" + tail
        tag = '<script type="text/javascript" src="meshcat.js"></script>'
        if tag not in page:
            raise RuntimeError("pydrake's meshcat.html does not load meshcat.js as expected (a new Drake?).")
        return page.replace(tag, "<script>\n" + script.replace("</script", "<\\/script") + "\n</script>", 1)

    # --- helpers ----------------------------------------------------------------------------------

    def _set(self, key, command) -> None:
        self._commands.pop(key, None)  # a later call wins, and runs after what it may depend on
        self._commands[key] = command

    def _frame(self, t: float) -> int:
        return int(round(check_positive("time_in_recording", t, allow_zero=True) * self._fps))

    def _key(self, path, name, kind, frame, value) -> None:
        self._tracks.setdefault(path, {}).setdefault(name, (kind, {}))[1][frame] = value

    def _animation(self) -> dict:
        animations = []
        for path, tracks in self._tracks.items():
            animations.append({"path": path, "clip": {"fps": self._fps, "name": "default", "tracks": [
                {"name": name, "type": kind,
                 "keys": [{"time": f, "value": v} for f, v in sorted(keys.items())]}
                for name, (kind, keys) in tracks.items()]}})
        return {"type": "set_animation", "animations": animations,
                "options": {"play": True, "loopMode": 2201, "repetitions": 1, "clampWhenFinished": True}}


#: The time readout of a page with an animation, and the script that keeps it at the animation's time.
_TIME_READOUT = ('<div id="mosaic-time" style="position:fixed;top:28px;right:8px;z-index:10;'
                 'background:rgba(255,255,255,.85);font:15px monospace;padding:4px 8px;border-radius:4px">'
                 't = 0.00 s</div>')
_TIME_SCRIPT = """// The time readout: the animation's time, as the viewer's Animations panel shows it.
(function () {
  var readout = document.getElementById("mosaic-time");
  function show() { readout.textContent = "t = " + Number(viewer.animator.time || 0).toFixed(2) + " s"; }
  show();
  setInterval(show, 40);
})();"""


def _under(path: str, root: str) -> bool:
    return path == root or path.startswith(root + "/")


def _plain(path: str, value):
    """A property's value as JSON: a flag, a name, a number or a list of numbers (finite)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, str):
        return value
    numbers = _finite("value", path, value)
    return numbers[0] if np.ndim(value) == 0 else numbers


def pose_in_world(query: QueryObject, frame_id, t: float, where: str) -> RigidTransform:
    """The pose of ``frame_id`` from ``query``; a state that is not finite (``SceneGraph`` refuses a
    non-finite pose input, or the pose holds one) raises
    :class:`~mosaic_drake.core.errors.SimulationFailedError` naming ``where`` is drawn and the time ``t``."""
    try:
        X = query.GetPoseInWorld(frame_id)
    except SimulationFailedError:
        raise
    except RuntimeError as exc:
        if "non-finite" not in str(exc):
            raise
        raise SimulationFailedError(f"The scene drawn at {where} is not finite at t = {t:.2f} s: {exc}") from exc
    if not np.all(np.isfinite(X.GetAsMatrix4())):
        raise SimulationFailedError(f"The scene drawn at {where} is not finite at t = {t:.2f} s.")
    return X


def _js(command: dict) -> str:
    """A command as a JavaScript literal that no name in it can end or reopen the page's script element:
    every ``<`` is written as ``\\u003c`` (a ``<!--<script>`` in a name would otherwise swallow the page)."""
    return json.dumps(command, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")


class SceneGraphRecorder(LeafSystem):
    """Records a ``SceneGraph``'s illustration geometry into an :class:`HtmlRecording` (a
    ``MeshcatVisualizer`` for a page without a server).

    .. pydrake_system::

        name: SceneGraphRecorder
        input_ports:
        - query_object

    At initialization it draws every geometry with an illustration role under ``/drake/<prefix>``
    (frame, then geometry name, as ``MeshcatVisualizer`` names them) in its ``phong`` ``diffuse``
    colour; every ``publish_period`` s (and when forced) it stores the frames' poses in the world as key
    frames. A pose that
    is not finite stops the simulation with :class:`~mosaic_drake.core.errors.SimulationFailedError`.
    """

    def __init__(self, recording: HtmlRecording, *, prefix: str = "visualizer", publish_period: float = 0.04):
        super().__init__()
        if not isinstance(recording, HtmlRecording):
            raise InvalidParameterError(
                "recording", f"recording must be an HtmlRecording, got {type(recording).__name__}.")
        self._recording = recording
        self._prefix = f"/drake/{prefix}"
        self._frames: dict = {}  # FrameId -> path
        self._query = self.DeclareAbstractInputPort("query_object", AbstractValue.Make(QueryObject()))
        self.DeclareInitializationPublishEvent(self._draw)
        self.DeclarePeriodicPublishEvent(check_positive("publish_period", publish_period), 0.0, self._record)
        self.DeclareForcedPublishEvent(self._record)  # as MeshcatVisualizer's

    @staticmethod
    def AddToBuilder(builder: DiagramBuilder, scene_graph: SceneGraph, recording: HtmlRecording, *,
                     prefix: str = "visualizer", publish_period: float = 0.04,
                     name: Optional[str] = None) -> "SceneGraphRecorder":
        """Adds a recorder of ``scene_graph`` (named ``name``, default ``<prefix>_recorder``) and connects it.

        Every illustration shape the scene holds now must be one a recording draws (checked here, not
        when the simulation starts)."""
        inspector = scene_graph.model_inspector()
        for gid in inspector.GetAllGeometryIds(Role.kIllustration):
            _geometry(inspector.GetShape(gid), "")
        recorder = builder.AddNamedSystem(
            name or f"{prefix}_recorder", SceneGraphRecorder(recording, prefix=prefix, publish_period=publish_period))
        builder.Connect(scene_graph.get_query_output_port(), recorder.get_input_port())
        return recorder

    def _frame_path(self, inspector, frame_id) -> str:
        if frame_id == inspector.world_frame_id():
            return self._prefix
        return f"{self._prefix}/{inspector.GetName(frame_id).replace('::', '/')}"

    def _draw(self, context):
        inspector = self._query.Eval(context).inspector()
        self._frames = {}
        drawn = inspector.GetAllGeometryIds(Role.kIllustration)
        for gid in sorted(drawn, key=lambda g: (inspector.GetName(inspector.GetFrameId(g)), inspector.GetName(g))):
            frame_id = inspector.GetFrameId(gid)
            frame = self._frame_path(inspector, frame_id)
            if frame_id != inspector.world_frame_id():
                self._frames[frame_id] = frame
            path = f"{frame}/{inspector.GetName(gid).replace('::', '/')}"
            props = inspector.GetIllustrationProperties(gid)
            rgba = props.GetPropertyOrDefault("phong", "diffuse", Rgba(0.9, 0.9, 0.9, 1.0))
            self._recording.SetObject(path, inspector.GetShape(gid), rgba)
            self._recording.SetTransform(path, inspector.GetPoseInFrame(gid))
        self._record(context)

    def _record(self, context):
        query = self._query.Eval(context)
        t = context.get_time()
        poses = {path: pose_in_world(query, frame_id, t, self._prefix) for frame_id, path in self._frames.items()}
        for path, X in poses.items():  # all checked first: no frame keyed alone
            self._recording.SetTransform(path, X, t)
