"""MOSAIC as one Drake component (the paper's Fig. 2): a controller and an observer, each one ``Diagram``.

:func:`MakeMosaicController` builds the control half as one ``Diagram`` (``state`` in, optional
``log_prior`` in; ``torque``, ``responsibility`` and ``prediction_errors`` out), like Drake's
``AcrobotSpongController``; :func:`AddMosaicController` adds one to a user's builder, under its own
``name``, and closes the loop around any plant with a state output and a torque input. Inside:

::

    state x_k ─┬──────────────────────► module_inputs ─► module_1 … module_n ─► module_predictions ─► responsibility_mixer ─ u ─► torque
               └─► state_hold ─ x_{k−1} ─►     ▲                  [r_i; u_i] each                      │ (optional log λ̂)
                                               └──────────────────── held u_{k−1} ◄───────────────────┘

Each ``module_i`` (:func:`~mosaic_drake.systems.module.AddMosaicModule`) holds its forward model and its
controller. The measured derivative is the backward difference (x_k − x_{k−1})/dt, the mean of ẋ over
the tick just ended, under the torque that acted (u_{k−1} plus its noise); each forward model predicts
it at the midpoint ½(x_k + x_{k−1}) with u_{k−1}, the mixer's held output. This breaks the λ ↔ u loop
without an algebraic loop. Before tick 0 no tick has ended: start the hold (see
:meth:`MosaicController.SetInitialState`) at x_{−1} = x_0 − dt·f(x_0, 0), so that the first measured
derivative is f(x_0, u_{−1} = 0); the swing-up experiment does this.

:func:`MakeMosaicObserver` / :func:`AddMosaicObserver` are the recognition half: the same modules replay
an observed state signal (Eqs. 5–8) into a mixer in observation mode.

For Drake's analysis tools (``Linearize``, ``ToAutoDiffXd``, ``Clone``) build with ``convertible=True``;
the sampled controller's state is discrete, so a closed loop with a continuous plant is linearized with
:func:`~mosaic_drake.systems.analysis.MakeUnsampledMosaicController` (see there for why;
:func:`~mosaic_drake.systems.analysis.CheckedLinearize` refuses the sampled loop where Drake would abort).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from pydrake.systems.framework import Context, Diagram, DiagramBuilder, InputPort, OutputPort
from pydrake.systems.primitives import Multiplexer, ZeroOrderHold

from ..core.errors import InvalidParameterError, check_finite_array, check_positive
from ..core.modules import Module, check_modules
from .mixer import ResponsibilityMixer
from .module import AddMosaicModule, MosaicModule
from .wiring import check_name, check_wiring


@dataclass(frozen=True)
class _MosaicPart:
    """What a MOSAIC controller and observer share: one ``Diagram`` and handles to what is inside it.

    Attributes:
        system: the part, one ``Diagram``; connect and log its exported ports.
        mixer: the :class:`~mosaic_drake.systems.mixer.ResponsibilityMixer` inside it.
        module_systems: each module's ``module_i`` system and ports, in the mixer's order.
        state_hold: the ``ZeroOrderHold`` inside it that keeps x_{k−1}.
        modules: the module records, in the mixer's order.
    """

    system: Diagram
    mixer: object
    module_systems: tuple[MosaicModule, ...]
    state_hold: ZeroOrderHold
    modules: tuple[Module, ...]

    def SetInitialState(self, root_context: Context, x0) -> None:
        """Sets the held previous state x_{−1} that tick 0's backward difference uses."""
        x0 = check_finite_array("x0", x0, (self.modules[0].num_states,))
        self.state_hold.GetMyMutableContextFromRoot(root_context).SetDiscreteState(x0)

    def SetParameters(self, root_context: Context, **values) -> None:
        """Sets the mixer's σ, ε [s] or torque limit (None: none) in ``root_context``, for this run only
        (see :meth:`~mosaic_drake.systems.mixer.ResponsibilityMixer_.SetParameters`)."""
        self.mixer.SetParameters(self.mixer.GetMyMutableContextFromRoot(root_context), **values)

    def get_responsibility_output_port(self) -> OutputPort:
        return self.system.GetOutputPort("responsibility")

    def get_prediction_errors_output_port(self) -> OutputPort:
        return self.system.GetOutputPort("prediction_errors")


@dataclass(frozen=True)
class MosaicController(_MosaicPart):
    """One MOSAIC controller (:func:`MakeMosaicController`): ``state`` (and ``log_prior``) in;
    ``torque``, ``responsibility`` and ``prediction_errors`` out. Attributes as :class:`_MosaicPart`'s."""

    def get_state_input_port(self) -> InputPort:
        return self.system.GetInputPort("state")

    def get_log_prior_input_port(self) -> InputPort:
        return self.system.GetInputPort("log_prior")

    def get_torque_output_port(self) -> OutputPort:
        return self.system.GetOutputPort("torque")


