"""A plant from outside the package (tests/plants/furuta.py) taken as ``package.module:NAME`` everywhere a
plant is named, and ``build_modules`` on systems the package does not ship."""

import json
import multiprocessing
import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from pydrake.common import FindResourceOrThrow
from pydrake.examples import AcrobotPlant, PendulumPlant
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem, OutputPortSelection
from pydrake.systems.primitives import FirstOrderTaylorApproximation

from mosaic_drake.cli import main
from mosaic_drake.core.errors import InvalidParameterError, MosaicError, SimulationFailedError
from mosaic_drake.core.modules import build_modules
from mosaic_drake.experiments import study as study_module
from mosaic_drake.experiments import sweep as sweep_module
from mosaic_drake.experiments import teachers as teachers_module
from mosaic_drake.experiments.config import SwingUpConfig, SweepConfig, from_dict, load_config
from mosaic_drake.plants import PLANTS, PlantSpec, plant_spec
from mosaic_drake.plants.acrobot import (
    ACROBOT_EQUILIBRIA,
    PAPER_ACROBOT,
    AcrobotParameters,
    acrobot_context,
    acrobot_reward_model,
)

ROOT = Path(__file__).resolve().parents[2]
FURUTA = "tests.plants.furuta:PLANT"
SCRIPT = Path(sys.executable).with_name("mosaic-drake")  # the console script: no cwd on its sys.path


