"""Views for any diagram: λ bars from any responsibility port and the plant from any SceneGraph (Drake's
Acrobot.urdf as a MultibodyPlant), all drawn inside /drake so that Meshcat.Delete() clears them, and a
state that stops being finite refused before a view draws it, the process surviving."""

import base64
import json
import re
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import msgpack
import numpy as np
import pytest
from pydrake.common import FindResourceOrThrow
from pydrake.geometry import Meshcat
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from mosaic_drake.core.errors import InvalidParameterError, SimulationFailedError
from mosaic_drake.plants import PLANTS
from mosaic_drake.viz.meshcat import AddMosaicVisualizer
from mosaic_drake.viz.recording import HtmlRecording
from mosaic_drake.viz.style import LEARNER_COLORS

ACROBOT_URDF = "drake/examples/acrobot/Acrobot.urdf"
BOUNDS = (-4.6, 4.0, -3.0, 3.0)


def urdf_acrobot(builder):
    """Drake's Acrobot.urdf as a continuous MultibodyPlant (its base welded to the world by the URDF)."""
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    Parser(plant).AddModels(FindResourceOrThrow(ACROBOT_URDF))
    plant.Finalize()
    return plant, scene_graph


def urdf_acrobot_diagram(targets, lam=None, controller=False, **view):
    """The URDF acrobot drawn into each of ``targets``; λ from a ConstantVectorSource (``lam``) or from
    the package's controller (``controller=True``, the acrobot's four modules)."""
    from mosaic_drake.systems.controller import AddMosaicController

    builder = DiagramBuilder()
    plant, scene_graph = urdf_acrobot(builder)
    if controller:
        mosaic = AddMosaicController(builder, plant_state=plant.get_state_output_port(),
                                     plant_torque=plant.get_actuation_input_port(),
                                     modules=PLANTS["acrobot"].modules(0.002))
        # (the controller as one Diagram exports λ; before that, the mixer in the user's builder did)
        exported = getattr(mosaic, "get_responsibility_output_port", None)
        responsibility = exported() if exported else mosaic.mixer.GetOutputPort("responsibility")
    else:
        builder.Connect(builder.AddSystem(ConstantVectorSource([0.0])).get_output_port(),
                        plant.get_actuation_input_port())
        responsibility = builder.AddSystem(ConstantVectorSource(lam)).get_output_port()
    views = [AddMosaicVisualizer(builder, scene_graph=scene_graph, responsibility=responsibility, meshcat=t,
                                 view_bounds=BOUNDS, **view) for t in targets]
    return builder.Build(), plant, views


def run(diagram, plant, q0, duration):
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q0)
    simulator.AdvanceTo(duration)
    return simulator


def set_objects(meshcat: Meshcat) -> list[str]:
    """The paths of every object in a live Meshcat's scene (Drake's StaticHtml inlines its commands)."""
    paths = []
    for blob in re.findall(r'base64,([A-Za-z0-9+/=]+)"', meshcat.StaticHtml()):
        try:
            command = msgpack.unpackb(base64.b64decode(blob), raw=False, strict_map_key=False)
        except Exception:  # the page also inlines script and wasm assets this way
            continue
        if isinstance(command, dict) and command.get("type") == "set_object":
            paths.append(command["path"])
    return paths


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat()


@pytest.mark.parametrize("target", ["meshcat", "recording"])
def test_a_multibody_acrobot_is_drawn_with_the_controllers_bars(meshcat, target):
    view = meshcat if target == "meshcat" else HtmlRecording()
    diagram, plant, _ = urdf_acrobot_diagram([view], controller=True)
    run(diagram, plant, [0.3, 0.0], 0.5)
    for path in ["/drake/mosaic/plant/Acrobot/upper_link", "/drake/mosaic/plant/Acrobot/lower_link"] + [
            f"/drake/mosaic/responsibility/module_{i}" for i in range(1, 5)]:
        assert view.HasPath(path), path
    assert not view.HasPath("/responsibility") and not view.HasPath("/drake/mosaic/responsibility/module_5")
    view.Delete()
    assert not view.HasPath("/drake/mosaic")


