"""Builder functions that wire MOSAIC into a user's own ``DiagramBuilder`` (the paper's Fig. 2).

:func:`AddMosaicController` closes the loop around any plant with a state output and a torque input
(the control half of Fig. 2):

::

    plant state x_k ─┬──────────────────────► module_inputs ─► module_1 … module_n ─► module_predictions ─► responsibility_mixer ─ u ─► plant
                     └─► state_hold ─ x_{k−1} ─►     ▲                  [r_i; u_i] each                      │ (optional log λ̂)
                                                     └──────────────────── held u_{k−1} ◄───────────────────┘

Each ``module_i`` (:func:`~mosaic_drake.systems.module.AddMosaicModule`) holds its forward model and its
controller. The measured derivative is the backward difference (x_k − x_{k−1})/dt, the mean of ẋ over
the tick just ended, under the torque that acted (u_{k−1} plus its noise); each forward model predicts
it at the midpoint ½(x_k + x_{k−1}) with u_{k−1}, the mixer's held output. This breaks the λ ↔ u loop
without an algebraic loop. Before tick 0 no tick has ended: start the hold (see
:meth:`MosaicController.SetInitialState`) at x_{−1} = x_0 − dt·f(x_0, 0), so that the first measured
derivative is f(x_0, u_{−1} = 0) as DESIGN.md asks; the swing-up experiment does this.

:func:`AddMosaicObserver` is the recognition half: the same modules replay an observed state signal
(Eqs. 5–8) into a mixer in observation mode.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from pydrake.systems.framework import Context, DiagramBuilder, InputPort, OutputPort
from pydrake.systems.primitives import Multiplexer, ZeroOrderHold

from ..core.errors import InvalidParameterError, check_finite_array, check_positive
from ..core.modules import Module, check_modules
from .mixer import ResponsibilityMixer
from .module import AddMosaicModule, MosaicModule
from .wiring import check_wiring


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
        mixer: the :class:`~mosaic_drake.systems.mixer.ResponsibilityMixer`; its ``responsibility``,
            ``torque`` and ``prediction_errors`` output ports are the ones to log.
        module_systems: each module's ``module_i`` system and ports, in the mixer's order.
        state_hold: the ``ZeroOrderHold`` that keeps x_{k−1}.
        modules: the module records, in the mixer's order.
    """

    mixer: ResponsibilityMixer
    module_systems: tuple[MosaicModule, ...]
    state_hold: ZeroOrderHold
    modules: tuple[Module, ...]


@dataclass(frozen=True)
class MosaicObserver(HoldsPreviousState):
    """The systems :func:`AddMosaicObserver` added; log ``mixer``'s ``responsibility`` for λ_obs."""

    mixer: ResponsibilityMixer
    module_systems: tuple[MosaicModule, ...]
    state_hold: ZeroOrderHold
    modules: tuple[Module, ...]


def _add_modules(builder, modules, dt, mode, mixer, sizes):
    """Adds ``module_inputs`` (a ``Multiplexer`` of the module's input signals), ``module_1`` …
    ``module_n`` and ``module_predictions`` (a ``Multiplexer`` of their [r_i; u_i]) into the mixer.

    One stack of inputs shared by all modules and one stack of their outputs cost fewer systems per tick
    than a stack inside each module and a mixer port per module (benchmarks/bench_swingup.py).
    """
    inputs = builder.AddNamedSystem("module_inputs", Multiplexer(sizes))
    nx, nu = modules[0].num_states, modules[0].num_inputs
    outputs = builder.AddNamedSystem("module_predictions", Multiplexer([nx + nu] * len(modules)))
    added = []
    for i, module in enumerate(modules):
        part = AddMosaicModule(builder, module, dt=dt, mode=mode)
        builder.Connect(inputs.get_output_port(), part.inputs)
        builder.Connect(part.prediction, outputs.get_input_port(i))
        added.append(part)
    builder.Connect(outputs.get_output_port(), mixer.GetInputPort("module_predictions"))
    return tuple(added), inputs


def _module_names(modules) -> tuple[str, ...]:
    return tuple(f"module_{m.index}" for m in modules) + ("module_inputs", "module_predictions")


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
        modules: the modules from :func:`~mosaic_drake.core.modules.build_modules`.
        dt: the tick [s]; λ and u update every dt and u is held in between.
        sigma: the softmax width σ (Eq. 4). epsilon: the brief-average time constant ε [s] (Eq. 7).
        use_prior: declare the mixer's ``log_prior`` input port log λ̂; connect it yourself.
        torque_limit: optional |u| limit [N·m] (the paper has none).

    Returns:
        The added systems; call ``SetInitialState(root_context, x0)`` before simulating.
    """
    modules = check_modules(modules)
    check_wiring(builder, outputs={"plant_state": plant_state}, inputs={"plant_torque": plant_torque},
                 names=("responsibility_mixer", "state_hold") + _module_names(modules))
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
    hold = builder.AddNamedSystem("state_hold", ZeroOrderHold(dt, nx))
    builder.Connect(plant_state, hold.get_input_port())
    parts, stack = _add_modules(builder, modules, dt, "control", mixer, [nx, nx, nu])
    builder.Connect(plant_state, stack.get_input_port(0))
    builder.Connect(hold.get_output_port(), stack.get_input_port(1))
    builder.Connect(mixer.GetOutputPort("torque"), stack.get_input_port(2))
    builder.Connect(mixer.GetOutputPort("torque"), plant_torque)
    return MosaicController(mixer=mixer, module_systems=parts, state_hold=hold, modules=modules)


def AddMosaicObserver(
    builder: DiagramBuilder,
    *,
    observed_state: OutputPort,
    modules: Sequence[Module],
    dt: float = 0.01,
    sigma: float = 2.0,
    epsilon: float = 0.02,
) -> MosaicObserver:
    """Adds the recognition half of Fig. 2: λ_obs from an observed state signal (Eqs. 5–8).

    Each module's controller proposes its own torque u_i = μ_i(x_obs) over the tick just ended (Eq. 5),
    its forward model predicts with it (Eq. 6), and the mixer (σ_obs, ε) turns the briefly averaged
    errors (Eq. 7) into λ_obs (Eq. 8).
    """
    modules = check_modules(modules)
    check_wiring(builder, outputs={"observed_state": observed_state},
                 names=("observation_mixer", "observed_state_hold") + _module_names(modules))
    n, nx, nu = len(modules), modules[0].num_states, modules[0].num_inputs
    if observed_state.size() != nx:
        raise InvalidParameterError(
            "observed_state", f"observed_state must have size {nx}, got {observed_state.size()}."
        )
    dt = check_positive("dt", dt)
    mixer = builder.AddNamedSystem(
        "observation_mixer", ResponsibilityMixer(n, nx, nu, dt=dt, sigma=sigma, epsilon=epsilon)
    )
    hold = builder.AddNamedSystem("observed_state_hold", ZeroOrderHold(dt, nx))
    builder.Connect(observed_state, hold.get_input_port())
    parts, stack = _add_modules(builder, modules, dt, "observe", mixer, [nx, nx])
    builder.Connect(observed_state, stack.get_input_port(0))
    builder.Connect(hold.get_output_port(), stack.get_input_port(1))
    return MosaicObserver(mixer=mixer, module_systems=parts, state_hold=hold, modules=modules)
