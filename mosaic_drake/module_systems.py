"""Drake systems for the modules' forward models (Eq. 14) and LQR controllers (Eq. 13).

:func:`AddForwardModels` and :func:`AddModuleControllers` each add a short chain of Drake's C++
primitives to the caller's builder, computing every module's output at once over a vector port (module
i's block is rows i·nx … (i+1)·nx − 1), and return a record of the named ports to connect. No Python
runs in them during a step. They are vectorized over the modules and added flat, not as one system per
module, because Drake's cost per simulation step grows with the number of leaf systems (a nested
``Diagram`` costs about 1.7× the same leaves added flat). Measured on a 30 s swing-up with the same
mixer: 4 modules as 2–3 flat leaves each ran at 194× real time, the banks at 229×; with the final mixer
the banks run at about 320× (``benchmarks/bench_swingup.py``).

wrap(x − x_i), with the angles in (−π, π] as DESIGN.md fixes, is computed with one ``WrapToSystem``
for all modules. That system wraps into half-open intervals [low, high), so the chain wraps the
*negated* state: w_i = wrap into [−x_i − π, −x_i + π) of −x, and then wrap(x − x_i) = −w_i − x_i lies
in (−π, π]; the sign is folded into the following ``AffineSystem``. (The boundary matters: the paper's
start θ2 = 0 lies exactly on it for the modules with θ2 = π.)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Optional

import numpy as np
from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort, System
from pydrake.systems.primitives import AffineSystem, Multiplexer, WrapToSystem

from .errors import InvalidParameterError, check_positive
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


def _negated_wrap(modules, size: int) -> WrapToSystem:
    """Wraps entry i·nx + j (module i's angle j) of a ``size`` input into [−x_i[j] − π, −x_i[j] + π)."""
    nx = modules[0].num_states
    wrap = WrapToSystem(size)
    for i, m in enumerate(modules):
        for j in m.angle_indices:
            wrap.set_interval(i * nx + j, -m.x[j] - np.pi, -m.x[j] + np.pi)
    return wrap


@dataclass(frozen=True)
class ForwardModelPorts:
    """The modules' forward models (Eq. 14; Eq. 6) and their prediction residuals, as added.

    Each module predicts ẋ̂_i = c_i + A_i·wrap(x − x_i) + B_i·u_i; the output is the residual
    r_i = ẋ̂_i − ẋ against the measured derivative ẋ, whose squared norm is the prediction error of
    Eqs. 2 and 7.

    Attributes:
        modules: the modules, in block order.
        state: input port x (nx): x_k, or x_obs(t) when observing.
        previous_state: input port x_{k−1} (nx) with ``derivative="backward_difference"``, else None.
        measured_derivative: input port ẋ (nx) with ``derivative="input"``, else None.
        torque: input port, u (nu) shared by every module when ``shared_torque``, else the modules' own
            torques u_1 … u_n stacked (n·nu), as when observing (Eq. 6).
        prediction_residuals: output port r_1 … r_n stacked (n·nx), direct feedthrough of the inputs.
        systems: the leaf systems added.
    """

    modules: tuple[Module, ...]
    state: InputPort
    previous_state: Optional[InputPort]
    measured_derivative: Optional[InputPort]
    torque: InputPort
    prediction_residuals: OutputPort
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
    builder: DiagramBuilder,
    modules: Sequence[Module],
    *,
    derivative: str = "input",
    dt: Optional[float] = None,
    shared_torque: bool = True,
    name: str = "forward_models",
) -> ForwardModelPorts:
    """Adds every module's forward model (Eq. 14) and its residual against the measured ẋ.

    Args:
        builder: where to add the systems.
        modules: the modules.
        derivative: how ẋ is measured. ``"input"``: from the ``measured_derivative`` port, and the
            models are evaluated at ``state`` (observing a trajectory). ``"backward_difference"``:
            ẋ = (x_k − x_{k−1})/dt from ``state`` and ``previous_state``, the mean derivative over the
            tick just ended, and the models are evaluated at the midpoint ½(x_k + x_{k−1}), where
            that mean is second-order accurate (closing the loop around a plant).
        dt: the tick [s], needed for ``"backward_difference"``.
        shared_torque: one torque for every module (control), or each module's own (observing).
        name: prefix of the added systems' names.
    """
    modules = check_modules(modules)
    n, nx, nu = len(modules), modules[0].num_states, modules[0].num_inputs
    torque_size = nu if shared_torque else n * nu
    if derivative == "input":
        at_a, at_b, slope_a, slope_b = 1.0, 0.0, 0.0, 1.0  # models at a = x; ẋ = b
    elif derivative == "backward_difference":
        dt = check_positive("dt", dt)
        at_a, at_b, slope_a, slope_b = 0.5, 0.5, 1.0 / dt, -1.0 / dt  # at ½(a + b); ẋ = (a − b)/dt
    else:
        raise InvalidParameterError(
            "derivative", f"derivative must be 'input' or 'backward_difference', got {derivative!r}."
        )
    stack = builder.AddNamedSystem(f"{name}_stack_inputs", Multiplexer([nx, nx, torque_size]))
    # [a; b; u] ↦ [−(at_a·a + at_b·b) once per module; a; b; u], then wrap the per-module angles.
    eye = np.eye(nx)
    prepare = np.zeros((n * nx + 2 * nx + torque_size, 2 * nx + torque_size))
    for i in range(n):
        prepare[i * nx:(i + 1) * nx, :nx] = -at_a * eye
        prepare[i * nx:(i + 1) * nx, nx:2 * nx] = -at_b * eye
    prepare[n * nx:, :] = np.eye(2 * nx + torque_size)
    negate = builder.AddNamedSystem(f"{name}_negate_state", _static_affine(prepare, np.zeros(len(prepare))))
    wrap = builder.AddNamedSystem(f"{name}_wrap_angles", _negated_wrap(modules, len(prepare)))
    # r_i = c_i + A_i·(−w_i − x_i) + B_i·u_i − (slope_a·a + slope_b·b)
    D = np.zeros((n * nx, len(prepare)))
    y0 = np.zeros(n * nx)
    a_cols, b_cols = slice(n * nx, n * nx + nx), slice(n * nx + nx, n * nx + 2 * nx)
    for i, m in enumerate(modules):
        rows = slice(i * nx, (i + 1) * nx)
        D[rows, rows] = -m.A
        u0 = n * nx + 2 * nx + (0 if shared_torque else i * nu)
        D[rows, u0:u0 + nu] = m.B
        D[rows, a_cols] = -slope_a * eye
        D[rows, b_cols] = -slope_b * eye
        y0[rows] = m.c - m.A @ m.x
    linear = builder.AddNamedSystem(name, _static_affine(D, y0))
    builder.Connect(stack.get_output_port(), negate.get_input_port())
    builder.Connect(negate.get_output_port(), wrap.get_input_port())
    builder.Connect(wrap.get_output_port(), linear.get_input_port())
    second = stack.get_input_port(1)
    return ForwardModelPorts(
        modules=modules,
        state=stack.get_input_port(0),
        previous_state=second if derivative == "backward_difference" else None,
        measured_derivative=second if derivative == "input" else None,
        torque=stack.get_input_port(2),
        prediction_residuals=linear.get_output_port(),
        systems=(stack, negate, wrap, linear),
    )


