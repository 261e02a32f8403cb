"""Other designs of the per-trial swing-up diagram, prototyped and timed against the package's own.

The package's diagram (``bench_swingup.py``) runs below the 250x real-time goal; this script measures
what other designs would give, so that the floor is a measurement of designs, not a guess. Every row is
the 30 s swing-up diagram (plant, noise, hold, stacks, logger, the default fixed-step RK3 at dt) with
one part replaced, best of ``--repeats`` runs, all in one process and alternated:

* ``package``: the package's swing-up (``SwingUpRunner``): 4 ``module_i`` diagrams of 3 C++ primitives
  each (affine, Drake's ``WrapToSystem``, affine) and the Python ``ResponsibilityMixer``;
* ``C++ stand-in mixer``: the same diagram with the mixer replaced by a C++ ``LinearSystem`` that does
  no MOSAIC math (``bench_swingup.py``'s floor);
* ``Python stand-in (read + 1 write)``: the stand-in as a Python system: once per tick it reads the
  modules' port and writes its one state, no MOSAIC math (the least any Python mixer does);
* ``stand-in, one-leaf modules``: the stand-in, and each module one C++ ``MatrixGain`` (no wrap, so
  not MOSAIC's model: the lower bound of any design whose module is one C++ leaf);
* ``stand-in, symbolic modules``: each module one ``SymbolicVectorSystem`` computing the module's
  exact outputs, the wrap as ``u - span*floor((u - low)/span)``. In pydrake 1.51 a
  ``SymbolicVectorSystem`` without continuous state aborts the process inside a diagram with
  continuous state (``DoCalcTimeDerivatives`` demands it), so each carries one constant state;
* ``symbolic mixer``: the package's modules and a C++ mixer: the tick as one ``SymbolicVectorSystem``
  (the same equations, σ, ε and the limit as its parameters) feeding a ``ZeroOrderHold``;
* ``Python mixer as output + hold``: the package's modules, the tick as a Python output port feeding a
  C++ ``ZeroOrderHold`` (one Python call per tick, no Python event);
* ``LQR loop`` and ``LQR loop + Python no-op update``: one C++ LQR closing the plant, alone and with a
  Python system whose periodic discrete update does nothing: the cost of calling Python once per tick.

Usage: ``python benchmarks/bench_designs.py [--repeats 7]``.
"""

import argparse
import math

import numpy as np
from pydrake.symbolic import MakeVectorVariable, Variable, exp, floor
from pydrake.symbolic import max as sym_max
from pydrake.symbolic import min as sym_min
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import AffineSystem, MatrixGain, Multiplexer, SymbolicVectorSystem, ZeroOrderHold

from bench_swingup import HELD, N, NU, NX, best_of, fixed_step_run, framework_floor, package_module, stand_in_mixer
from mosaic_drake import AddAcrobot, SwingUpConfig, SwingUpRunner, acrobot_modules
from mosaic_drake.core.tick import scalar_tick



def _wrap(u, low, high):
    span = high - low
    return u - span * floor((u - low) / span)


def symbolic_module(module, dt):
    """Module i's [r_i; u_i] from [x_k; x_{k-1}; u_{k-1}] as one SymbolicVectorSystem (see above)."""
    v = MakeVectorVariable(2 * NX + NU, "v")
    a, b, u = v[:NX], v[NX:2 * NX], v[2 * NX:]

    def wrapped(w):
        return np.array([_wrap(w[j], -module.x[j] - math.pi, -module.x[j] + math.pi)
                         if j in module.angle_indices else w[j] for j in range(NX)])

    wm, wa = wrapped(-0.5 * a - 0.5 * b), wrapped(-1.0 * a)
    r = module.c + module.A @ (-wm - module.x) + module.B @ u - (a - b) / dt
    constant = MakeVectorVariable(1, "z")
    return SymbolicVectorSystem(state=constant, input=v, dynamics=[0.0 * constant[0]],
                                output=np.concatenate([r, module.K @ wa + module.K @ module.x]))


def symbolic_tick(dt):
    """The tick without a prior as a SymbolicVectorSystem: [v; held] -> the next [u; λ; E]."""
    v, held = MakeVectorVariable(N * (NX + NU), "v"), MakeVectorVariable(HELD, "held")
    sigma, epsilon, limit = Variable("sigma"), Variable("epsilon"), Variable("limit")
    w, a = NX + NU, exp(-dt / epsilon)
    E = [a * held[NU + N + i] + (1 - a) * sum(v[i * w + j] * v[i * w + j] for j in range(NX)) for i in range(N)]
    best = E[0]
    for x in E[1:]:
        best = sym_min(best, x)
    weights = [exp((best - x) / (2 * sigma * sigma)) for x in E]
    total = sum(weights[1:], weights[0])
    lam = [x / total for x in weights]
    u = [sym_min(sym_max(sum(lam[i] * v[i * w + NX + k] for i in range(N)), -limit), limit) for k in range(NU)]
    constant = MakeVectorVariable(1, "z")
    return SymbolicVectorSystem(state=constant, input=np.concatenate([v, held]), parameter=[sigma, epsilon, limit],
                                dynamics=[0.0 * constant[0]], output=np.array(u + lam + E))


class PythonTick(LeafSystem):
    """The package's scalar tick (no prior) as a Python output port: [v; held] -> the next [u; λ; E]."""

    def __init__(self):
        super().__init__()
        self.v = self.DeclareVectorInputPort("v", N * (NX + NU))
        self.held = self.DeclareVectorInputPort("held", HELD)
        self.DeclareNumericParameter(BasicVector([1.0, 0.0, math.inf]))
        self.tick = scalar_tick(N, NX, NU)
        self.DeclareVectorOutputPort("next", HELD, self.calc, prerequisites_of_calc={
            self.v.ticket(), self.held.ticket(), self.all_parameters_ticket()})

    def calc(self, context, output):
        sigma, _, limit = context.get_numeric_parameter(0).get_value().tolist()
        u, lam, e, finite = self.tick(self.v.Eval(context).tolist(), None, 0.0, 1.0 / (2.0 * sigma**2), limit)
        if not finite:
            raise RuntimeError("not finite")
        output.SetFromVector(u + lam + e)


