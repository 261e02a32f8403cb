"""The server-less recording (HtmlRecording) against Drake's own Meshcat: the same objects, the same
key frames, and a page that needs no connection."""

import base64
import json
import re

import msgpack
import numpy as np
import pytest
from pydrake.geometry import Box, Cylinder, HalfSpace, Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform, RollPitchYaw

from mosaic_drake.core.errors import InvalidParameterError
from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner
from mosaic_drake.viz.recording import HtmlRecording, SceneGraphRecorder


def drake_commands(meshcat: Meshcat) -> list[dict]:
    """The commands Drake's StaticHtml inlines (msgpack in base64 data URLs)."""
    found = []
    for blob in re.findall(r'base64,([A-Za-z0-9+/=]+)"', meshcat.StaticHtml()):
        try:
            found.append(msgpack.unpackb(base64.b64decode(blob), raw=False, strict_map_key=False))
        except Exception:  # the page also inlines script and wasm assets this way
            continue
    return [c for c in found if isinstance(c, dict) and "type" in c]


def our_commands(recording: HtmlRecording) -> list[dict]:
    page = recording.StaticHtml()
    return [json.loads(c) for c in re.findall(r"viewer\.handle_command\((\{.*\})\);", page)]


def by_path(commands, kind) -> dict:
    return {c["path"]: c for c in commands if c["type"] == kind}


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat()


SHAPES = {"box": Box(0.3, 0.2, 0.1), "cylinder": Cylinder(0.05, 1.0), "sphere": Sphere(0.2)}


@pytest.mark.parametrize("alpha", [1.0, 0.35])
@pytest.mark.parametrize("name", sorted(SHAPES))
def test_objects_are_drakes(meshcat, name, alpha):
    rgba = Rgba(0.85, 0.33, 0.10, alpha)
    path = f"/shapes/{name}_{int(alpha * 100)}"
    meshcat.SetObject(path, SHAPES[name], rgba)
    recording = HtmlRecording()
    recording.SetObject(path, SHAPES[name], rgba)
    theirs = by_path(drake_commands(meshcat), "set_object")[path]["object"]
    ours = by_path(our_commands(recording), "set_object")[path]["object"]
    (g_theirs,), (g_ours,) = theirs["geometries"], ours["geometries"]
    assert g_ours["type"] == g_theirs["type"]
    for key in ("width", "height", "depth", "radius", "radiusTop", "radiusBottom"):
        assert g_ours.get(key) == pytest.approx(g_theirs.get(key)), key
    np.testing.assert_allclose(ours["object"].get("matrix", np.eye(4).ravel()),
                               theirs["object"].get("matrix", np.eye(4).ravel()), atol=1e-12)
    (m_theirs,), (m_ours,) = theirs["materials"], ours["materials"]
    assert (m_ours["color"], m_ours["transparent"]) == (m_theirs["color"], m_theirs["transparent"])
    assert m_ours["opacity"] == pytest.approx(m_theirs["opacity"])


def test_static_poses_are_drakes(meshcat):
    X = RigidTransform(RollPitchYaw(0.3, -0.2, 1.1), [0.5, -1.0, 2.0])
    meshcat.SetTransform("/poses/a", X)
    recording = HtmlRecording()
    recording.SetTransform("/poses/a", X)
    np.testing.assert_allclose(by_path(our_commands(recording), "set_transform")["/poses/a"]["matrix"],
                               by_path(drake_commands(meshcat), "set_transform")["/poses/a"]["matrix"], atol=1e-12)


def tracks(command) -> dict:
    return {(a["path"], t["name"]): {k["time"]: k["value"] for k in t["keys"]}
            for a in command["animations"] for t in a["clip"]["tracks"]}