def AddModuleControllers(
    builder: DiagramBuilder, modules: Sequence[Module], *, name: str = "controllers"
) -> ModuleControllerPorts:
    """Adds every module's LQR controller (Eq. 13) to ``builder``; returns their ports."""
    modules = check_modules(modules)
    n, nx, nu = len(modules), modules[0].num_states, modules[0].num_inputs
    copies = np.vstack([-np.eye(nx)] * n)  # x ↦ [−x; …; −x], then wrapped per module into w_i
    negate = builder.AddNamedSystem(f"{name}_negate_state", _static_affine(copies, np.zeros(n * nx)))
    wrap = builder.AddNamedSystem(f"{name}_wrap_angles", _negated_wrap(modules, n * nx))
    D = np.zeros((n * nu, n * nx))
    y0 = np.zeros(n * nu)
    for i, m in enumerate(modules):
        D[i * nu:(i + 1) * nu, i * nx:(i + 1) * nx] = m.K  # −K_i·wrap(x − x_i) = K_i·(w_i + x_i)
        y0[i * nu:(i + 1) * nu] = m.K @ m.x
    gain = builder.AddNamedSystem(name, _static_affine(D, y0))
    builder.Connect(negate.get_output_port(), wrap.get_input_port())
    builder.Connect(wrap.get_output_port(), gain.get_input_port())
    return ModuleControllerPorts(
        modules=modules, state=negate.get_input_port(), torques=gain.get_output_port(),
        systems=(negate, wrap, gain),
    )
