"""MOSAIC as one Drake component: one System per controller, composed with plants the package did not
build, analysed with Drake's own tools (Linearize, scalar conversion, Clone), its parameters in the
context, and a run that a monitor ends early reported as such."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd
from pydrake.common import FindResourceOrThrow, RandomGenerator
from pydrake.examples import AcrobotPlant
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RotationalInertia, SpatialInertia
from pydrake.symbolic import Expression
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import LogVectorOutput, Linearize

from mosaic_drake import SwingUpConfig, SwingUpRunner
from mosaic_drake.core.modules import build_modules
from mosaic_drake.experiments.config import default_simulator
from mosaic_drake.plants.acrobot import (ACROBOT_EQUILIBRIA, acrobot_modules, acrobot_reward_model,
                                         set_acrobot_parameters)
from mosaic_drake.systems.analysis import CheckedLinearize, MakeUnsampledMosaicController, pinned_log_prior
from mosaic_drake.systems.controller import MakeMosaicController
from mosaic_drake.systems.module import MakeMosaicModule
from mosaic_drake.systems.noise import AddTorqueNoise

DT = 0.01


def _paper_urdf_acrobot(builder):
    """Drake's Acrobot.urdf as a continuous MultibodyPlant; its parameters are set to the paper's Table 1
    (m = 1 kg, l1 = 1 m, lc = 0.5 m, I = 1 kg·m² about the centre of mass, no damping) in a context."""
    plant = builder.AddNamedSystem("urdf_acrobot", MultibodyPlant(0.0))
    Parser(plant).AddModels(FindResourceOrThrow("drake/examples/acrobot/Acrobot.urdf"))
    plant.Finalize()
    return plant


def _set_paper_parameters(plant: MultibodyPlant, context) -> None:
    for name in ("upper_link", "lower_link"):
        body = plant.GetBodyByName(name)
        inertia = SpatialInertia.MakeFromCentralInertia(1.0, [0.0, 0.0, -0.5], RotationalInertia(1.0, 1.0, 1.0))
        body.SetSpatialInertiaInBodyFrame(context, inertia)
    for name in ("shoulder", "elbow"):
        plant.GetJointByName(name).SetDamping(context, 0.0)


def _urdf_modules(R):
    plant = MultibodyPlant(0.0)  # a plant of its own, for Drake's linearization at each x_i
    Parser(plant).AddModels(FindResourceOrThrow("drake/examples/acrobot/Acrobot.urdf"))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    _set_paper_parameters(plant, context)
    return build_modules(plant, ACROBOT_EQUILIBRIA, [acrobot_reward_model(x) for x in ACROBOT_EQUILIBRIA], R,
                         plant_context=context, input_port=plant.get_actuation_input_port(),
                         angle_indices=(0, 1))


def test_the_urdf_acrobot_with_the_papers_parameters_gives_the_papers_modules():
    for ours, theirs in zip(_urdf_modules(0.002), acrobot_modules(0.002)):
        np.testing.assert_allclose(ours.A, theirs.A, atol=1e-9)
        np.testing.assert_allclose(ours.B, theirs.B, atol=1e-9)
        np.testing.assert_allclose(ours.K, theirs.K, rtol=1e-7)


def _two_controllers_in_one_builder(seed):
    """Drake's AcrobotPlant and the URDF MultibodyPlant, each closed by its own MakeMosaicController,
    connected only through the controllers' exported ports, with torque noise (seeded) on each."""
    builder = DiagramBuilder()
    classic = builder.AddNamedSystem("classic_acrobot", AcrobotPlant())
    urdf = _paper_urdf_acrobot(builder)
    parts = {}
    for label, plant, state, torque, modules in (
            ("classic", classic, classic.get_output_port(0), classic.get_input_port(0), acrobot_modules(0.002)),
            ("urdf", urdf, urdf.get_state_output_port(), urdf.get_actuation_input_port(), _urdf_modules(0.002))):
        controller = MakeMosaicController(modules, dt=DT, name=f"mosaic_{label}")
        builder.AddSystem(controller.system)
        noise = AddTorqueNoise(builder, torque_input=torque, dt=DT, std=np.sqrt(DT), name=f"noise_{label}")
        builder.Connect(state, controller.get_state_input_port())
        builder.Connect(controller.get_torque_output_port(), noise.command_input)
        log = LogVectorOutput(state, builder, DT)
        parts[label] = (plant, controller, noise, log)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(default_simulator(DT), simulator)
    context = simulator.get_mutable_context()
    x0 = np.array([np.pi / 6, 0.0, 0.0, 0.0])
    set_acrobot_parameters(classic, classic.GetMyMutableContextFromRoot(context))
    _set_paper_parameters(urdf, urdf.GetMyMutableContextFromRoot(context))
    for label, (plant, controller, noise, _) in parts.items():
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant_context.SetContinuousState(x0) if label == "classic" else plant.SetPositionsAndVelocities(plant_context, x0)
        controller.SetInitialState(context, x0)
        noise.seed(context, seed + (0 if label == "classic" else 1000))
    simulator.AdvanceTo(30.0)
    results = {}
    for label, (_, _, _, log) in parts.items():
        x = log.FindLog(context).data().T
        top = (np.abs(np.mod(x[:, 0], 2 * np.pi) - np.pi) < 0.3) & (np.abs(np.mod(x[:, 1] + np.pi, 2 * np.pi) - np.pi) < 0.3) \
            & (np.abs(x[:, 2]) < 1.5) & (np.abs(x[:, 3]) < 1.5)
        results[label] = bool(top[-300:].all())  # inside the goal region over the last 3 s: it stays
    return results


