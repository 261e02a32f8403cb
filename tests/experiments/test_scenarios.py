"""Drake scenarios: the configs load with Drake's own yaml_load_typed (directly and nested in a user's
scenario), compare by their fields, copy and pickle; any SimulatorConfig runs, and a divergence guard
stops an error-controlled run that diverges or goes non-finite, in bounded time."""

import copy
import math
import pickle
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.examples import AcrobotPlant
from pydrake.symbolic import Variable
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, SymbolicVectorSystem

from mosaic_drake import ObserveConfig, SuccessRegion, SweepConfig, SwingUpConfig, load_config, plant_spec
from mosaic_drake.core.errors import InvalidParameterError, SimulationFailedError
from mosaic_drake.experiments.config import (
    EXPLICIT_INTEGRATORS,
    FIXED_STEP_INTEGRATORS,
    INTEGRATORS,
    default_simulator,
)
from mosaic_drake.experiments.guard import STATE_BOUND, install_divergence_guard, step_budget
from mosaic_drake.experiments.swingup import MakeSwingUpDiagram, SwingUpRunner

def _documented_scenario() -> str:
    """The example scenario of experiments/config.py's docstring (after ``# swingup.yaml``), so the
    example the documentation shows is the one these tests load."""
    import textwrap

    from mosaic_drake.experiments import config

    block = config.__doc__.split("# swingup.yaml\n", 1)[1].split("\n\n", 1)[0]
    return textwrap.dedent(block) + "\n"


SCENARIO = _documented_scenario()

ERROR_CONTROLLED = SimulatorConfig(integration_scheme="runge_kutta3", use_error_control=True, accuracy=1e-6)


@dataclass
class MyScenario:
    """A user's own scenario, as Drake's hardware_sim example has one."""

    swingup: SwingUpConfig = field(default_factory=SwingUpConfig)
    note: str = ""


def _expected():
    return SwingUpConfig(R=0.001, seed=3, duration=20.0, initial_state=[0.5236, 0.0, 0.0, 0.0],
                         success=SuccessRegion(angle=0.2), simulator=default_simulator(scheme="runge_kutta5"))


# --- loading -----------------------------------------------------------------------------------------

def test_yaml_load_typed_loads_a_swingup_config_from_a_file_and_from_data(tmp_path):
    path = tmp_path / "swingup.yaml"
    path.write_text(SCENARIO)
    by_file = yaml_load_typed(schema=SwingUpConfig, filename=str(path))
    by_data = yaml_load_typed(schema=SwingUpConfig, data=SCENARIO)
    assert isinstance(by_file, SwingUpConfig)
    assert by_file == by_data == _expected() == load_config(SwingUpConfig, filename=path)
    assert by_file.simulator.integration_scheme == "runge_kutta5" and by_file.simulator.max_step_size == 0.01
    assert by_file.success.angle == 0.2 and by_file.success.velocity == 1.5
    by_file.check()  # a loaded config is a valid one


def test_yaml_load_typed_loads_a_config_nested_in_a_users_dataclass(tmp_path):
    indented = "".join("  " + line + "\n" for line in SCENARIO.splitlines())
    path = tmp_path / "scenario.yaml"
    path.write_text("swingup:\n" + indented + "note: my run\n")
    scenario = yaml_load_typed(schema=MyScenario, filename=str(path))
    assert scenario.note == "my run" and scenario.swingup == _expected()
    # Drake's defaults= layering: a base scenario, then a file that changes one field.
    layered = yaml_load_typed(schema=MyScenario, data="swingup: {seed: 7}\n", defaults=scenario)
    assert layered.swingup.seed == 7 and layered.swingup.R == 0.001 and layered.swingup.duration == 20.0
    assert scenario.swingup.seed == 3  # the defaults are copied, not changed
    # Only the fields it gives: the rest are the config's defaults.
    assert yaml_load_typed(schema=MyScenario, data="note: x\n").swingup == SwingUpConfig()