@pytest.mark.parametrize("n", [1, 2, 6])
def test_any_number_of_modules_gets_a_bar_each(n):
    recording = HtmlRecording()
    diagram, plant, _ = urdf_acrobot_diagram([recording], lam=np.full(n, 1.0 / n), prefix="runs/a",
                                             bars_origin=(-4.0, 0.0, 1.0))
    run(diagram, plant, [0.0, 0.0], 0.1)
    assert all(recording.HasPath(f"/drake/runs/a/responsibility/module_{i}") for i in range(1, n + 1))
    assert not recording.HasPath(f"/drake/runs/a/responsibility/module_{n + 1}")
    assert recording.HasPath("/drake/runs/a/plant") and not recording.HasPath("/drake/mosaic")


def test_meshcat_delete_leaves_nothing_behind(meshcat):
    """Everything the views draw, the learner, its bars and the teacher's ghost, sits inside /drake."""
    from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner
    from mosaic_drake.storage.teacher import Teacher

    meshcat.Delete()
    recording = HtmlRecording()
    diagram, plant, _ = urdf_acrobot_diagram([meshcat, recording], lam=[0.25] * 4, prefix="urdf")
    run(diagram, plant, [0.3, 0.0], 0.2)
    teacher = Teacher.from_result(SwingUpRunner(SwingUpConfig(R=0.001, duration=0.5)).run())
    SwingUpRunner(SwingUpConfig(duration=0.5), meshcat=meshcat, recording=recording, ghost=teacher).run()
    drawn = [p for p in set_objects(meshcat) if not p.startswith("/Cameras/")]  # the 2-D camera is Meshcat's
    assert drawn and all(p.startswith("/drake/") for p in drawn), drawn
    for path in ("/drake/urdf/plant", "/drake/urdf/responsibility", "/drake/mosaic/acrobot",
                 "/drake/mosaic/teacher", "/drake/mosaic/responsibility"):
        assert meshcat.HasPath(path) and recording.HasPath(path), path
    meshcat.Delete()
    recording.Delete()
    assert not [p for p in set_objects(meshcat) if not p.startswith("/Cameras/")]
    for path in ("/drake", "/drake/urdf", "/drake/mosaic", "/responsibility"):
        assert not meshcat.HasPath(path) and not recording.HasPath(path), path
    commands = [json.loads(c) for c in re.findall(r"viewer\.handle_command\((\{.*\})\);", recording.StaticHtml())]
    assert commands and not [c for c in commands if c["path"].startswith("/drake") or c["type"] == "set_animation"]


def test_a_scene_refuses_colours_it_is_given_wrongly_and_the_forms_are_exclusive():
    builder = DiagramBuilder()
    plant, scene_graph = urdf_acrobot(builder)
    state = plant.get_state_output_port()
    cases = [
        ("scene_graph", dict()),
        ("scene_graph", dict(plant=PLANTS["acrobot"], plant_state=state, scene_graph=scene_graph)),
        ("scene_graph", dict(scene_graph=plant)),
        ("plant_state", dict(scene_graph=scene_graph, plant_state=state)),
        ("plant_state", dict(plant=PLANTS["acrobot"], plant_state=None)),
        ("prefix", dict(scene_graph=scene_graph, prefix="/drake/mosaic")),
        ("prefix", dict(scene_graph=scene_graph, prefix="")),
        ("prefix", dict(scene_graph=scene_graph, prefix="a/../b")),
        ("colors", dict(scene_graph=scene_graph, colors=(1, 2))),
        ("view_bounds", dict(scene_graph=scene_graph, view_bounds=(1, 0, -1, 1))),
        ("bars_origin", dict(scene_graph=scene_graph, bars_origin=(0, np.nan, 0))),
        ("responsibility", dict(scene_graph=scene_graph, responsibility=plant.get_actuation_input_port())),
    ]
    for parameter, kwargs in cases:
        with pytest.raises(InvalidParameterError) as info:
            AddMosaicVisualizer(builder, meshcat=HtmlRecording(), **kwargs)
        assert info.value.parameter == parameter, (parameter, kwargs)


def test_recoloured_scene_takes_the_learners_greys():
    recording = HtmlRecording()
    diagram, plant, _ = urdf_acrobot_diagram([recording], lam=[0.5, 0.5], colors=LEARNER_COLORS)
    run(diagram, plant, [0.0, 0.0], 0.04)
    page = recording.StaticHtml()
    grey = LEARNER_COLORS[1]
    assert f'"color":{(int(255 * grey.r()) << 16) + (int(255 * grey.g()) << 8) + int(255 * grey.b())}' in page
    assert '"color":16711680' not in page  # the URDF's red upper link