@dataclass(frozen=True)
class MosaicObserver(_MosaicPart):
    """One MOSAIC observer (:func:`MakeMosaicObserver`): ``observed_state`` in; ``responsibility``
    (λ_obs), ``log_responsibility`` (log λ_obs) and ``prediction_errors`` out."""

    def get_observed_state_input_port(self) -> InputPort:
        return self.system.GetInputPort("observed_state")

    def get_log_responsibility_output_port(self) -> OutputPort:
        return self.system.GetOutputPort("log_responsibility")


def _add_modules(builder, modules, dt, mode, mixer, sizes, convertible):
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
        part = AddMosaicModule(builder, module, dt=dt, mode=mode, convertible=convertible)
        builder.Connect(inputs.get_output_port(), part.inputs)
        builder.Connect(part.prediction, outputs.get_input_port(i))
        added.append(part)
    builder.Connect(outputs.get_output_port(), mixer.GetInputPort("module_predictions"))
    return tuple(added), inputs


def MakeMosaicController(
    modules: Sequence[Module],
    *,
    dt: float = 0.01,
    sigma: float = 1.0,
    epsilon: float = 0.0,
    use_prior: bool = False,
    torque_limit: float | None = None,
    name: str = "mosaic",
    convertible: bool = False,
    error_scale: str = "derivative",
) -> MosaicController:
    """MOSAIC's control half of Fig. 2 as one ``Diagram``, named ``name`` (Eqs. 4, 13, 14, 18).

    .. pydrake_system::

        name: mosaic
        input_ports:
        - state
        - log_prior (optional)
        output_ports:
        - torque
        - responsibility
        - prediction_errors
        - log_prior_used (optional)

    Inside: ``state_hold`` (x_{k−1}), ``module_inputs``, ``module_1`` … ``module_n``,
    ``module_predictions`` and ``responsibility_mixer`` (see the module docstring). Its torque is a held
    discrete state, so ``torque`` does not feed through from ``state``: close any loop with it.

    Args:
        modules: the modules from :func:`~mosaic_drake.core.modules.build_modules`.
        dt: the tick [s]; λ and u update every dt and u is held in between.
        sigma: the softmax width σ (Eq. 4). epsilon: the brief-average time constant ε [s] (Eq. 7).
            Both, and ``torque_limit``, are defaults of the mixer's numeric parameter: a context can
            change them per run (:meth:`MosaicController.SetParameters`).
        use_prior: export the ``log_prior`` input, log λ̂ (Eq. 4 in the log domain), and the
            ``log_prior_used`` output, the log λ̂ the last tick used (held, as λ is).
        torque_limit: optional |u| limit [N·m] (the paper has none).
        name: the diagram's name; two controllers in one builder need two names.
        convertible: build the modules with a scalar-convertible wrap (see
            :func:`~mosaic_drake.systems.module.MakeMosaicModule`), so the whole controller converts to
            AutoDiffXd and Expression and can be cloned; the default uses Drake's faster
            ``WrapToSystem``, which converts to nothing. Both compute the same bits in ``float``.
        error_scale: what the prediction errors measure, one of
            :data:`~mosaic_drake.core.tick.ERROR_SCALES` (the paper's: ``"derivative"``).

    Returns:
        The handles; ``.system`` is the diagram. Call ``SetInitialState(root_context, x0)`` before
        simulating (the swing-up starts it at x0 − dt·f(x0, 0)).
    """
    modules = check_modules(modules)
    name = check_name(name)
    nx, nu = modules[0].num_states, modules[0].num_inputs
    dt = check_positive("dt", dt)
    builder = DiagramBuilder()
    mixer = builder.AddNamedSystem(
        "responsibility_mixer",
        ResponsibilityMixer(len(modules), nx, nu, dt=dt, sigma=sigma, epsilon=epsilon, use_prior=use_prior,
                            torque_limit=torque_limit, error_scale=error_scale))
    hold = builder.AddNamedSystem("state_hold", ZeroOrderHold(dt, nx))
    parts, stack = _add_modules(builder, modules, dt, "control", mixer, [nx, nx, nu], convertible)
    builder.ExportInput(hold.get_input_port(), "state")
    builder.ConnectInput("state", stack.get_input_port(0))
    builder.Connect(hold.get_output_port(), stack.get_input_port(1))
    builder.Connect(mixer.GetOutputPort("torque"), stack.get_input_port(2))
    if use_prior:
        builder.ExportInput(mixer.GetInputPort("log_prior"), "log_prior")
    for port in ("torque", "responsibility", "prediction_errors") + (("log_prior_used",) if use_prior else ()):
        builder.ExportOutput(mixer.GetOutputPort(port), port)
    diagram = builder.Build()
    diagram.set_name(name)
    return MosaicController(system=diagram, mixer=mixer, module_systems=parts, state_hold=hold, modules=modules)


