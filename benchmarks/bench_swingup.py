"""Speed of one 30 s swing-up through Drake's Simulator.

Prints, best of ``--repeats`` runs each, in one process:

* the MOSAIC swing-up (4 modules, noise on, the default integrator), its real-time factor and its cost
  per tick; with ``--prior time``, the learner imitating a teacher (the default swing-up, observed)
  with λ_obs(t) as its prior;
* the framework's floor for this design: the same diagram (plant, noise, the 4 ``module_i`` systems,
  the stacks, the hold, the logger) with the Python mixer replaced by a C++ discrete ``LinearSystem``
  that does no MOSAIC math (it holds module 4's torque), so no Python runs during a step. No mixer,
  however it is written, makes this diagram faster than that;
* one C++ LQR ``AffineSystem`` (module 4's gain) closing the same plant, same integrator and step.

Building the diagram is timed separately.
Usage: ``python benchmarks/bench_swingup.py [--repeats 5] [--integrator NAME] [--prior none|time]``.
"""

import argparse
import time

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import AffineSystem, Demultiplexer, LinearSystem, Multiplexer, VectorLogSink, ZeroOrderHold

from mosaic_drake import AddAcrobot, ObserveConfig, SwingUpConfig, Teacher, SwingUpRunner, acrobot_modules, set_acrobot_parameters
from mosaic_drake.experiments.config import default_simulator
from mosaic_drake.experiments.imitate import imitation_prior, learner_config
from mosaic_drake.experiments.observe import observe
from mosaic_drake.systems.module import AddMosaicModule
from mosaic_drake.systems.noise import AddTorqueNoise


def best_of(repeats, fn):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def fixed_step_run(builder: DiagramBuilder, plant, config: SwingUpConfig, x0, log=None):
    """Builds ``builder``'s diagram into a Simulator with the swing-up's fixed-step integrator, and
    returns a function that runs it once from ``x0`` (the plant's paper parameters set, ``log`` cleared)."""
    simulator = Simulator(builder.Build())
    ApplySimulatorConfig(SimulatorConfig(integration_scheme=config.integrator, max_step_size=config.dt,
                                         use_error_control=False), simulator)
    simulator.get_mutable_integrator().set_fixed_step_mode(True)

    def run():
        context = simulator.get_mutable_context()
        context.SetTime(0.0)
        plant_context = plant.GetMyMutableContextFromRoot(context)
        set_acrobot_parameters(plant, plant_context)
        plant_context.SetContinuousState(x0)
        if log is not None:
            log.FindMutableLog(context).Clear()
        simulator.Initialize()
        simulator.AdvanceTo(config.duration)

    return run


def lqr_baseline(config: SwingUpConfig):
    """The plant closed by module 4's LQR as one C++ ``AffineSystem``; returns a function that runs it."""
    module = acrobot_modules(config.R)[3]
    builder = DiagramBuilder()
    plant = AddAcrobot(builder)
    lqr = builder.AddSystem(
        AffineSystem(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros(0), np.zeros((1, 0)),
                     -module.K, module.K @ module.x)
    )
    builder.Connect(plant.get_output_port(), lqr.get_input_port())
    builder.Connect(lqr.get_output_port(), plant.get_input_port())
    return fixed_step_run(builder, plant, config, [np.pi - 0.1, 0.05, 0.0, 0.0])


N, NX, NU = 4, 4, 1  # the acrobot's modules, states and inputs
HELD = NU + 2 * N  # [u; λ; E], as the mixer holds them


def stand_in_mixer(builder, dt):
    """The C++ stand-in for the mixer: a discrete ``LinearSystem`` x[k+1] = B·v that holds module 4's
    torque and does no MOSAIC math; returns (its input, its output [u; λ; E])."""
    B = np.zeros((HELD, N * (NX + NU)))
    B[0, (N - 1) * (NX + NU) + NX] = 1.0
    system = builder.AddSystem(LinearSystem(np.zeros((HELD, HELD)), B, np.eye(HELD),
                                            np.zeros((HELD, N * (NX + NU))), dt))
    return system.get_input_port(), system.get_output_port()


def package_module(builder, module, dt):
    """The package's ``module_i``; returns (its input, its output [r_i; u_i])."""
    part = AddMosaicModule(builder, module, dt=dt)
    return part.inputs, part.prediction


