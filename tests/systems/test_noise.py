"""The torque noise's two sources: Drake's RandomSource and the numpy table (systems/noise.py)."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, PassThrough

from mosaic_drake import SwingUpConfig, SwingUpRunner
from mosaic_drake.core.errors import InvalidParameterError, SimulationFailedError
from mosaic_drake.systems.noise import AddTorqueNoise, NoiseTable


def _noise_diagram(source, ticks=50, dt=0.01, std=None):
    builder = DiagramBuilder()
    sink = builder.AddSystem(ConstantVectorSource([0.0]))  # the commanded torque: 0
    plant_input = builder.AddSystem(PassThrough(1))
    noise = AddTorqueNoise(builder, torque_input=plant_input.get_input_port(), dt=dt, std=std, source=source,
                           ticks=ticks)
    builder.Connect(sink.get_output_port(), noise.command_input)
    log = LogVectorOutput(plant_input.get_output_port(), builder, dt)
    return builder.Build(), noise, log


def test_the_numpy_table_is_numpys_draws_scaled_and_held_over_each_tick():
    diagram, noise, log = _noise_diagram("numpy", ticks=50)
    simulator = Simulator(diagram)
    noise.seed(simulator.get_mutable_context(), 7)
    simulator.AdvanceTo(0.495)  # the log samples at k·dt, k = 0 … 49
    values = log.FindLog(simulator.get_context()).data()[0]
    expected = math.sqrt(0.01) * np.random.default_rng(7).standard_normal(51)
    # Drake publishes at t_k before the updates at t_k, so sample k shows tick k − 1's value (0 before).
    assert len(values) == 50 and values[0] == 0.0
    np.testing.assert_array_equal(values[1:], expected[:49])  # 0 + std·w_k, exactly


def test_a_swing_up_with_the_numpy_table_applies_the_batched_engines_noise():
    run = SwingUpRunner(SwingUpConfig(noise_source="numpy", duration=1.0)).run(seed=3)
    w = np.random.default_rng(3).standard_normal(101)[:100]
    np.testing.assert_allclose(run.u_applied - run.u, math.sqrt(0.01) * w, rtol=0, atol=1e-11)
    other = SwingUpRunner(SwingUpConfig(noise_source="drake", duration=1.0)).run(seed=3)
    assert np.abs((other.u_applied - other.u) - math.sqrt(0.01) * w).max() > 0.05


def test_a_run_longer_than_the_table_is_refused_at_its_end():
    diagram, noise, _ = _noise_diagram("numpy", ticks=10)
    simulator = Simulator(diagram)
    noise.seed(simulator.get_mutable_context(), 0)
    simulator.AdvanceTo(0.105)  # ticks 0 … 10: the table's 11 entries
    with pytest.raises(SimulationFailedError, match="holds 11 ticks"):
        simulator.AdvanceTo(0.115)


@pytest.mark.parametrize("kwargs, parameter", [
    ({"source": "gauss"}, "source"), ({"source": "numpy", "ticks": None}, "ticks"),
    ({"source": "numpy", "ticks": 0}, "ticks")])
def test_bad_noise_sources_are_refused_naming_them(kwargs, parameter):
    builder = DiagramBuilder()
    plant_input = builder.AddSystem(PassThrough(1))
    with pytest.raises(InvalidParameterError) as error:
        AddTorqueNoise(builder, torque_input=plant_input.get_input_port(), **kwargs)
    assert error.value.parameter == parameter


def test_a_bad_table_and_a_bad_config_source_are_refused_naming_them():
    table = NoiseTable(0.01, 5)
    context = table.CreateDefaultContext()
    for bad in (np.zeros(5), np.full(6, np.nan), np.zeros((6, 1))):
        with pytest.raises(InvalidParameterError) as error:
            table.SetTable(context, bad)
        assert error.value.parameter == "table"
    for bad in ("Drake", "", None, 1):
        with pytest.raises(InvalidParameterError) as error:
            SwingUpConfig(noise_source=bad)
        assert error.value.parameter == "noise_source"