def test_yaml_dump_typed_round_trips():
    config = _expected()
    assert yaml_load_typed(schema=SwingUpConfig, data=yaml_dump_typed(config)) == config


def test_an_unset_R_follows_the_plant_a_scenario_sets():
    # The default instance was made for the acrobot; the scenario changes the plant only.
    config = yaml_load_typed(schema=SwingUpConfig, data="plant: pendulum\n")
    assert config.R == plant_spec("pendulum").default_R != plant_spec("acrobot").default_R
    nested = yaml_load_typed(schema=MyScenario, data="swingup: {plant: pendulum}\n")
    assert nested.swingup.R == plant_spec("pendulum").default_R
    observe = yaml_load_typed(schema=ObserveConfig, data="plant: pendulum\n")
    assert observe.R == plant_spec("pendulum").default_R
    assert SwingUpConfig(plant="pendulum") == SwingUpConfig(plant="pendulum", R=plant_spec("pendulum").default_R)


@pytest.mark.parametrize("text, name", [
    ("R: -1\n", "R"), ("sigma: -1\n", "sigma"), ("dt: 0.0\n", "dt"), ("initial_state: [0, 0]\n", "initial_state"),
    ("success: {angle: -1}\n", "success.angle"), ("plant: no_such_plant\n", "plant"),
    ("simulator: {integration_scheme: rk4}\n", "simulator.integration_scheme"),
    ("simulator: {max_step_size: 0.003}\n", "simulator.max_step_size"),
])
def test_a_bad_yaml_value_is_refused_by_name_before_any_work(text, name):
    # yaml_load_typed sets fields after the config is made, so it cannot refuse them ...
    config = yaml_load_typed(schema=SwingUpConfig, data=text)
    # ... but check(), load_config and every experiment on entry do.
    for refuse in (config.check, lambda: load_config(SwingUpConfig, data=text), lambda: MakeSwingUpDiagram(config)):
        with pytest.raises(InvalidParameterError, match=re.escape(name) + " must") as info:
            refuse()
        assert info.value.parameter == name


def test_a_config_changed_after_it_was_made_is_checked_when_used():
    config = SwingUpConfig()
    config.duration = -1.0
    with pytest.raises(InvalidParameterError, match="duration must be finite and > 0") as info:
        config.plant_spec()
    assert info.value.parameter == "duration"
    sweep = SweepConfig()
    sweep.trials = 0
    with pytest.raises(InvalidParameterError, match="trials must be an integer >= 1") as info:
        sweep.teacher()  # what run_sweep does first
    assert info.value.parameter == "trials"


#: (field, value, what the refusal says after the field's name) for SwingUpConfig(field=value)
BAD_FIELDS = [
    ("initial_state", [np.nan, 0, 0, 0], "must be finite"), ("initial_state", [0, 0], r"must have shape \(4\)"),
    ("R", 0.0, "must be finite and > 0"), ("sigma", -1.0, "must be finite and > 0"),
    ("dt", 0.0, "must be finite and > 0"), ("duration", -1.0, "must be finite and > 0"),
    ("torque_limit", 0.0, "must be finite and > 0"),
    # seeds Drake's 32-bit random generators cannot take
    *[("seed", seed, "must be an integer >= 0 and <= 4294967295") for seed in (2**32, -1, 1.5, math.nan, "a", None, True)],
]


@pytest.mark.parametrize("field, value, says", BAD_FIELDS, ids=[f"{f}={v!r}" for f, v, _ in BAD_FIELDS])
def test_a_bad_field_is_refused_by_name(field, value, says):
    with pytest.raises(InvalidParameterError, match=f"{field} {says}") as info:
        SwingUpConfig(**{field: value})
    assert info.value.parameter == field


def test_load_config_refuses_an_unknown_field_by_name():
    with pytest.raises(InvalidParameterError, match="SwingUpConfig has no field 'Rx'") as info:
        load_config(SwingUpConfig, data="Rx: 1\n")
    assert info.value.parameter == "Rx"