def test_a_run_records_the_key_frames_drakes_recording_holds():
    live = Meshcat()
    recording = HtmlRecording()
    SwingUpRunner(SwingUpConfig(duration=2.0), meshcat=live, recording=recording).run(record=True)
    (theirs,) = [c for c in drake_commands(live) if c["type"] == "set_animation"]
    (ours,) = [c for c in our_commands(recording) if c["type"] == "set_animation"]
    theirs, ours = tracks(theirs), tracks(ours)
    links = [k for k in theirs if k[0].startswith("/drake/mosaic/acrobot/")]
    bars = [k for k in theirs if k[0].startswith("/drake/mosaic/responsibility/")]
    assert len(links) == 4 and len(bars) == 12  # 2 links x (position, quaternion); 4 bars x 3
    # Publish k happens at t_k = k·0.04 s. We key it at frame round(t_k·25) = k; Drake floors t_k·25,
    # so a publish at 28.999… frames lands on frame 28 (the later one wins) and frame 29 stays empty.
    drake_frame = {k: int(np.floor(k * 0.04 * 25.0)) for k in range(51)}
    expected = {f: max(k for k, g in drake_frame.items() if g == f) for f in set(drake_frame.values())}
    assert len(expected) < 51  # the case the model is for does occur
    for key in links + bars:
        assert sorted(ours[key]) == list(range(51)), key  # 2 s at 25 frames/s, one key per publish
        assert sorted(theirs[key]) == sorted(expected), key
        for frame, value in theirs[key].items():
            q, mine = np.asarray(value), np.asarray(ours[key][expected[frame]])
            # a quaternion and its negative are the same rotation
            assert np.allclose(mine, q, atol=1e-12) or (
                key[1] == ".quaternion" and np.allclose(mine, -q, atol=1e-12)), (key, frame)


def test_the_page_needs_no_server_and_is_the_same_for_the_same_run():
    pages = []
    for _ in range(2):
        recording = HtmlRecording()
        SwingUpRunner(SwingUpConfig(duration=1.0), recording=recording).run()
        pages.append(recording.StaticHtml())
    assert pages[0] == pages[1]
    assert "make_connection(" not in pages[0] and 'src="meshcat.js"' not in pages[0]
    assert pages[0].count("<script") == pages[0].count("</script>")


def test_no_name_can_end_the_script():
    recording = HtmlRecording()
    recording.SetObject("/a/<!--<script>/</script>", Box(1, 1, 1))
    page = recording.StaticHtml()
    calls = page[page.index("// The recorded scene"):]
    calls = calls[:calls.index("</script>")]
    assert "<" not in calls
    (command,) = [c for c in our_commands(recording) if c["type"] == "set_object"]
    assert command["path"] == "/a/<!--<script>/</script>"


def test_relative_paths_go_where_drakes_go(meshcat):
    recording = HtmlRecording()
    for view in (meshcat, recording):
        view.SetObject("relative/thing", Box(1, 1, 1))
    assert recording.HasPath("/drake/relative/thing") and meshcat.HasPath("/drake/relative/thing")


def test_bad_calls_are_refused_by_name():
    recording = HtmlRecording()
    refusals = [  # (the call, the parameter it names, what the message says), in this order
        (lambda: recording.SetObject("/a", HalfSpace()), "shape", "shape must be a Box, Capsule"),
        (lambda: recording.SetObject("/a", Box(1, 1, 1), (1, 0, 0, 1)), "rgba", "rgba must be a pydrake Rgba"),
        (lambda: recording.SetProperty("/a", "visible", False, 1.0), "property",
         r"property must be one of \['scale'\] to animate"),
        (lambda: recording.SetTransform("/a", RigidTransform(), -1.0), "time_in_recording",
         "time_in_recording must be finite and >= 0"),
        (lambda: recording.SetTransform("/a", RigidTransform(), float("nan")), "time_in_recording",
         "time_in_recording must be finite and >= 0"),
        (lambda: HtmlRecording(fps=0.0), "fps", "fps must be finite and > 0"),
        (lambda: SceneGraphRecorder(Meshcat()), "recording", "recording must be an HtmlRecording"),
        (lambda: SwingUpRunner(SwingUpConfig(duration=1.0), recording=Meshcat()), "recording",
         "recording must be an HtmlRecording"),
        (lambda: SwingUpRunner(SwingUpConfig(duration=1.0), meshcat=HtmlRecording(), recording=HtmlRecording()),
         "meshcat", "meshcat must be a pydrake Meshcat"),
        *[(lambda path=path: recording.SetObject(path, Box(1, 1, 1)), "path", "path must be a non-empty string")
          for path in (None, 7, "", "/")],
        (lambda: recording.SetTransform("/a", RigidTransform([np.nan, 0, 0]), 1.0), "X_ParentPath",
         "X_ParentPath must be finite"),
        (lambda: recording.SetProperty("/a", "scale", [1.0, np.inf, 1.0], 1.0), "value", "value must be finite"),
        (lambda: recording.SetProperty("/a", "scale", 2.0, 1.0), "value", r"value must have shape \(3\)"),
        (lambda: recording.SetProperty("/a", "opacity", float("nan")), "value", "value must be finite"),
        (lambda: HtmlRecording(fps=True), "fps", "fps must be a number of frames per second"),
    ]
    for call, parameter, says in refusals:
        with pytest.raises(InvalidParameterError, match=says) as info:
            call()
        assert info.value.parameter == parameter, says
    recording.SetProperty("/a", "visible", np.bool_(False))
    assert by_path(our_commands(recording), "set_property")["/a"]["value"] is False