def test_two_mosaic_controllers_in_one_builder_swing_up_two_plants_and_stay():
    outcomes = [_two_controllers_in_one_builder(seed) for seed in range(3)]
    print(outcomes)
    for label in ("classic", "urdf"):
        assert sum(o[label] for o in outcomes) >= 2, (label, outcomes)  # noisy runs: most, not one


def _closed_loop_eigenvalues(R, index):
    """Linearize (Drake's) of AcrobotPlant + the unsampled controller at x_index, module `index` in charge."""
    modules = acrobot_modules(R)
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("acrobot", AcrobotPlant())
    controller = builder.AddSystem(MakeUnsampledMosaicController(modules, log_prior=pinned_log_prior(4, index)))
    builder.Connect(plant.get_output_port(0), controller.GetInputPort("state"))
    builder.Connect(controller.GetOutputPort("torque"), plant.get_input_port(0))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    set_acrobot_parameters(plant, plant_context)
    plant_context.SetContinuousState(ACROBOT_EQUILIBRIA[index - 1])
    linear = CheckedLinearize(diagram, context)  # Drake's Linearize, after the package's check
    m = modules[index - 1]
    return np.linalg.eigvals(linear.A()), np.linalg.eigvals(m.A - m.B @ m.K)


def _sorted(values):
    return np.array(sorted(values, key=lambda z: (round(z.real, 6), z.imag)))


def test_linearize_of_the_closed_loop_at_the_top_gives_module_4s_closed_loop():
    ours, expected = _closed_loop_eigenvalues(0.002, 4)
    np.testing.assert_allclose(_sorted(ours), _sorted(expected), atol=1e-8)
    assert np.all(expected.real < 0)  # the balance is stable


def test_the_same_tool_shows_module_2s_trap_is_stable_for_the_larger_R():
    for R in (0.005, 0.01):
        ours, expected = _closed_loop_eigenvalues(R, 2)
        np.testing.assert_allclose(_sorted(ours), _sorted(expected), atol=1e-8)
        assert np.all(ours.real < 0), (R, ours)  # x_2 = (0, π) holds the run: the trap
    ours, _ = _closed_loop_eigenvalues(0.0001, 2)
    assert np.any(ours.real > 0), ours  # with a cheap torque module 2 pumps away from x_2


def test_a_convertible_module_linearizes_to_its_own_rows_and_converts():
    m = acrobot_modules(0.002)[3]
    module = MakeMosaicModule(m, dt=DT, convertible=True)
    context = module.CreateDefaultContext()
    delta = np.array([0.1, -0.2, 0.3, -0.1])
    module.get_input_port(0).FixValue(context, np.concatenate([m.x + delta, m.x + delta, [0.0]]))
    linear = Linearize(module, context)
    D = linear.D()
    np.testing.assert_allclose(D[-1, :4], -m.K[0], rtol=1e-12)  # u_i = −K_i·wrap(x − x_i) at x_k
    for system in (module.ToAutoDiffXd(), module.ToSymbolic(), module.Clone()):
        assert system.num_output_ports() == 1