# --- equality, copies, pickling ----------------------------------------------------------------------

@pytest.mark.parametrize("schema", [SwingUpConfig, ObserveConfig, SweepConfig, SuccessRegion])
def test_configs_compare_by_their_fields_and_survive_deepcopy_and_pickle(schema):
    assert schema() == schema()
    config = schema()
    assert copy.deepcopy(config) == config and copy.copy(config) == config
    assert pickle.loads(pickle.dumps(config)) == config
    assert config != "not a config"
    with pytest.raises(TypeError):
        hash(config)  # mutable


@pytest.mark.parametrize("change", [
    {"seed": 1}, {"R": 0.001}, {"initial_state": [0.1, 0.0, 0.0, 0.0]}, {"success": SuccessRegion(angle=0.2)},
    {"simulator": default_simulator(scheme="runge_kutta5")},
    {"simulator": SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=0.005, use_error_control=False)},
    {"simulator": SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=0.01, use_error_control=False,
                                  accuracy=1e-3)},
    {"simulator": SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=0.01, use_error_control=False,
                                  publish_every_time_step=True)},
])
def test_configs_differing_in_one_field_compare_unequal(change):
    changed = SwingUpConfig(**change)
    assert changed != SwingUpConfig()
    assert pickle.loads(pickle.dumps(changed)) == changed and copy.deepcopy(changed) == changed


def test_a_mutated_copy_is_independent_and_a_config_does_not_share_its_caller_s_objects():
    simulator = default_simulator()
    config = SwingUpConfig(simulator=simulator)
    simulator.max_step_size = 0.005
    assert config.simulator.max_step_size == 0.01
    other = copy.deepcopy(config)
    other.simulator.integration_scheme = "runge_kutta5"
    other.success.angle = 0.1
    assert config.simulator.integration_scheme == "runge_kutta3" and config.success.angle == 0.3
    assert other != config


def test_pickle_keeps_R_as_the_plants_default():
    copied = pickle.loads(pickle.dumps(SwingUpConfig(plant="pendulum")))
    copied.plant = "acrobot"
    assert copied.R == plant_spec("acrobot").default_R


# --- integrators -------------------------------------------------------------------------------------

def test_the_default_simulator_is_the_papers():
    simulator = SwingUpConfig().simulator
    assert simulator.integration_scheme == "runge_kutta3" and not simulator.use_error_control
    assert simulator.max_step_size == SwingUpConfig().dt == 0.01
    assert SweepConfig().simulator.integration_scheme == "runge_kutta3"


@pytest.mark.parametrize("simulator", [
    ERROR_CONTROLLED,
    SimulatorConfig(integration_scheme="runge_kutta3", use_error_control=True, accuracy=1e-6, max_step_size=0.03),
    SimulatorConfig(integration_scheme="radau3", use_error_control=True, accuracy=1e-4, max_step_size=0.01),
    SimulatorConfig(integration_scheme="implicit_euler", use_error_control=True, accuracy=1e-3, max_step_size=0.01),
    SimulatorConfig(integration_scheme="radau3", use_error_control=False, max_step_size=0.005),
    SimulatorConfig(integration_scheme="implicit_euler", use_error_control=False, max_step_size=0.01),
    SimulatorConfig(integration_scheme="bogacki_shampine3", use_error_control=True, accuracy=1e-5),
])
def test_any_drake_simulator_config_is_accepted(simulator):
    config = SwingUpConfig(simulator=simulator)
    assert config.integrator == simulator.integration_scheme
    assert load_config(SwingUpConfig, data=yaml_dump_typed(config)) == config
    assert SweepConfig(engine="per-trial", simulator=simulator).learner(0.002).simulator.integration_scheme == \
        simulator.integration_scheme