def MakeMosaicObserver(
    modules: Sequence[Module],
    *,
    dt: float = 0.01,
    sigma: float = 2.0,
    epsilon: float = 0.02,
    name: str = "mosaic_observer",
    convertible: bool = False,
    error_scale: str = "derivative",
) -> MosaicObserver:
    """MOSAIC's recognition half of Fig. 2 as one ``Diagram``: λ_obs from an observed state (Eqs. 5–8).

    .. pydrake_system::

        name: mosaic_observer
        input_ports:
        - observed_state
        output_ports:
        - responsibility
        - log_responsibility
        - prediction_errors

    Each module's controller proposes its own torque u_i = μ_i(x_obs) over the tick just ended (Eq. 5),
    its forward model predicts with it (Eq. 6), and the mixer (σ_obs, ε) turns the briefly averaged
    errors (Eq. 7) into λ_obs (Eq. 8). Inside: ``observed_state_hold``, ``module_inputs``,
    ``module_1`` … ``module_n``, ``module_predictions`` and ``observation_mixer``. ``error_scale``: as
    :func:`MakeMosaicController`'s.
    """
    modules = check_modules(modules)
    name = check_name(name)
    n, nx, nu = len(modules), modules[0].num_states, modules[0].num_inputs
    dt = check_positive("dt", dt)
    builder = DiagramBuilder()
    mixer = builder.AddNamedSystem(
        "observation_mixer", ResponsibilityMixer(n, nx, nu, dt=dt, sigma=sigma, epsilon=epsilon,
                                                 error_scale=error_scale))
    hold = builder.AddNamedSystem("observed_state_hold", ZeroOrderHold(dt, nx))
    parts, stack = _add_modules(builder, modules, dt, "observe", mixer, [nx, nx], convertible)
    builder.ExportInput(hold.get_input_port(), "observed_state")
    builder.ConnectInput("observed_state", stack.get_input_port(0))
    builder.Connect(hold.get_output_port(), stack.get_input_port(1))
    for port in ("responsibility", "log_responsibility", "prediction_errors"):
        builder.ExportOutput(mixer.GetOutputPort(port), port)
    diagram = builder.Build()
    diagram.set_name(name)
    return MosaicObserver(system=diagram, mixer=mixer, module_systems=parts, state_hold=hold, modules=modules)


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
    name: str = "mosaic",
    convertible: bool = False,
    error_scale: str = "derivative",
) -> MosaicController:
    """Adds one :func:`MakeMosaicController` diagram named ``name`` between ``plant_state`` and
    ``plant_torque``; returns its handles (``.system`` is the added diagram).

    Args:
        builder: the user's builder, which already holds the plant.
        plant_state: the plant's full-state output port x (nx).
        plant_torque: the plant's (or a noise adder's) torque input port u (nu).
        The others: as :func:`MakeMosaicController`'s. Connect ``log_prior`` yourself
        (``get_log_prior_input_port()``) when ``use_prior``.
    """
    modules = check_modules(modules)
    check_wiring(builder, outputs={"plant_state": plant_state}, inputs={"plant_torque": plant_torque},
                 names=(check_name(name),))
    nx, nu = modules[0].num_states, modules[0].num_inputs
    if plant_state.size() != nx or plant_torque.size() != nu:
        raise InvalidParameterError(
            "plant_state",
            f"plant_state and plant_torque must have sizes ({nx}, {nu}) to match the modules, "
            f"got ({plant_state.size()}, {plant_torque.size()}).",
        )
    controller = MakeMosaicController(modules, dt=dt, sigma=sigma, epsilon=epsilon, use_prior=use_prior,
                                      torque_limit=torque_limit, name=name, convertible=convertible,
                                      error_scale=error_scale)
    builder.AddSystem(controller.system)
    builder.Connect(plant_state, controller.get_state_input_port())
    builder.Connect(controller.get_torque_output_port(), plant_torque)
    return controller


def AddMosaicObserver(
    builder: DiagramBuilder,
    *,
    observed_state: OutputPort,
    modules: Sequence[Module],
    dt: float = 0.01,
    sigma: float = 2.0,
    epsilon: float = 0.02,
    name: str = "mosaic_observer",
    convertible: bool = False,
    error_scale: str = "derivative",
) -> MosaicObserver:
    """Adds one :func:`MakeMosaicObserver` diagram named ``name`` fed by ``observed_state``; log its
    ``get_responsibility_output_port()`` for λ_obs."""
    modules = check_modules(modules)
    check_wiring(builder, outputs={"observed_state": observed_state}, names=(check_name(name),))
    nx = modules[0].num_states
    if observed_state.size() != nx:
        raise InvalidParameterError(
            "observed_state", f"observed_state must have size {nx}, got {observed_state.size()}."
        )
    observer = MakeMosaicObserver(modules, dt=dt, sigma=sigma, epsilon=epsilon, name=name,
                                  convertible=convertible, error_scale=error_scale)
    builder.AddSystem(observer.system)
    builder.Connect(observed_state, observer.get_observed_state_input_port())
    return observer