def _run_log(controller_system, seconds=3.0, configure=None):
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("acrobot", AcrobotPlant())
    builder.AddSystem(controller_system)
    builder.Connect(plant.get_output_port(0), controller_system.GetInputPort("state"))
    builder.Connect(controller_system.GetOutputPort("torque"), plant.get_input_port(0))
    log = LogVectorOutput(controller_system.GetOutputPort("responsibility"), builder, DT)
    xlog = LogVectorOutput(plant.get_output_port(0), builder, DT)
    simulator = Simulator(builder.Build())
    ApplySimulatorConfig(default_simulator(DT), simulator)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    set_acrobot_parameters(plant, plant_context)
    plant_context.SetContinuousState([np.pi / 6, 0.0, 0.0, 0.0])
    if configure is not None:
        configure(context)
    simulator.AdvanceTo(seconds)
    return np.array(log.FindLog(context).data()), np.array(xlog.FindLog(context).data())


def test_the_convertible_controller_computes_the_same_bits_and_converts():
    modules = acrobot_modules(0.002)
    fast = _run_log(MakeMosaicController(modules).system)
    convertible = MakeMosaicController(modules, convertible=True)
    same = _run_log(convertible.system)
    np.testing.assert_array_equal(fast[0], same[0])  # λ, every tick, to the last bit
    np.testing.assert_array_equal(fast[1], same[1])  # and the states
    for system in (convertible.system.ToAutoDiffXd(), convertible.system.ToSymbolic(), convertible.system.Clone()):
        assert [system.get_output_port(i).get_name() for i in range(system.num_output_ports())] == [
            "torque", "responsibility", "prediction_errors"]
    clone = convertible.system.Clone()
    np.testing.assert_array_equal(_run_log(clone)[0], fast[0])  # the clone runs the same


def test_the_mixer_converts_and_its_autodiff_update_matches_the_double_one():
    from mosaic_drake.systems.mixer import ResponsibilityMixer

    mixer = ResponsibilityMixer(4, 4, 1, sigma=1.5, epsilon=0.02, use_prior=True, torque_limit=50.0)
    rng = np.random.default_rng(0)
    predictions = rng.normal(size=20) * 3
    prior = np.log(rng.dirichlet(np.ones(4)))
    results = []
    for system in (mixer, mixer.ToAutoDiffXd(), mixer.ToSymbolic()):
        context = system.CreateDefaultContext()
        system.GetInputPort("module_predictions").FixValue(context, predictions)
        system.GetInputPort("log_prior").FixValue(context, prior)
        state = system.EvalUniquePeriodicDiscreteUpdate(context)
        values = [state.get_vector(i).CopyToVector() for i in range(3)]
        results.append([np.array([v.value() if isinstance(v, AutoDiffXd) else
                                  v.Evaluate() if isinstance(v, Expression) else v for v in vec])
                        for vec in values])
    for other in results[1:]:
        for ours, theirs in zip(results[0], other):
            np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-15)


def test_sigma_epsilon_and_the_torque_limit_live_in_the_context():
    modules = acrobot_modules(0.002)
    built_with = _run_log(MakeMosaicController(modules, sigma=2.0, epsilon=0.01, torque_limit=40.0).system)
    one = MakeMosaicController(modules)
    changed = _run_log(one.system, configure=lambda c: one.SetParameters(c, sigma=2.0, epsilon=0.01,
                                                                          torque_limit=40.0))
    np.testing.assert_array_equal(built_with[0], changed[0])
    assert not np.array_equal(changed[0], _run_log(MakeMosaicController(modules).system)[0])


@pytest.mark.parametrize("values, name", [({"sigma": 0.0}, "sigma"), ({"epsilon": -1.0}, "epsilon"),
                                          ({"torque_limit": -5.0}, "torque_limit")])
