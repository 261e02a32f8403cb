"""Speed of one 30 s swing-up through Drake's Simulator (issue: core, "Speed").

Prints the wall time of the MOSAIC swing-up (4 modules, noise on, the default integrator), its
real-time factor, and the ratio to a diagram of the same plant closed by one C++ LQR ``AffineSystem``
(module 4's gain) with the same integrator and step. Best of ``--repeats`` runs; building the diagram
is timed separately. Usage: ``python benchmarks/bench_swingup.py [--repeats 5] [--integrator NAME]``.
"""

import argparse
import time

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import AffineSystem

from mosaic_drake import AddAcrobot, SwingUpConfig, SwingUpRunner, acrobot_modules, set_acrobot_parameters
from mosaic_drake.experiments.config import default_simulator


def best_of(repeats, fn):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def lqr_baseline(config: SwingUpConfig) -> Simulator:
    module = acrobot_modules(config.R)[3]
    builder = DiagramBuilder()
    plant = AddAcrobot(builder)
    lqr = builder.AddSystem(
        AffineSystem(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros(0), np.zeros((1, 0)),
                     -module.K, module.K @ module.x)
    )
    builder.Connect(plant.get_output_port(), lqr.get_input_port())
    builder.Connect(lqr.get_output_port(), plant.get_input_port())
    simulator = Simulator(builder.Build())
    ApplySimulatorConfig(
        SimulatorConfig(integration_scheme=config.integrator, max_step_size=config.dt,
                        use_error_control=False),
        simulator,
    )
    simulator.get_mutable_integrator().set_fixed_step_mode(True)
    return simulator, plant


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--integrator", default=SwingUpConfig().integrator)
    args = parser.parse_args()
    config = SwingUpConfig(simulator=default_simulator(scheme=args.integrator))

    start = time.perf_counter()
    runner = SwingUpRunner(config)
    build = time.perf_counter() - start
    mosaic = best_of(args.repeats, runner.run)
    result = runner.run()

    simulator, plant = lqr_baseline(config)

    def run_baseline():
        context = simulator.get_mutable_context()
        context.SetTime(0.0)
        plant_context = plant.GetMyMutableContextFromRoot(context)
        set_acrobot_parameters(plant, plant_context)
        plant_context.SetContinuousState([np.pi - 0.1, 0.05, 0.0, 0.0])
        simulator.Initialize()
        simulator.AdvanceTo(config.duration)

    baseline = best_of(args.repeats, run_baseline)
    leaves = len(runner.diagram.GetSystems())
    print(f"integrator {config.integrator}, dt {config.dt} s, {config.duration:g} s simulated, "
          f"{leaves} leaf systems, best of {args.repeats}")
    print(f"diagram build:            {build * 1e3:8.1f} ms")
    print(f"MOSAIC swing-up:          {mosaic * 1e3:8.1f} ms  = {config.duration / mosaic:6.0f}x real time"
          f"  ({mosaic / (config.duration / config.dt) * 1e6:.1f} us per tick)")
    print(f"one C++ LQR AffineSystem: {baseline * 1e3:8.1f} ms  = {config.duration / baseline:6.0f}x real time")
    print(f"ratio MOSAIC / LQR:       {mosaic / baseline:8.1f}")
    print(f"(run: success {result.success}, symbols {result.symbols})")


if __name__ == "__main__":
    main()