class PythonCopy(LeafSystem):
    """The least a Python mixer does: once per tick it reads the modules' port and writes one state
    (module 4's torque, as the stand-in), no MOSAIC math."""

    def __init__(self, dt):
        super().__init__()
        self.v = self.DeclareVectorInputPort("v", N * (NX + NU))
        self.held = self.DeclareDiscreteState(HELD)
        self.DeclareStateOutputPort("held", self.held)
        self.DeclarePeriodicDiscreteUpdateEvent(dt, 0.0, self.update)

    def update(self, context, state):
        v = self.v.Eval(context).tolist()
        state.set_value(self.held, [v[(N - 1) * (NX + NU) + NX]] + [1.0 / N] * N + [0.0] * N)


def held_mixer(builder, tick_system, dt):
    """tick_system [v; held] -> next, held by a ZeroOrderHold; returns (its v input, the held output)."""
    tick = builder.AddSystem(tick_system)
    hold = builder.AddSystem(ZeroOrderHold(dt, HELD))
    builder.Connect(tick.get_output_port(), hold.get_input_port())
    if isinstance(tick_system, PythonTick):
        builder.Connect(hold.get_output_port(), tick_system.held)
        return tick_system.v, hold.get_output_port()
    stack = builder.AddSystem(Multiplexer([N * (NX + NU), HELD]))
    builder.Connect(stack.get_output_port(), tick.get_input_port())
    builder.Connect(hold.get_output_port(), stack.get_input_port(1))
    return stack.get_input_port(0), hold.get_output_port()


def one_leaf_module(builder, module, dt):
    """A module as one C++ ``MatrixGain`` (not MOSAIC's model: no wrap)."""
    system = builder.AddSystem(MatrixGain(np.hstack([np.zeros((NX + NU, 2 * NX)), np.ones((NX + NU, NU))])))
    return system.get_input_port(), system.get_output_port()


def symbolic_leaf_module(builder, module, dt):
    system = builder.AddSystem(symbolic_module(module, dt))
    return system.get_input_port(), system.get_output_port()


def python_copy_mixer(builder, dt):
    copy = builder.AddSystem(PythonCopy(dt))
    return copy.get_input_port(), copy.get_output_port()


MODULES = {"package": package_module, "one-leaf": one_leaf_module, "symbolic": symbolic_leaf_module}
MIXERS = {"stand-in": stand_in_mixer, "python-copy": python_copy_mixer,
          "symbolic": lambda builder, dt: held_mixer(builder, symbolic_tick(dt), dt),
          "python": lambda builder, dt: held_mixer(builder, PythonTick(), dt)}


def design(config, x0, module_kind: str, mixer_kind: str):
    """The swing-up diagram with the given module and mixer; returns a function that runs it once."""
    return framework_floor(config, x0, MODULES[module_kind], MIXERS[mixer_kind])


class PythonNoOp(LeafSystem):
    def __init__(self, dt):
        super().__init__()
        self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(dt, 0.0, lambda context, state: None)


def lqr_loop(config, with_python: bool):
    module = acrobot_modules(config.R)[3]
    builder = DiagramBuilder()
    plant = AddAcrobot(builder)
    lqr = builder.AddSystem(AffineSystem(np.zeros((0, 0)), np.zeros((0, NX)), np.zeros(0), np.zeros((NU, 0)),
                                         -module.K, module.K @ module.x))
    builder.Connect(plant.get_output_port(), lqr.get_input_port())
    builder.Connect(lqr.get_output_port(), plant.get_input_port())
    if with_python:
        builder.AddSystem(PythonNoOp(config.dt))
    return fixed_step_run(builder, plant, config, [math.pi - 0.1, 0.05, 0.0, 0.0])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    config = SwingUpConfig()
    x0 = config.initial()
    runs = {
        "package": SwingUpRunner(config).run,
        "C++ stand-in mixer": design(config, x0, "package", "stand-in"),
        "Python stand-in (read + 1 write)": design(config, x0, "package", "python-copy"),
        "stand-in, one-leaf modules": design(config, x0, "one-leaf", "stand-in"),
        "stand-in, symbolic modules": design(config, x0, "symbolic", "stand-in"),
        "symbolic mixer": design(config, x0, "package", "symbolic"),
        "Python mixer as output + hold": design(config, x0, "package", "python"),
        "LQR loop": lqr_loop(config, False),
        "LQR loop + Python no-op update": lqr_loop(config, True),
    }
    best = {name: math.inf for name in runs}
    for _ in range(args.repeats):  # alternated, so a change in the machine's speed hits every row
        for name, run in runs.items():
            best[name] = min(best[name], best_of(1, run))
    ticks = config.duration / config.dt
    print(f"{config.duration:g} s simulated, dt {config.dt} s, {config.integrator}, best of {args.repeats}, alternated")
    for name, seconds in best.items():
        print(f"{name:32s} {seconds * 1e3:8.1f} ms  {config.duration / seconds:6.0f}x real time"
              f"  {seconds / ticks * 1e6:6.1f} us per tick  {seconds / best['package']:5.2f} of package")
    print(f"Python call per tick (no-op update): {(best['LQR loop + Python no-op update'] - best['LQR loop']) / ticks * 1e6:.1f} us")


if __name__ == "__main__":
    main()