def test_bad_context_parameters_are_refused_by_name(values, name):
    from mosaic_drake.core.errors import InvalidParameterError

    controller = MakeMosaicController(acrobot_modules(0.002))
    context = controller.system.CreateDefaultContext()
    with pytest.raises(InvalidParameterError, match=f"^{name} must be finite") as info:
        controller.SetParameters(context, **values)
    assert info.value.parameter == name


def test_a_monitor_that_ends_the_run_gives_arrays_of_one_length_and_says_so():
    runner = SwingUpRunner(SwingUpConfig(duration=10.0))

    def stop_at_5_s(context):
        if context.get_time() >= 5.0:
            return EventStatus.ReachedTermination(runner.diagram, "the test's monitor stopped it")
        return EventStatus.DidNothing()

    runner.simulator.set_monitor(stop_at_5_s)
    result = runner.run()
    assert len(result.t) == len(result.x) == len(result.lam) == len(result.u) == len(result.errors)
    assert 499 <= len(result.t) <= 501
    assert result.stopped is not None and "test's monitor" in result.stopped
    assert not result.stays and result.summary()["stopped"] == result.stopped
    runner.simulator.clear_monitor()
    full = runner.run()
    assert full.stopped is None and len(full.t) == 1000 and "stopped" not in full.summary()
    np.testing.assert_array_equal(full.x[:len(result.x)], result.x)  # the same run, cut short


def test_the_experiment_diagrams_export_the_ports_a_user_logs():
    from mosaic_drake.experiments.observe import MakeObserverDiagram
    from mosaic_drake.experiments.config import ObserveConfig
    from mosaic_drake.storage.teacher import Teacher

    swingup = SwingUpRunner(SwingUpConfig(duration=1.0)).diagram
    assert [swingup.get_output_port(i).get_name() for i in range(swingup.num_output_ports())] == [
        "state", "torque", "responsibility", "prediction_errors"]
    teacher = Teacher(t=np.array([0.0, 1.0]), x=np.zeros((2, 4)))
    observer = MakeObserverDiagram(teacher, ObserveConfig(), acrobot_modules(0.002)).diagram
    assert [observer.get_output_port(i).get_name() for i in range(observer.num_output_ports())] == [
        "observed_state", "responsibility", "log_responsibility", "prediction_errors"]


def test_a_second_controller_of_the_same_name_is_refused_not_aborted():
    from mosaic_drake.core.errors import InvalidParameterError
    from mosaic_drake.plants.acrobot import AddAcrobot
    from mosaic_drake.systems.controller import AddMosaicController

    builder = DiagramBuilder()
    modules = acrobot_modules(0.002)
    plant = AddAcrobot(builder)
    AddMosaicController(builder, plant_state=plant.get_output_port(), plant_torque=plant.get_input_port(),
                        modules=modules)
    other = AddAcrobot(builder, name="acrobot_2")
    refusals = [  # (keyword arguments, the parameter named, what the message says)
        (dict(plant_state=other.get_output_port(), plant_torque=other.get_input_port()),  # Drake would abort
         "builder", "already has a system named 'mosaic'"),
        (dict(plant_state=other.get_output_port(), plant_torque=other.get_input_port(), name=""),
         "name", "name must be a non-empty system name"),
        (dict(plant_state=plant.get_output_port(), plant_torque=plant.get_input_port()),
         "plant_torque", r"plant_torque \(elbow_torque\) is already connected"),
        (dict(builder=DiagramBuilder(), plant_state=plant.get_output_port(), plant_torque=other.get_input_port()),
         "plant_state", "plant_state belongs to a system that is not in this builder"),
        (dict(plant_state=None, plant_torque=other.get_input_port()),
         "plant_state", "plant_state must be a Drake OutputPort"),
    ]
    for kwargs, parameter, says in refusals:
        kwargs = {"builder": builder, "modules": modules, **kwargs}
        with pytest.raises(InvalidParameterError, match=says) as info:
            AddMosaicController(**kwargs)
        assert info.value.parameter == parameter, kwargs