def script(*args, cwd=ROOT):
    """``mosaic-drake ARGS`` as a user runs it from ``cwd`` (the repository's root by default)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=300, cwd=cwd, env=env)


# --- the outside plant itself --------------------------------------------------------------------

def test_the_furuta_plant_is_a_drake_system_and_its_derivative_matches_it():
    spec = plant_spec(FURUTA)
    plant, context = spec.plant_context()
    assert plant.num_continuous_states() == 4 and plant.get_input_port(0).size() == 1
    rng = np.random.default_rng(3)
    for _ in range(5):
        x, u = rng.normal(size=4) * 2, rng.normal(size=1) * 5
        context.SetContinuousState(x)
        plant.get_input_port(0).FixValue(context, u)
        drake = plant.EvalTimeDerivatives(context).CopyToVector()
        np.testing.assert_allclose(spec.derivative(x[:, None], u[:, None])[:, 0], drake, atol=1e-9)


def test_plant_spec_resolves_module_name_once_and_names_the_plant_by_the_string():
    spec = plant_spec(FURUTA)
    assert isinstance(spec, PlantSpec) and spec.name == FURUTA
    assert plant_spec(FURUTA) is spec
    assert FURUTA not in PLANTS  # the shipped list stays the shipped list
    from tests.plants.furuta import PLANT

    assert PLANT.name == "furuta"  # the user's own object is not changed
    config = SwingUpConfig(plant=FURUTA, duration=1.0)
    assert config.R == PLANT.default_R
    assert from_dict(SwingUpConfig, config.to_dict()).plant_spec() is spec


def test_a_yaml_config_takes_the_module_name(tmp_path):
    path = tmp_path / "furuta.yaml"
    path.write_text(f"plant: {FURUTA}\nduration: 2\n")
    config = load_config(SwingUpConfig, filename=path)
    assert config.plant_spec().name == FURUTA and config.initial().shape == (4,)


def test_a_spawned_worker_resolves_the_plant_from_the_config():
    config = SweepConfig(plant=FURUTA, trials=1, R_values=(0.0006,)).learner(0.0006)
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        x0 = pool.submit(SwingUpConfig.initial, config).result(timeout=120)  # unpickling resolves it
    np.testing.assert_allclose(x0, plant_spec(FURUTA).learner_initial_state)


def test_an_entry_point_names_a_plant(tmp_path, monkeypatch):
    info = tmp_path / "myplants-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: myplants\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[mosaic_drake.plants]\nfuruta_ep = {FURUTA}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = plant_spec("furuta_ep")
    assert spec.name == "furuta_ep" and spec.num_states == 4


@pytest.mark.parametrize("reference, words", [
    ("nosuch_pkg.plants:PLANT", "no module named 'nosuch_pkg.plants'"),
    ("tests.plants.furuta:NOPE", "has no attribute 'NOPE'"),
    ("tests.plants.furuta:MASS", "is a float, not a PlantSpec"),
    ("tests.plants.furuta:", "must read 'package.module:NAME'"),
    ("furuta", "must be one of acrobot"),
])
def test_bad_references_are_refused_naming_plant(reference, words):
    with pytest.raises(InvalidParameterError, match="plant") as info:
        plant_spec(reference)
    assert info.value.parameter == "plant" and words in str(info.value)


def test_a_module_that_fails_to_import_is_refused_in_one_line(tmp_path, monkeypatch):
    (tmp_path / "broken_plant_mod.py").write_text("import no_such_dependency_xyz\n")
    (tmp_path / "raising_plant_mod.py").write_text("raise ValueError('bad parameters')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(InvalidParameterError, match="importing broken_plant_mod failed: ModuleNotFoundError") as info:
        plant_spec("broken_plant_mod:PLANT")
    assert info.value.parameter == "plant"
    with pytest.raises(InvalidParameterError, match="importing raising_plant_mod failed: ValueError: bad") as info:
        plant_spec("raising_plant_mod:PLANT")
    assert info.value.parameter == "plant"


def test_a_bad_spec_is_refused_naming_the_field():
    from dataclasses import replace

    from tests.plants.furuta import PLANT

    with pytest.raises(InvalidParameterError, match="module names") as info:
        replace(PLANT, module_names=("down",))
    assert info.value.parameter == "module_names"
    with pytest.raises(InvalidParameterError) as info:
        replace(PLANT, reward_models=np.zeros((2, 4, 3)))
    assert info.value.parameter == "reward_models"


# --- the command line ----------------------------------------------------------------------------

KEYS = {"success", "stays", "time_to_goal", "settle_time", "symbols", "peak_torque", "final_state", "config"}


def test_swingup_cli_takes_the_outside_plant_from_the_repo_root():
    proc = script("swingup", "--plant", FURUTA, "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out) == KEYS
    assert out["success"] and out["stays"], out
    assert out["config"]["plant"] == FURUTA and len(out["final_state"]) == 4


def test_observe_and_imitate_cli_take_the_outside_plant(tmp_path):
    teacher = tmp_path / "teacher.npz"
    proc = script("swingup", "--plant", FURUTA, "--R", "0.0004", "--duration", "8", "--save", str(teacher),
                  "--json")
    assert proc.returncode == 0, proc.stderr
    proc = script("observe", str(teacher), "--plant", FURUTA, "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["symbols"].startswith("1")
    proc = script("imitate", "--teacher", str(teacher), "--plant", FURUTA, "--duration", "8", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["success"] and out["config"]["plant"] == FURUTA


def test_sweep_cli_takes_the_outside_plant(tmp_path):
    config = tmp_path / "sweep.yaml"
    config.write_text("duration: 8\n")
    proc = script("sweep", "--plant", FURUTA, "--config", str(config), "--trials", "2", "--R-values", "0.0006",
                  "--out", str(tmp_path / "out"), "--json", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert [c["trials"] for c in out["cells"]] == [2, 2] and out["config"]["plant"] == FURUTA
    assert json.loads((tmp_path / "out" / "sweep.json").read_text())["teacher"]["skipped"] == []


@pytest.mark.parametrize("command", [
    ["swingup"], ["observe", "t.npz"], ["imitate", "--teacher", "t.npz"], ["sweep"], ["learn"], ["modules"]])
@pytest.mark.parametrize("bad", ["nosuch_pkg.mod:PLANT", "tests.plants.furuta:NOPE", "tests.plants.furuta:MASS",
                                 "bogus"])
def test_every_plant_flag_refuses_a_bad_plant_in_one_line(command, bad, capsys):
    assert main([*command, "--plant", bad]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--plant" in err and "plant" in err.split("--plant", 1)[1], err


def test_help_lists_the_shipped_plants_and_the_module_form(capsys):
    with pytest.raises(SystemExit):
        main(["swingup", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "acrobot, cartpole, pendulum or MODULE:NAME" in text


# --- build_modules on systems the package does not ship -------------------------------------------

def _urdf_acrobot() -> MultibodyPlant:
    plant = MultibodyPlant(time_step=0.0)
    Parser(plant).AddModels(FindResourceOrThrow("drake/examples/acrobot/Acrobot.urdf"))
    plant.Finalize()
    return plant


def _urdf_parameters(plant: MultibodyPlant) -> AcrobotParameters:
    """The URDF's acrobot as AcrobotParameters (masses, centres of mass, inertias about them, damping)."""
    values = {}
    for k, body in ((1, plant.GetBodyByName("upper_link")), (2, plant.GetBodyByName("lower_link"))):
        m, com = body.default_mass(), np.asarray(body.default_com())
        I_origin = body.default_rotational_inertia().CopyToFullMatrix3()[1, 1]  # about the joints' y axis
        values.update({f"m{k}": m, f"lc{k}": -com[2], f"Ic{k}": I_origin - m * (com[0] ** 2 + com[2] ** 2)})
    elbow = plant.GetJointByName("elbow")
    l1 = -elbow.frame_on_parent().GetFixedPoseInBodyFrame().translation()[2]
    return AcrobotParameters(l1=l1, l2=2.0, b1=plant.GetJointByName("shoulder").default_damping(),
                             b2=elbow.default_damping(), **values)