@pytest.mark.parametrize("simulator, name", [
    (SimulatorConfig(integration_scheme="cenic", max_step_size=0.01), "simulator.integration_scheme"),
    (SimulatorConfig(integration_scheme="rk4", max_step_size=0.01), "simulator.integration_scheme"),
    (SimulatorConfig(integration_scheme="runge_kutta3", use_error_control=True, accuracy=0.0), "simulator.accuracy"),
    (SimulatorConfig(integration_scheme="runge_kutta3", use_error_control=True, accuracy=math.nan),
     "simulator.accuracy"),
    (SimulatorConfig(integration_scheme="runge_kutta3", use_error_control=True, max_step_size=-1.0),
     "simulator.max_step_size"),
    # Fixed steps must divide the tick (runge_kutta2 has no error estimate: always fixed).
    (SimulatorConfig(integration_scheme="runge_kutta2", use_error_control=True, max_step_size=0.03),
     "simulator.max_step_size"),
    (SimulatorConfig(integration_scheme="radau3", use_error_control=False, max_step_size=0.003),
     "simulator.max_step_size"),
    (SimulatorConfig(integration_scheme="runge_kutta3", use_error_control=False, max_step_size=0.01,
                     start_time=1.0), "simulator.start_time"),
    (SimulatorConfig(integration_scheme="runge_kutta3", use_error_control=False, max_step_size=0.01,
                     target_realtime_rate=-1.0), "simulator.target_realtime_rate"),
])
def test_a_simulator_config_that_cannot_run_is_refused_by_name(simulator, name):
    with pytest.raises(InvalidParameterError, match=name) as info:
        SwingUpConfig(simulator=simulator)
    assert info.value.parameter == name


def test_the_integrator_lists_are_drakes():
    # The schemes without an error estimate are exactly those Drake leaves in fixed-step mode when
    # asked for error control (measured on a Simulator, not assumed).
    fixed = []
    for scheme in INTEGRATORS:
        simulator = Simulator(AcrobotPlant())
        ApplySimulatorConfig(SimulatorConfig(integration_scheme=scheme, max_step_size=0.01,
                                             use_error_control=True), simulator)
        if simulator.get_integrator().get_fixed_step_mode():
            fixed.append(scheme)
    assert sorted(fixed) == sorted(FIXED_STEP_INTEGRATORS)
    assert set(EXPLICIT_INTEGRATORS) <= set(INTEGRATORS) and "radau3" not in EXPLICIT_INTEGRATORS


@pytest.mark.parametrize("simulator", [
    ERROR_CONTROLLED,
    SimulatorConfig(integration_scheme="radau3", use_error_control=False, max_step_size=0.01),
    SimulatorConfig(integration_scheme="implicit_euler", use_error_control=False, max_step_size=0.01),
])
def test_the_batched_engine_refuses_error_control_and_implicit_schemes_by_name(simulator):
    with pytest.raises(InvalidParameterError, match="batched engine, simulator") as info:
        SweepConfig(simulator=simulator)
    assert info.value.parameter == "simulator"
    with pytest.raises(InvalidParameterError, match="batched engine, simulator") as info:
        load_config(SweepConfig, data=f"simulator: {{integration_scheme: {simulator.integration_scheme}, "
                                      f"use_error_control: {str(simulator.use_error_control).lower()}}}\n")
    assert info.value.parameter == "simulator"
    SweepConfig(engine="per-trial", simulator=simulator)  # one diagram per trial takes any


@pytest.mark.parametrize("scheme", EXPLICIT_INTEGRATORS)
def test_the_batched_engine_takes_fixed_step_explicit_schemes(scheme):
    config = SweepConfig(simulator=default_simulator(scheme=scheme))
    assert config.teacher().simulator.integration_scheme == scheme
    assert config.learner(0.002).simulator.integration_scheme == scheme


# --- the divergence guard ----------------------------------------------------------------------------

class _Cliff(LeafSystem):
    """ẋ = 1 below x = 1.5 and NaN beyond: a derivative that goes non-finite at a finite state."""

    def __init__(self):
        super().__init__()
        self.DeclareContinuousState(1)

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().GetAtIndex(0)
        derivatives.get_mutable_vector().SetAtIndex(0, 1.0 if x < 1.5 else math.nan)


