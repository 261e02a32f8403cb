"""Builder functions that wire MOSAIC into a user's own ``DiagramBuilder``.

:func:`AddMosaicController` closes the loop around any plant with a state output and a torque input:

::

    plant state x_k ─┬───────────────────────────► controllers ── u_1 … u_n ──┐
                     ├─► state_hold (ZOH) ─ x_{k−1} ─┐                          ▼
                     └───────────────────────────────┴► forward_models ─ r_i ─► ResponsibilityMixer ─ u ─► plant
                                                            ▲                   ▲  (optional prior λ̂)  │
                                                            └──── held u_{k−1} ◄────────────────────────┘

The measured derivative is the backward difference (x_k − x_{k−1})/dt, the mean of ẋ over the tick
just ended, under the torque that acted (u_{k−1} plus its noise); each forward model predicts it at the
midpoint ½(x_k + x_{k−1}) with u_{k−1}, the mixer's held output. This breaks the λ ↔ u loop without an
algebraic loop. Before tick 0 no tick has ended: start the hold (see
:meth:`MosaicController.SetInitialState`) at x_{−1} = x_0 − dt·f(x_0, 0), so that the first measured
derivative is f(x_0, u_{−1} = 0) as DESIGN.md asks; ``SwingUpRunner`` does this.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from pydrake.systems.framework import Context, DiagramBuilder, InputPort, OutputPort
from pydrake.systems.primitives import ZeroOrderHold

from .errors import InvalidParameterError, check_finite_array, check_positive
from .mixer import ResponsibilityMixer
from .module_systems import (
    AddForwardModels,
    AddModuleControllers,
    ForwardModelPorts,
    ModuleControllerPorts,
    check_modules,
)
from .modules import Module


class HoldsPreviousState:
    """For systems with a ``state_hold`` (ZOH of x_{k−1}) and ``modules``: how to start the hold."""

    def SetInitialState(self, root_context: Context, x0) -> None:
        """Sets the held previous state x_{−1} that tick 0's backward difference uses."""
        x0 = check_finite_array("x0", x0, (self.modules[0].num_states,))
        self.state_hold.GetMyMutableContextFromRoot(root_context).SetDiscreteState(x0)


@dataclass(frozen=True)
class MosaicController(HoldsPreviousState):
    """The systems :func:`AddMosaicController` added to the builder.

    Attributes:
        mixer: the :class:`~mosaic_drake.mixer.ResponsibilityMixer`; its ``responsibility``, ``torque``
            and ``prediction_errors`` output ports are the ones to log.
        forward_models, controllers: the ports of the modules' forward models and controllers.
        state_hold: the ``ZeroOrderHold`` that keeps x_{k−1}.
        modules: the modules, in the mixer's order.
    """

    mixer: ResponsibilityMixer
    forward_models: ForwardModelPorts
    controllers: ModuleControllerPorts
    state_hold: ZeroOrderHold
    modules: tuple[Module, ...]


def check_wiring(builder, *, outputs=None, inputs=None, names=()) -> None:
    """Checks the builder and ports a builder function was given, before Drake would abort on them.

    Raises :class:`InvalidParameterError` for a non-builder, a non-port, an input port that is
    already connected, or a system name the builder already holds (Drake needs unique names: add
    the second controller to a diagram of its own).
    """
    if not isinstance(builder, DiagramBuilder):
        raise InvalidParameterError("builder", f"builder must be a DiagramBuilder, got {type(builder).__name__}.")
    def in_builder(port) -> bool:
        system = port.get_system()
        return builder.HasSubsystemNamed(system.get_name()) and (
            builder.GetSubsystemByName(system.get_name()) is system)

    for kind, ports in ((OutputPort, outputs or {}), (InputPort, inputs or {})):
        for name, port in ports.items():
            if not isinstance(port, kind):
                raise InvalidParameterError(
                    name, f"{name} must be a Drake {kind.__name__}, got {type(port).__name__}.")
            if not in_builder(port):
                raise InvalidParameterError(name, f"{name} belongs to a system that is not in this builder.")
            if kind is InputPort and builder.IsConnectedOrExported(port):
                raise InvalidParameterError(name, f"{name} ({port.get_name()}) is already connected.")
    for name in names:
        if builder.HasSubsystemNamed(name):
            raise InvalidParameterError(
                "builder", f"builder already has a system named {name!r}; build this part in a "
                "diagram of its own.")


def AddMosaicController(
    builder: DiagramBuilder,
    *,
    plant_state: OutputPort,
    plant_torque: InputPort,
    modules: Sequence[Module],
    dt: float = 0.01,
    sigma: float = 1.0,
    epsilon: float = 0.0,
    use_prior: bool = False,
    torque_limit: float | None = None,
) -> MosaicController:
    """Adds MOSAIC's modules and mixer between ``plant_state`` and ``plant_torque`` (Eqs. 4, 13, 14, 18).

    Args:
        builder: the user's builder, which already holds the plant.
        plant_state: the plant's full-state output port x (nx).
        plant_torque: the plant's (or a noise adder's) torque input port u (nu).
        modules: the modules from :func:`~mosaic_drake.modules.build_modules`.
        dt: the tick [s]; λ and u update every dt and u is held in between.
        sigma: the softmax width σ (Eq. 4). epsilon: the brief-average time constant ε [s] (Eq. 7).
        use_prior: declare the mixer's ``prior`` input port λ̂; connect it yourself.
        torque_limit: optional |u| limit [N·m] (the paper has none).

    Returns:
        The added systems; call ``SetInitialState(root_context, x0)`` before simulating.
    """
    check_wiring(builder, outputs={"plant_state": plant_state}, inputs={"plant_torque": plant_torque},
                 names=("responsibility_mixer", "state_hold"))
    modules = check_modules(modules)
    nx, nu = modules[0].num_states, modules[0].num_inputs
    if plant_state.size() != nx or plant_torque.size() != nu:
        raise InvalidParameterError(
            "plant_state",
            f"plant_state and plant_torque must have sizes ({nx}, {nu}) to match the modules, "
            f"got ({plant_state.size()}, {plant_torque.size()}).",
        )
    dt = check_positive("dt", dt)
    mixer = builder.AddNamedSystem(
        "responsibility_mixer",
        ResponsibilityMixer(
            len(modules), nx, nu, dt=dt, sigma=sigma, epsilon=epsilon,
            use_prior=use_prior, torque_limit=torque_limit,
        ),
    )
    forward = AddForwardModels(builder, modules, derivative="backward_difference", dt=dt)
    control = AddModuleControllers(builder, modules)
    hold = builder.AddNamedSystem("state_hold", ZeroOrderHold(dt, nx))
    builder.Connect(plant_state, hold.get_input_port())
    builder.Connect(plant_state, forward.state)
    builder.Connect(hold.get_output_port(), forward.previous_state)
    builder.Connect(mixer.GetOutputPort("torque"), forward.torque)
    builder.Connect(plant_state, control.state)
    builder.Connect(forward.prediction_residuals, mixer.GetInputPort("prediction_residuals"))
    builder.Connect(control.torques, mixer.GetInputPort("module_torques"))
    builder.Connect(mixer.GetOutputPort("torque"), plant_torque)
    return MosaicController(
        mixer=mixer, forward_models=forward, controllers=control, state_hold=hold, modules=modules,
    )