def test_build_modules_on_a_multibody_plant_uses_its_actuation_port():
    plant = _urdf_acrobot()
    Qs = [acrobot_reward_model(x) for x in ACROBOT_EQUILIBRIA]
    modules = build_modules(plant, ACROBOT_EQUILIBRIA, Qs, 0.002, angle_indices=(0, 1))  # no port given
    params = _urdf_parameters(plant)
    # The URDF is not the paper's acrobot (lc2 = 1 m, Ic = 0.083 and 0.33 kg·m², damping 0.1), so compare
    # with Drake's own linearization and with AcrobotPlant holding the URDF's parameters.
    assert params != PAPER_ACROBOT
    reference_plant, reference_context = acrobot_context(params)
    reference = build_modules(reference_plant, ACROBOT_EQUILIBRIA, Qs, 0.002, plant_context=reference_context,
                              angle_indices=(0, 1))
    context = plant.CreateDefaultContext()
    for m, ref, x in zip(modules, reference, ACROBOT_EQUILIBRIA):
        context.SetContinuousState(x)
        plant.get_actuation_input_port().FixValue(context, [0.0])
        taylor = FirstOrderTaylorApproximation(plant, context, plant.get_actuation_input_port().get_index(),
                                               OutputPortSelection.kNoOutput)
        np.testing.assert_allclose(m.A, taylor.A(), atol=1e-12)
        np.testing.assert_allclose(m.B, taylor.B(), atol=1e-12)
        np.testing.assert_allclose(m.A, ref.A, atol=1e-9)
        np.testing.assert_allclose(m.B, ref.B, atol=1e-9)
        np.testing.assert_allclose(m.K, ref.K, rtol=1e-8, atol=1e-8)
        assert m.flipped_joints == ref.flipped_joints
    by_port = build_modules(plant, ACROBOT_EQUILIBRIA, Qs, 0.002, angle_indices=(0, 1),
                            input_port=plant.get_actuation_input_port())
    assert all(np.array_equal(a.K, b.K) for a, b in zip(modules, by_port))


def test_build_modules_refuses_a_port_that_is_not_a_vector_input():
    plant = _urdf_acrobot()
    Qs = [acrobot_reward_model(x) for x in ACROBOT_EQUILIBRIA]
    with pytest.raises(InvalidParameterError, match="geometry_query.*not a vector input") as info:
        build_modules(plant, ACROBOT_EQUILIBRIA, Qs, 0.002, input_port=0)
    assert info.value.parameter == "input_port"
    other = AcrobotPlant()
    with pytest.raises(InvalidParameterError, match="belongs to") as info:
        build_modules(plant, ACROBOT_EQUILIBRIA, Qs, 0.002, input_port=other.get_input_port(0))
    assert info.value.parameter == "input_port"


def test_an_unnamed_plant_is_named_by_its_type():
    plant = AcrobotPlant()
    assert plant.get_name() == ""
    Qs = [acrobot_reward_model(x) for x in ACROBOT_EQUILIBRIA]
    with pytest.raises(InvalidParameterError, match="must be a context of plant") as info:
        build_modules(plant, ACROBOT_EQUILIBRIA, Qs, 0.002, plant_context=PendulumPlant().CreateDefaultContext())
    assert info.value.parameter == "plant_context"
    assert "<unnamed AcrobotPlant>" in str(info.value) and "''" not in str(info.value)
    with pytest.raises(InvalidParameterError, match=r"must have a vector input port \(index 3\)") as info:
        build_modules(plant, ACROBOT_EQUILIBRIA, Qs, 0.002, input_port_index=3)
    assert info.value.parameter == "plant"
    assert "<unnamed AcrobotPlant>" in str(info.value)