def _acrobot_under_torque(torque: float):
    builder = DiagramBuilder()
    plant = builder.AddSystem(AcrobotPlant())
    source = builder.AddSystem(ConstantVectorSource([torque]))
    builder.Connect(source.get_output_port(), plant.get_input_port())
    return builder.Build()


def _simulator(system, config=ERROR_CONTROLLED, x0=None):
    simulator = Simulator(system)
    ApplySimulatorConfig(config, simulator)
    if x0 is not None:
        simulator.get_mutable_context().SetContinuousState(x0)
    return simulator


def test_the_guard_stops_an_error_controlled_run_whose_derivative_goes_non_finite():
    # Unguarded, error-controlled RK3 retries ever smaller steps at the cliff and never ends
    # (drake#12647); the guard's step budget stops it.
    simulator = _simulator(_Cliff(), x0=[0.0])
    install_divergence_guard(simulator, max_steps=step_budget(5.0, 0.01, steps_per_tick=20))
    start = time.perf_counter()
    with pytest.raises(SimulationFailedError, match="more than 10000 steps"):
        simulator.AdvanceTo(5.0)
    assert time.perf_counter() - start < 60
    assert 1.4 < simulator.get_context().get_time() < 1.5 + 1e-6  # stopped at the cliff


def test_the_guard_stops_an_acrobot_under_a_diverging_torque():
    # Error-controlled: the steps shrink without bound, so the budget ends it.
    simulator = _simulator(_acrobot_under_torque(1e4), x0=[0.1, 0.0, 0.0, 0.0])
    install_divergence_guard(simulator, max_steps=step_budget(10.0, 0.01, steps_per_tick=5))
    start = time.perf_counter()
    with pytest.raises(SimulationFailedError, match="steps"):
        simulator.AdvanceTo(10.0)
    assert time.perf_counter() - start < 60
    # Fixed step: the state runs away; the bound ends it at the first step beyond it.
    simulator = _simulator(_acrobot_under_torque(1e4), default_simulator(), x0=[0.1, 0.0, 0.0, 0.0])
    install_divergence_guard(simulator, max_steps=step_budget(10.0, 0.01), state_bound=1e4)
    with pytest.raises(SimulationFailedError, match="diverged") as info:
        simulator.AdvanceTo(10.0)
    assert "beyond the bound 10000" in str(info.value)
    state = simulator.get_context().get_continuous_state_vector().CopyToVector()
    assert np.all(np.isfinite(state)) and simulator.get_context().get_time() < 10.0


def test_the_guard_stops_a_finite_time_blow_up_at_its_bound():
    x = Variable("x")
    simulator = _simulator(SymbolicVectorSystem(state=[x], dynamics=[x * x]), x0=[1.0])  # x = 1/(1 − t)
    install_divergence_guard(simulator, max_steps=step_budget(5.0, 0.01))
    with pytest.raises(SimulationFailedError, match="diverged"):
        simulator.AdvanceTo(5.0)
    assert simulator.get_context().get_continuous_state_vector()[0] > STATE_BOUND


def test_the_guard_refuses_a_non_finite_state_at_initialize():
    simulator = _simulator(AcrobotPlant(), x0=[math.nan, 0.0, 0.0, 0.0])
    simulator.get_system().get_input_port().FixValue(simulator.get_mutable_context(), [0.0])
    install_divergence_guard(simulator, max_steps=100)
    with pytest.raises(SimulationFailedError, match="non-finite"):
        simulator.Initialize()