def test_a_scene_the_recording_cannot_draw_is_refused_when_built():
    from pydrake.geometry import GeometryInstance, HalfSpace, IllustrationProperties, SceneGraph
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    scene_graph = builder.AddSystem(SceneGraph())
    source = scene_graph.RegisterSource("floor")
    instance = GeometryInstance(RigidTransform(), HalfSpace(), "floor")
    instance.set_illustration_properties(IllustrationProperties())
    scene_graph.RegisterAnchoredGeometry(source, instance)
    with pytest.raises(InvalidParameterError, match="shape.*HalfSpace") as info:
        SceneGraphRecorder.AddToBuilder(builder, scene_graph, HtmlRecording())
    assert info.value.parameter == "shape"


def test_the_ghost_offset_must_be_a_distance():
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from mosaic_drake.plants import PLANTS
    from mosaic_drake.viz.meshcat import AddTeacherGhost

    builder = DiagramBuilder()
    state = builder.AddSystem(ConstantVectorSource(np.zeros(4))).get_output_port()
    for offset, says in ((np.nan, "offset must be finite"), (1e9, r"offset must lie in \[-100, 100\] m")):
        with pytest.raises(InvalidParameterError, match=says) as info:
            AddTeacherGhost(builder, plant=PLANTS["acrobot"], teacher_state=state, meshcat=HtmlRecording(),
                            offset=offset)
        assert info.value.parameter == "offset"


def test_a_recorded_run_shows_its_time_and_the_bars_a_scale():
    """The page of a run has a time readout kept at the animation's time, and the λ bars stand beside a
    scale: an axis with ticks at λ = 0, 0.5 and 1 (1.5 m per unit of λ) and lines behind the bars."""
    from mosaic_drake.viz.meshcat import SCALE_TICKS

    recording = HtmlRecording()
    SwingUpRunner(SwingUpConfig(duration=1.0), recording=recording).run()
    page = recording.StaticHtml()
    assert page.count('id="mosaic-time"') == 1 and "viewer.animator.time" in page
    objects = by_path(our_commands(recording), "set_object")
    poses = by_path(our_commands(recording), "set_transform")
    scale = "/drake/mosaic/responsibility/scale"
    assert SCALE_TICKS == (0.0, 0.5, 1.0) and f"{scale}/axis" in objects
    base = poses["/drake/mosaic/responsibility/base_1"]["matrix"][14] + 0.01  # the bars' λ = 0
    heights = [poses[f"{scale}/tick_{name}"]["matrix"][14] - base for name in ("0", "0_5", "1")]
    np.testing.assert_allclose(heights, [0.0, 0.75, 1.5], atol=1e-12)
    assert all(poses[f"{scale}/line_{name}"]["matrix"][13] > 0 for name in ("0", "0_5", "1"))  # behind


def test_a_page_without_an_animation_has_no_readout():
    recording = HtmlRecording()
    recording.SetObject("/a", Box(1, 1, 1))
    assert 'id="mosaic-time"' not in recording.StaticHtml()