class _PythonPlant(LeafSystem):
    """ẍ = u − x, a Python LeafSystem without TemplateSystem: no AutoDiffXd."""

    def __init__(self):
        super().__init__()
        self.DeclareContinuousState(1, 1, 0)
        self.DeclareVectorInputPort("u", 1)

    def DoCalcTimeDerivatives(self, context, derivatives):
        x, v = context.get_continuous_state_vector().CopyToVector()
        u = self.get_input_port(0).Eval(context)[0]
        derivatives.get_mutable_vector().SetFromVector([v, u - x])


def test_a_plant_without_autodiff_is_refused_in_plain_words():
    plant = _PythonPlant()
    with pytest.raises(InvalidParameterError, match="cannot be linearized: it does not support Drake's "
                                                    "AutoDiffXd") as info:
        build_modules(plant, [[0.0, 0.0]], [np.eye(2)], 0.1)
    assert info.value.parameter == "plant" and "<unnamed _PythonPlant>" in str(info.value)


# --- the teacher search skips what diverges ------------------------------------------------------

class _FirstDiverges(sweep_module.SwingUpRunner):
    def run(self, *args, seed=None, **kwargs):
        if seed == 0:
            raise SimulationFailedError("the state became non-finite at t = 1.23 s")
        return super().run(*args, seed=seed, **kwargs)


def test_the_sweep_skips_a_diverging_teacher_candidate_and_names_it(monkeypatch, capsys):
    monkeypatch.setattr(teachers_module, "SwingUpRunner", _FirstDiverges)
    config = SweepConfig(plant=FURUTA, trials=1, R_values=(0.0006,), duration=8.0, workers=1)
    result = sweep_module.run_sweep(config, progress=True)
    assert result.teacher_seed == 1
    assert result.teacher_skipped == [
        {"seed": 0, "reason": "SimulationFailedError: the state became non-finite at t = 1.23 s"}]
    assert result.to_dict()["teacher"]["skipped"] == result.teacher_skipped
    assert "teacher candidate seed 0 skipped: SimulationFailedError" in capsys.readouterr().err


def test_the_sweep_refuses_only_when_no_candidate_works(monkeypatch):
    class _AllDiverge(sweep_module.SwingUpRunner):
        def run(self, *args, seed=None, **kwargs):
            raise SimulationFailedError(f"diverged (seed {seed})")

    monkeypatch.setattr(teachers_module, "SwingUpRunner", _AllDiverge)
    config = SweepConfig(plant=FURUTA, trials=1, R_values=(0.0006,), duration=2.0, teacher_candidates=2)
    with pytest.raises(MosaicError, match=r"seed 0: SimulationFailedError: diverged \(seed 0\); seed 1"):
        sweep_module.run_sweep(config, progress=False)


def test_the_study_teacher_names_its_failed_candidates():
    spec = plant_spec("acrobot")
    modules = {0.001: tuple(spec.modules(0.001))}
    settings = study_module.StudySettings(candidates=2, duration=3.0)
    with pytest.raises(MosaicError, match="seed 10000: did not swing up"):
        study_module._teacher(study_module.Reading(torque_limit=0.5), settings, modules, 0.001)


def test_the_sweep_skips_teacher_candidates_that_really_diverge(capsys):
    config = SweepConfig(plant="tests.plants.furuta:DIVERGING", trials=1, R_values=(0.0006,), duration=15.0,
                         workers=1)
    result = sweep_module.run_sweep(config, progress=True)
    skipped = result.teacher_skipped
    assert result.teacher_seed > 0 and [s["seed"] for s in skipped] == list(range(result.teacher_seed))
    assert any(s["reason"].startswith("SimulationFailedError") for s in skipped), skipped
    err = capsys.readouterr().err
    assert all(f"teacher candidate seed {s['seed']} skipped" in err for s in skipped)