def test_the_guard_counts_steps_per_run_and_watches_the_state_it_is_given():
    system = _acrobot_under_torque(0.0)
    simulator = _simulator(system, default_simulator(), x0=[0.1, 0.0, 0.0, 0.0])
    install_divergence_guard(simulator, max_steps=100)  # one step per tick: 100 steps in 1 s
    for _ in range(3):  # the count restarts at each Initialize
        context = simulator.get_mutable_context()
        context.SetTime(0.0)
        context.SetContinuousState([0.1, 0.0, 0.0, 0.0])
        simulator.Initialize()
        simulator.AdvanceTo(1.0)
    with pytest.raises(SimulationFailedError, match="more than 100 steps"):
        simulator.AdvanceTo(1.5)
    # Only the velocities, with a bound the swinging acrobot passes.
    simulator = _simulator(system, default_simulator(), x0=[3.0, 0.0, 0.0, 0.0])
    install_divergence_guard(simulator, max_steps=1000, state_bound=0.5,
                             state_of=lambda root: root.get_continuous_state_vector().CopyToVector()[2:])
    with pytest.raises(SimulationFailedError, match="diverged"):
        simulator.AdvanceTo(5.0)


@pytest.mark.parametrize("simulator", [
    ERROR_CONTROLLED,
    SimulatorConfig(integration_scheme="radau3", use_error_control=True, accuracy=1e-4, max_step_size=0.01),
    SimulatorConfig(integration_scheme="implicit_euler", use_error_control=True, accuracy=1e-3, max_step_size=0.01),
])
def test_the_swingup_diagram_runs_error_controlled_within_the_guards_budget(simulator):
    config = SwingUpConfig(duration=1.0, simulator=simulator)
    runner = SwingUpRunner(config)
    runner.simulator = Simulator(runner.diagram)  # the config's integrator as Drake applies it
    ApplySimulatorConfig(config.simulator, runner.simulator)
    assert not runner.simulator.get_integrator().get_fixed_step_mode()
    install_divergence_guard(runner.simulator, max_steps=step_budget(config.duration, config.dt))
    result = runner.run()
    assert np.all(np.isfinite(result.x)) and len(result.t) == 100
    assert 100 < runner.simulator.get_num_steps_taken() < step_budget(config.duration, config.dt)


@pytest.mark.parametrize("kwargs, name", [
    ({"max_steps": 0}, "max_steps"), ({"max_steps": 1.5}, "max_steps"), ({"max_steps": 10, "state_bound": 0.0},
                                                                        "state_bound"),
    ({"max_steps": 10, "state_bound": math.inf}, "state_bound"), ({"max_steps": 10, "state_of": 3}, "state_of"),
])
def test_the_guard_refuses_bad_arguments_by_name(kwargs, name):
    with pytest.raises(InvalidParameterError, match=f"{name} must be") as info:
        install_divergence_guard(Simulator(AcrobotPlant()), **kwargs)
    assert info.value.parameter == name
    with pytest.raises(InvalidParameterError, match="simulator must be a pydrake Simulator") as info:
        install_divergence_guard("not a simulator", max_steps=10)
    assert info.value.parameter == "simulator"


def test_extract_simulator_config_aborts_on_a_fixed_step_error_estimating_integrator():
    # The Drake bug the guard's docstring warns of: it takes its limits as arguments instead.
    script = ("from pydrake.systems.analysis import *\nfrom pydrake.examples import AcrobotPlant\n"
              "s = Simulator(AcrobotPlant())\n"
              "ApplySimulatorConfig(SimulatorConfig(integration_scheme='runge_kutta3', max_step_size=0.01, "
              "use_error_control=False), s)\nExtractSimulatorConfig(s)\n")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode != 0 and "accuracy_in_use" in result.stderr


def test_a_duration_that_is_not_a_whole_number_of_ticks_is_refused_by_name():
    from mosaic_drake.core.errors import InvalidParameterError

    with pytest.raises(InvalidParameterError, match="whole number of ticks") as refused:
        SwingUpConfig(duration=0.025)  # 2.5 ticks: it ran 2 and said 0.025
    assert refused.value.parameter == "duration"
    assert SwingUpConfig(duration=0.07).duration == 0.07  # 7 ticks, whatever its last bit