def test_the_guard_passes_the_state_through_and_depends_on_its_input_only():
    from mosaic_drake.plants.acrobot import FiniteStateGuard

    class Counted(FiniteStateGuard):
        calls = 0

        def _pass(self, context, output):
            Counted.calls += 1
            super()._pass(context, output)

    guard = Counted(4)
    context = guard.CreateDefaultContext()
    guard.get_input_port().FixValue(context, [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(guard.get_output_port().Eval(context), [0.1, 0.2, 0.3, 0.4])
    context.SetTime(3.0)  # time is no prerequisite: the cached value stays
    guard.get_output_port().Eval(context)
    assert Counted.calls == 1
    guard.get_input_port().FixValue(context, [np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(SimulationFailedError, match="not finite at t = 3.00 s"):
        guard.get_output_port().Eval(context)
    assert Counted.calls == 2


def _in_a_subprocess(code: str) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=300, cwd=Path(__file__).resolve().parents[2])
    assert proc.returncode != -signal.SIGABRT, f"the process aborted: {proc.stderr[-2000:]}"  # (Drake's demand
    # failures have also been seen to end it with 1: the line "alive" is the test)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc


def test_a_diverging_watched_run_raises_and_the_process_survives():
    """Modules with huge gains of the wrong sign make the state NaN within a few ticks; Drake's
    AcrobotGeometry would end the process drawing it (MakeYRotation's isfinite demand)."""
    proc = _in_a_subprocess("""
        from dataclasses import replace

        import numpy as np
        from pydrake.geometry import Meshcat

        from mosaic_drake.core.errors import SimulationFailedError
        from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner
        from mosaic_drake.plants import PLANTS
        from mosaic_drake.viz.recording import HtmlRecording

        wrong = [replace(m, K=-1e6 * np.ones_like(m.K)) for m in PLANTS["acrobot"].modules(0.002)]
        config = SwingUpConfig(duration=2.0, initial_state=[0.5, 0.0, 0.0, 0.0])
        for views in ({}, {"recording": HtmlRecording()}, {"meshcat": Meshcat(), "recording": HtmlRecording()}):
            try:
                SwingUpRunner(config, wrong, **views).run()
                print("finished")
            except SimulationFailedError as exc:
                print("SimulationFailedError", str(exc).split(":")[0])
        print("alive")
    """)
    lines = proc.stdout.splitlines()
    assert lines[-1] == "alive" and len(lines) == 4, proc.stdout
    assert all(line.startswith("SimulationFailedError The swing-up (seed 0) stopped at t = ") for line in lines[:3])
    assert len(set(lines[:3])) == 1, lines  # at the same time, with or without a view


def test_a_multibody_scene_that_stops_being_finite_is_refused_before_it_is_drawn():
    proc = _in_a_subprocess("""
        import numpy as np
        from pydrake.geometry import Meshcat

        from mosaic_drake.core.errors import SimulationFailedError
        from mosaic_drake.viz.recording import HtmlRecording
        from tests.viz.test_views_any_plant import run, urdf_acrobot_diagram

        for targets in ([], [HtmlRecording()], [Meshcat(), HtmlRecording()]):
            diagram, plant, _ = urdf_acrobot_diagram(targets, lam=[0.5, 0.5])
            simulator = run(diagram, plant, [0.3, 0.0], 0.2)
            context = simulator.get_mutable_context()
            plant.GetMyMutableContextFromRoot(context).SetContinuousState([np.nan, 0.0, 0.0, 0.0])
            if targets:  # the views' own check: before anything is drawn
                try:
                    diagram.ForcedPublish(context)
                    print("drawn")
                except SimulationFailedError as exc:
                    print("SimulationFailedError", "not finite at t = 0.20 s" in str(exc))
            try:  # the plant's own refusal, the same with or without a view
                simulator.AdvanceTo(0.4)
                print("finished")
            except RuntimeError as exc:
                print(type(exc).__name__, "non-finite" in str(exc))
        print("alive")
    """)
    assert proc.stdout.splitlines() == ["RuntimeError True", "SimulationFailedError True", "RuntimeError True",
                                        "SimulationFailedError True", "RuntimeError True", "alive"], proc.stdout
