"""Drake systems for the modules' forward models (Eq. 14) and LQR controllers (Eq. 13).

:func:`AddForwardModels` and :func:`AddModuleControllers` each add a short chain of Drake's C++
primitives to the caller's builder, computing every module's output at once over a vector port (module
i's block is rows i·nx … (i+1)·nx − 1), and return a record of the named ports to connect. No Python
runs in them during a step. They are vectorized over the modules and added flat, not as one system per
module inside a nested ``Diagram``, because Drake's cost per simulation step grows with the number of
leaf systems: 4 modules as 2–3 leaves each ran at 194× real time, the banks at over 300× (see
``benchmarks/bench_swingup.py``).

wrap(x − x_i), with the angles in (−π, π] as DESIGN.md fixes, is computed with one ``WrapToSystem``
for all modules. That system wraps into half-open intervals [low, high), so the chain wraps the
*negated* state: w_i = wrap into [−x_i − π, −x_i + π) of −x, and then wrap(x − x_i) = −w_i − x_i lies
in (−π, π]; the sign is folded into the following ``AffineSystem``. (The boundary matters: the paper's
start θ2 = 0 lies exactly on it for the modules with θ2 = π.)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort, System
from pydrake.systems.primitives import AffineSystem, Multiplexer, WrapToSystem

from .errors import InvalidParameterError
from .modules import Module


def check_modules(modules: Sequence[Module]) -> tuple[Module, ...]:
    """Returns ``modules`` as a tuple after checking they are Module records of one size."""
    modules = tuple(modules)
    if not modules or not all(isinstance(m, Module) for m in modules):
        raise InvalidParameterError(
            "modules", "modules must be a non-empty list of Module records (see build_modules)."
        )
    shapes = {(m.num_states, m.num_inputs) for m in modules}
    if len(shapes) != 1:
        raise InvalidParameterError(
            "modules", f"modules must share one state and input size, got {sorted(shapes)}."
        )
    return modules


def _static_affine(D: np.ndarray, y0: np.ndarray) -> AffineSystem:
    """y = D·u + y0, a stateless ``AffineSystem``."""
    rows, cols = D.shape
    return AffineSystem(
        np.zeros((0, 0)), np.zeros((0, cols)), np.zeros(0), np.zeros((rows, 0)), D, y0
    )


def _add_wrapped_copies(builder, modules, name, extra: int):
    """Adds [x; v] ↦ [w_1; …; w_n; v] with w_i = −x wrapped so that −w_i − x_i = wrap(x − x_i).

    ``v`` (of size ``extra``) passes through. Returns (input port, output port).
    """
    n, nx = len(modules), modules[0].num_states
    copy = np.zeros((n * nx + extra, nx + extra))
    for i in range(n):
        copy[i * nx:(i + 1) * nx, :nx] = -np.eye(nx)
    copy[n * nx:, nx:] = np.eye(extra)
    replicate = builder.AddNamedSystem(f"{name}_negate_state", _static_affine(copy, np.zeros(len(copy))))
    wrap = builder.AddNamedSystem(f"{name}_wrap_angles", WrapToSystem(n * nx + extra))
    for i, m in enumerate(modules):
        for j in m.angle_indices:
            wrap.set_interval(i * nx + j, -m.x[j] - np.pi, -m.x[j] + np.pi)
    builder.Connect(replicate.get_output_port(), wrap.get_input_port())
    return replicate.get_input_port(), wrap.get_output_port()


@dataclass(frozen=True)
class ForwardModelPorts:
    """The modules' forward models ẋ̂_i = c_i + A_i·wrap(x − x_i) + B_i·u_i (Eq. 14; Eq. 6), as added.

    Attributes:
        modules: the modules, in block order.
        state: input port x (nx).
        torque: input port, u (nu) shared by every module when ``shared_torque``, else the modules' own
            torques u_1 … u_n stacked (n·nu), as when observing (Eq. 6).
        predicted_derivatives: output port ẋ̂_1 … ẋ̂_n stacked (n·nx), direct feedthrough of both inputs.
        systems: the leaf systems added.
    """

    modules: tuple[Module, ...]
    state: InputPort
    torque: InputPort
    predicted_derivatives: OutputPort
    systems: tuple[System, ...]


@dataclass(frozen=True)
class ModuleControllerPorts:
    """The modules' LQR controllers u_i = −K_i·wrap(x − x_i) (Eq. 13; Eq. 5), as added.

    Attributes:
        modules: the modules, in block order.
        state: input port x (nx).
        torques: output port u_1 … u_n stacked (n·nu), direct feedthrough of x.
        systems: the leaf systems added.
    """

    modules: tuple[Module, ...]
    state: InputPort
    torques: OutputPort
    systems: tuple[System, ...]


def AddForwardModels(
    builder: DiagramBuilder, modules: Sequence[Module], *, shared_torque: bool = True,
    name: str = "forward_models",
) -> ForwardModelPorts:
    """Adds every module's forward model (Eq. 14) to ``builder``; returns their ports."""
    modules = check_modules(modules)
    n, nx, nu = len(modules), modules[0].num_states, modules[0].num_inputs
    torque_size = nu if shared_torque else n * nu
    stack = builder.AddNamedSystem(f"{name}_stack_state_torque", Multiplexer([nx, torque_size]))
    copies_in, copies_out = _add_wrapped_copies(builder, modules, name, torque_size)
    D = np.zeros((n * nx, n * nx + torque_size))
    y0 = np.zeros(n * nx)
    for i, m in enumerate(modules):
        rows = slice(i * nx, (i + 1) * nx)
        D[rows, rows] = -m.A  # A_i·wrap(x − x_i) = A_i·(−w_i − x_i)
        cols = slice(n * nx, n * nx + nu) if shared_torque else slice(n * nx + i * nu, n * nx + (i + 1) * nu)
        D[rows, cols] = m.B
        y0[rows] = m.c - m.A @ m.x
    linear = builder.AddNamedSystem(name, _static_affine(D, y0))
    builder.Connect(stack.get_output_port(), copies_in)
    builder.Connect(copies_out, linear.get_input_port())
    return ForwardModelPorts(
        modules=modules,
        state=stack.get_input_port(0),
        torque=stack.get_input_port(1),
        predicted_derivatives=linear.get_output_port(),
        systems=(stack, copies_in.get_system(), copies_out.get_system(), linear),
    )


def AddModuleControllers(
    builder: DiagramBuilder, modules: Sequence[Module], *, name: str = "controllers"
) -> ModuleControllerPorts:
    """Adds every module's LQR controller (Eq. 13) to ``builder``; returns their ports."""
    modules = check_modules(modules)
    n, nx, nu = len(modules), modules[0].num_states, modules[0].num_inputs
    copies_in, copies_out = _add_wrapped_copies(builder, modules, name, 0)
    D = np.zeros((n * nu, n * nx))
    y0 = np.zeros(n * nu)
    for i, m in enumerate(modules):
        D[i * nu:(i + 1) * nu, i * nx:(i + 1) * nx] = m.K  # −K_i·wrap(x − x_i) = K_i·(w_i + x_i)
        y0[i * nu:(i + 1) * nu] = m.K @ m.x
    gain = builder.AddNamedSystem(name, _static_affine(D, y0))
    builder.Connect(copies_out, gain.get_input_port())
    return ModuleControllerPorts(
        modules=modules, state=copies_in, torques=gain.get_output_port(),
        systems=(copies_in.get_system(), copies_out.get_system(), gain),
    )