def test_linearizing_the_sampled_loop_is_refused_not_aborted():
    from mosaic_drake.core.errors import InvalidParameterError
    from mosaic_drake.systems.controller import AddMosaicController

    builder = DiagramBuilder()
    plant = builder.AddSystem(AcrobotPlant())
    AddMosaicController(builder, plant_state=plant.get_output_port(0), plant_torque=plant.get_input_port(0),
                        modules=acrobot_modules(0.002), convertible=True)
    diagram = builder.Build()
    with pytest.raises(InvalidParameterError, match="MakeUnsampledMosaicController") as info:
        CheckedLinearize(diagram, diagram.CreateDefaultContext())
    assert info.value.parameter == "system"


def test_a_convertible_swingup_diagram_clones_and_the_clone_runs_the_same():
    from mosaic_drake.experiments.swingup import MakeSwingUpDiagram

    parts = MakeSwingUpDiagram(SwingUpConfig(duration=2.0), convertible=True)
    clone = parts.diagram.Clone()
    runs = []
    for diagram in (parts.diagram, clone):
        simulator = Simulator(diagram)
        ApplySimulatorConfig(default_simulator(DT), simulator)
        context = simulator.get_mutable_context()
        acrobot = diagram.GetSubsystemByName("acrobot")
        plant_context = acrobot.GetMyMutableContextFromRoot(context)
        set_acrobot_parameters(acrobot, plant_context)
        plant_context.SetContinuousState([np.pi / 6, 0.0, 0.0, 0.0])
        noise = diagram.GetSubsystemByName("torque_noise")  # each RandomSource draws its own default seed
        noise.SetRandomContext(noise.GetMyMutableContextFromRoot(context), RandomGenerator(3))
        simulator.AdvanceTo(2.0)
        runs.append(acrobot.GetMyContextFromRoot(context).get_continuous_state_vector().CopyToVector())
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("simulator", [
    dict(integration_scheme="runge_kutta3", use_error_control=True, accuracy=1e-6, max_step_size=0.01),
    dict(integration_scheme="implicit_euler", use_error_control=True, accuracy=1e-4, max_step_size=0.01),
])
def test_the_runner_takes_an_error_controlled_simulator_and_its_guard_stops_a_diverging_run(simulator):
    from pydrake.systems.analysis import SimulatorConfig

    from mosaic_drake.core.errors import SimulationFailedError

    config = SwingUpConfig(duration=2.0, simulator=SimulatorConfig(**simulator))
    run = SwingUpRunner(config).run()
    assert len(run.t) == 200 and np.all(np.isfinite(run.x))
    # Module 4's gain with its sign flipped pumps energy in at the top: the state runs away, and the
    # guard (state bound, step budget) or the mixer ends the run by name instead of looping for ever.
    wrong = [m if m.index != 4 else type(m)(**{**m.__dict__, "K": -1e3 * m.K}) for m in acrobot_modules(0.002)]
    top = SwingUpConfig(duration=0.2, simulator=SimulatorConfig(**simulator), noise=False,  # a small budget
                        initial_state=[np.pi - 0.01, 0.0, 0.0, 0.0])
    with pytest.raises(SimulationFailedError):
        SwingUpRunner(top, wrong).run()


def test_publishing_every_step_changes_no_logged_number():
    from pydrake.systems.analysis import SimulatorConfig

    runs = []
    for publish in (False, True):
        simulator = SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=DT, use_error_control=False,
                                    publish_every_time_step=publish)
        runs.append(SwingUpRunner(SwingUpConfig(duration=6.0, simulator=simulator)).run(seed=2))
    for name in ("t", "x", "lam", "u", "errors", "u_applied", "log_lam", "final_state"):
        np.testing.assert_array_equal(getattr(runs[0], name), getattr(runs[1], name), err_msg=name)
    assert runs[0].symbols == runs[1].symbols


def test_the_configs_target_realtime_rate_is_the_runs():
    from pydrake.systems.analysis import SimulatorConfig

    simulator = SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=DT, use_error_control=False,
                                target_realtime_rate=50.0)
    runner = SwingUpRunner(SwingUpConfig(duration=0.5, simulator=simulator))
    runner.run()
    assert runner.simulator.get_target_realtime_rate() == 50.0
    runner.run(realtime_rate=0.0)  # a run can still say otherwise
    assert runner.simulator.get_target_realtime_rate() == 0.0