def framework_floor(config: SwingUpConfig, x0, add_module=package_module, add_mixer=stand_in_mixer) -> callable:
    """The swing-up's diagram (plant, noise, the hold, the stacks, the logger) with ``add_module`` for
    each module and ``add_mixer`` for the mixer, by default the package's modules and the C++ stand-in
    (see the module docstring); returns a function that runs it once."""
    dt = config.dt
    builder = DiagramBuilder()
    plant = AddAcrobot(builder)
    noise = AddTorqueNoise(builder, torque_input=plant.get_input_port(), dt=dt)
    hold = builder.AddSystem(ZeroOrderHold(dt, NX))
    inputs = builder.AddSystem(Multiplexer([NX, NX, NU]))
    outputs = builder.AddSystem(Multiplexer([NX + NU] * N))
    for i, module in enumerate(acrobot_modules(config.R)):
        port_in, port_out = add_module(builder, module, dt)
        builder.Connect(inputs.get_output_port(), port_in)
        builder.Connect(port_out, outputs.get_input_port(i))
    mixer_in, mixer_out = add_mixer(builder, dt)
    split = builder.AddSystem(Demultiplexer([NU, N, N]))
    builder.Connect(outputs.get_output_port(), mixer_in)
    builder.Connect(mixer_out, split.get_input_port())
    builder.Connect(plant.get_output_port(), hold.get_input_port())
    builder.Connect(plant.get_output_port(), inputs.get_input_port(0))
    builder.Connect(hold.get_output_port(), inputs.get_input_port(1))
    builder.Connect(split.get_output_port(0), inputs.get_input_port(2))
    builder.Connect(split.get_output_port(0), noise.command_input)
    logged = builder.AddSystem(Multiplexer([NX, HELD]))
    builder.Connect(plant.get_output_port(), logged.get_input_port(0))
    builder.Connect(mixer_out, logged.get_input_port(1))
    log = builder.AddSystem(VectorLogSink(NX + HELD, dt))
    builder.Connect(logged.get_output_port(), log.get_input_port())
    return fixed_step_run(builder, plant, config, x0, log)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--integrator", default=SwingUpConfig().integrator)
    parser.add_argument("--prior", choices=("none", "time"), default="none")
    args = parser.parse_args()
    config = SwingUpConfig(simulator=default_simulator(scheme=args.integrator))
    prior = None
    if args.prior == "time":  # the learner, imitating the default swing-up as its teacher
        run = SwingUpRunner(config).run()
        config = learner_config(simulator=config.simulator)
        observation = observe(Teacher(t=run.t, x=run.x), config=ObserveConfig(R=config.R, dt=config.dt))
        prior = imitation_prior(observation, "time", dt=config.dt, sigma=config.sigma,
                                min_symbol_duration=config.min_symbol_duration)

    start = time.perf_counter()
    runner = SwingUpRunner(config, prior=prior)
    build = time.perf_counter() - start
    mosaic = best_of(args.repeats, runner.run)
    result = runner.run()
    floor = best_of(args.repeats, framework_floor(config, config.initial()))

    baseline = best_of(args.repeats, lqr_baseline(config))
    leaves = len(runner.diagram.GetSystems())
    print(f"prior {args.prior}, integrator {config.integrator}, dt {config.dt} s, {config.duration:g} s simulated, "
          f"{leaves} leaf systems, best of {args.repeats}")
    print(f"diagram build:            {build * 1e3:8.1f} ms")
    print(f"MOSAIC swing-up:          {mosaic * 1e3:8.1f} ms  = {config.duration / mosaic:6.0f}x real time"
          f"  ({mosaic / (config.duration / config.dt) * 1e6:.1f} us per tick)")
    print(f"C++ stand-in for mixer:   {floor * 1e3:8.1f} ms  = {config.duration / floor:6.0f}x real time"
          "  (the same diagram, no Python per step: this design's floor)")
    print(f"one C++ LQR AffineSystem: {baseline * 1e3:8.1f} ms  = {config.duration / baseline:6.0f}x real time")
    print(f"ratio MOSAIC / floor:     {mosaic / floor:8.2f}")
    print(f"ratio MOSAIC / LQR:       {mosaic / baseline:8.1f}")
    print(f"(run: success {result.success}, symbols {result.symbols})")


if __name__ == "__main__":
    main()
