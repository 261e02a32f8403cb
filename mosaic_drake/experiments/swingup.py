"""The swing-up experiment (Sec. 3.2, Fig. 5): MOSAIC's modules swing the plant up from rest.

:func:`MakeSwingUpDiagram` builds the experiment's diagram from the ``Add…`` parts: plant ← torque noise
← ``module_1`` … ``module_n`` and the responsibility mixer ← plant state, with a logger, and optionally a
prior (imitation), an online learner and a Meshcat view. :class:`SwingUpRunner` owns the ``Simulator``
on that diagram: :meth:`SwingUpRunner.run` resets the context, simulates one trial and reads the log.
``simulate_swingup(config=SwingUpConfig())`` runs one trial; for many, build a runner once.
"""

import copy
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorStatus
from pydrake.systems.framework import Diagram, DiagramBuilder, TriggerType
from pydrake.systems.primitives import (
    LogVectorOutput,
    Multiplexer,
    TrajectorySource,
    VectorLogSink,
    ZeroOrderHold,
)
from pydrake.trajectories import Trajectory

from ..core.errors import (
    InvalidParameterError,
    SimulationFailedError,
    check_finite_array,
    check_positive,
    check_seed,
    check_ticks,
)
from ..core.modules import Module, with_wrap
from ..core.responsibility import log_responsibility
from ..core.symbolic import SymbolicBelief
from ..core.symbols import symbol_sequence
from ..plants import PlantSpec
from ..systems.controller import AddMosaicController, MosaicController
from ..systems.learner import ModuleLearner
from ..systems.noise import AddTorqueNoise, TorqueNoise
from ..systems.symbolic_prior import SymbolicPrior
from ..systems.wiring import check_modules_fit
from ..viz.meshcat import AddMosaicVisualizer, AddTeacherGhost
from ..viz.recording import HtmlRecording
from .config import EXPLICIT_INTEGRATORS, SwingUpConfig, is_fixed_step
from .guard import install_divergence_guard, step_budget

@dataclass
class SwingUpResult:
    """What one swing-up produced, one row per tick k (t_k = k·dt).

    Attributes:
        config: the configuration it ran.
        t: tick times [s], shape (N,).
        x: state x_k at each tick, shape (N, nx).
        lam: responsibility λ_k computed from x_k, shape (N, n).
        u: commanded torque u_k held over [t_k, t_k + dt) [N·m], shape (N,); the noise is not in it.
        errors: the (averaged) prediction errors E_k behind λ_k, shape (N, n).
        final_state: x at the end of the run, shape (nx,).
        symbols: the symbol sequence, e.g. ``"1-2-1-3-4"``.
        success: the state entered the swing-up region.
        time_to_goal: the *first entry*: the first tick inside the region [s], or None (see
            :func:`goal_times`). The run may leave the region again after it.
        settle_time: the *settle time*: the first tick from which the state stays inside the region at
            every tick to the end of the run [s]; None when the run ends outside it (or ended early).
            ``time_to_goal <= settle_time`` whenever both are set.
        stays: it was inside at every tick of the last ``config.success.stay`` seconds.
        peak_torque: max |u_k| [N·m] (the plant's input unit: N for the cart-pole).
        u_applied: the torque that acted over [t_k, t_k + dt): u_k plus its noise [N·m], shape (N,).
        log_lam: log λ_k, the log-softmax of log λ̂_k − E_k/2σ² (finite where λ_k underflows to 0).
        stopped: None when the run went its whole duration; else why the ``Simulator`` ended it early
            (e.g. a monitor's termination, with its message). Every array then holds the ticks that
            ran, one length for all, and ``stays`` is False (the last seconds never came).
    """

    config: SwingUpConfig
    t: np.ndarray
    x: np.ndarray
    lam: np.ndarray
    u: np.ndarray
    errors: np.ndarray
    final_state: np.ndarray
    symbols: str
    success: bool
    time_to_goal: Optional[float]
    stays: bool
    peak_torque: float
    u_applied: Optional[np.ndarray] = None
    log_lam: Optional[np.ndarray] = None
    stopped: Optional[str] = None
    settle_time: Optional[float] = None
    warnings: tuple = ()

    def summary(self) -> dict:
        """The JSON-ready summary the CLI prints: ``time_to_goal`` is the first entry into the goal
        region, ``settle_time`` the time from which the run stays there to its end (None: it does not).
        ``warnings`` (only when there are any) says what about the run is physically implausible for its
        plant (:meth:`~mosaic_drake.plants.base.PlantSpec.implausible`)."""
        summary = {
            "success": bool(self.success),
            "stays": bool(self.stays),
            "time_to_goal": self.time_to_goal,
            "settle_time": self.settle_time,
            "symbols": self.symbols,
            "peak_torque": float(self.peak_torque),
            "final_state": [float(v) for v in self.final_state],
            "config": self.config.to_dict(),
        }
        if self.stopped is not None:  # only a run that ended early says so: the usual keys stay as they were
            summary["stopped"] = self.stopped
        if self.warnings:  # only an implausible run carries them
            summary["warnings"] = list(self.warnings)
        return summary


def goal_times(inside, dt: float) -> tuple[Optional[float], Optional[float]]:
    """(first entry, settle time) [s] of a run whose tick k (t_k = k·dt) is inside the goal region
    where ``inside[k]`` is True.

    The first entry is t_k of the first k inside; the settle time is t_k of the first k from which
    every tick to the end of the run is inside (the run enters the region for good). Either is None
    when there is no such tick: never inside, or outside at the last tick.
    """
    inside = np.asarray(inside, dtype=bool)
    if inside.ndim != 1:
        raise InvalidParameterError("inside", f"inside must be one flag per tick, got shape {inside.shape}.")
    dt = check_positive("dt", dt)
    if not inside.any():
        return None, None
    first = round(float(np.argmax(inside)) * dt, 9)
    if not inside[-1]:
        return first, None
    outside = np.flatnonzero(~inside)
    settle = 0 if outside.size == 0 else int(outside[-1]) + 1
    return first, round(settle * dt, 9)


@dataclass(frozen=True)
class SwingUpDiagram:
    """The swing-up diagram and the handles :func:`MakeSwingUpDiagram` returns.

    Attributes:
        diagram: the built ``Diagram`` (named ``mosaic_swingup``).
        config, spec, modules: what it was built from.
        plant: the plant system. controller: the modules, mixer and state hold.
        noise: the torque noise (None without noise). prior_source: the prior's ``TrajectorySource``.
        logger: one ``VectorLogSink`` on [x; λ; u; E; u_applied] (and, with a prior, the log λ̂ the mixer used); ``slices`` says which columns are which.
        learner: the online :class:`~mosaic_drake.systems.learner.ModuleLearner`, or None.
        visualizer, ghost: the ``meshcat`` view and the teacher's ghost there, or None.
        recorder, recorder_ghost: the same drawn into ``recording``, or None.
    """

    diagram: Diagram
    config: SwingUpConfig
    spec: PlantSpec
    modules: tuple[Module, ...]
    plant: object
    controller: MosaicController
    noise: Optional[TorqueNoise]
    prior_source: Optional[TrajectorySource]
    logger: VectorLogSink
    slices: dict
    learner: Optional[ModuleLearner]
    learner_hold: Optional[ZeroOrderHold] = None
    visualizer: object = None
    ghost: object = None
    recorder: object = None
    recorder_ghost: object = None

    @property
    def ghosts(self) -> tuple:
        return tuple(g for g in (self.ghost, self.recorder_ghost) if g is not None)


def _check_prior(prior, n: int) -> None:
    if isinstance(prior, SymbolicBelief):
        if prior.num_modules != n:
            raise InvalidParameterError("prior", f"prior must be over {n} modules, got {prior.num_modules}.")
        return
    if not isinstance(prior, Trajectory):
        raise InvalidParameterError(
            "prior", f"prior must be a Drake Trajectory (time-indexed) or a SymbolicBelief, got "
            f"{type(prior).__name__}.")
    if prior.rows() != n or prior.cols() != 1:
        raise InvalidParameterError(
            "prior", f"prior must be a trajectory of {n} values, got {prior.rows()}x{prior.cols()}.")


def MakeSwingUpDiagram(
    config: SwingUpConfig,
    modules: Optional[list[Module]] = None,
    *,
    prior: Optional[Trajectory] = None,
    learner=None,
    meshcat=None,
    ghost=None,
    recording=None,
    convertible: bool = False,
) -> SwingUpDiagram:
    """Builds the swing-up diagram of ``config`` (modules: the plant's at ``config.R`` by default).

    Args:
        prior: a trajectory of log λ̂(t) (e.g. :meth:`~mosaic_drake.experiments.observe.Observation.prior_trajectory`)
            fed to the mixer's ``log_prior`` port by a ``TrajectorySource`` (imitation, Eq. 4 in the log
            domain); Drake's ``PiecewisePolynomial`` holds its last value after its end. Or a
            :class:`~mosaic_drake.core.symbolic.SymbolicBelief` (imitation by symbols): a
            :class:`~mosaic_drake.systems.symbolic_prior.SymbolicPrior` then feeds the port.
        learner: a :class:`~mosaic_drake.core.learning.ResponsibilityWeightedRLS` that learns the forward
            models online while the controller runs.
        meshcat: a pydrake ``Meshcat`` to draw the plant and its λ bars in, live (the plant must be
            drawable).
        recording: an :class:`~mosaic_drake.viz.recording.HtmlRecording` to draw the run into as well, for
            a standalone page without a server (:func:`~mosaic_drake.viz.meshcat.write_recording`).
        ghost: with a view, a :class:`~mosaic_drake.storage.teacher.Teacher` replayed beside the learner.
        convertible: build the controller from scalar-convertible parts (see
            :func:`~mosaic_drake.systems.controller.MakeMosaicController`; the same bits, slower), so the
            diagram can be cloned (``diagram.Clone()``) when it holds no Python system that cannot: a
            symbolic prior, a learner or a view.
    """
    if not isinstance(config, SwingUpConfig):
        raise InvalidParameterError("config", f"config must be a SwingUpConfig, got {type(config).__name__}.")
    config = copy.deepcopy(config)  # configs are mutable: the diagram keeps the one it was built from
    spec = config.plant_spec()  # checks the config first (a YAML-loaded or changed one, too)
    modules = check_modules_fit(with_wrap(spec.modules(config.R) if modules is None else modules, config.wrap), spec)
    if config.noise and config.noise_input != "torque":
        raise InvalidParameterError(
            "noise_input", f"a single run's diagram adds torque noise only (its plant is Drake's own, whose "
            f"state only its integrator moves); noise_input {config.noise_input!r} runs on the batched engine "
            f"(experiments.batch.run_batch).")
    if prior is not None:
        _check_prior(prior, len(modules))
    for name, target in (("meshcat", meshcat), ("recording", recording)):
        if target is not None and not spec.drawn:
            raise InvalidParameterError(name, f"The Meshcat view cannot draw the {spec.name}.")
    if meshcat is not None and not isinstance(meshcat, Meshcat):
        raise InvalidParameterError(
            "meshcat", f"meshcat must be a pydrake Meshcat (a live view), got {type(meshcat).__name__}"
            + (": pass an HtmlRecording as recording=." if isinstance(meshcat, HtmlRecording) else "."))
    if recording is not None and not isinstance(recording, HtmlRecording):
        raise InvalidParameterError(
            "recording", f"recording must be an HtmlRecording, got {type(recording).__name__}.")
    builder = DiagramBuilder()
    plant = spec.add(builder)
    state = plant.get_output_port(0)
    torque_input = plant.get_input_port(0)
    noise = None
    if config.noise:
        noise = AddTorqueNoise(builder, torque_input=torque_input, dt=config.dt, std=config.noise_std,
                               source=config.noise_source,
                               ticks=check_ticks("duration", config.duration, config.dt))
        torque_input = noise.command_input
    controller = AddMosaicController(
        builder, plant_state=state, plant_torque=torque_input, modules=modules, dt=config.dt,
        sigma=config.sigma, epsilon=config.epsilon, use_prior=prior is not None,
        torque_limit=config.torque_limit, convertible=convertible, error_scale=config.error_scale,
    )
    responsibility = controller.get_responsibility_output_port()
    errors = controller.get_prediction_errors_output_port()
    torque = controller.get_torque_output_port()
    prior_source = None
    if isinstance(prior, SymbolicBelief):  # the prior follows the recognized sequence
        prior_source = builder.AddNamedSystem("symbolic_prior", SymbolicPrior(
            prior.symbols, prior.durations, prior.num_modules, dt=config.dt, sigma=config.sigma))
        builder.Connect(errors, prior_source.GetInputPort("prediction_errors"))
        builder.Connect(prior_source.GetOutputPort("log_prior"), controller.get_log_prior_input_port())
    elif prior is not None:  # the prior at the same t as the teacher (the paper's)
        prior_source = builder.AddNamedSystem("prior_responsibility", TrajectorySource(prior))
        builder.Connect(prior_source.get_output_port(), controller.get_log_prior_input_port())
    # One logger on [x; λ; u; E; u_applied; log λ̂ used]: each VectorLogSink costs a publish event per tick.
    n, nx, nu = len(modules), spec.num_states, modules[0].num_inputs
    sizes = {"x": nx, "lam": n, "u": nu, "errors": n, "u_applied": nu}
    logged = [state, responsibility, torque, errors]
    if prior is not None:  # the prior the mixer used, as it used it
        sizes["log_prior"] = n
    ends = np.cumsum(list(sizes.values()))
    slices = {k: slice(e - s, e) for (k, s), e in zip(sizes.items(), ends)}
    applied = noise.adder.get_output_port() if noise else torque
    stack = builder.AddNamedSystem("stack_logged_signals", Multiplexer(list(sizes.values())))
    logged.append(applied)
    if prior is not None:
        logged.append(controller.system.GetOutputPort("log_prior_used"))
    for i, port in enumerate(logged):
        builder.Connect(port, stack.get_input_port(i))
    learner_system = learner_hold = None
    if learner is not None:
        learner_system = builder.AddNamedSystem("module_learner", ModuleLearner(learner, dt=config.dt))
        builder.Connect(state, learner_system.GetInputPort("state"))
        # x_{k−1}, held like the controller's own (which lives inside the controller's diagram).
        learner_hold = builder.AddNamedSystem("learner_state_hold", ZeroOrderHold(config.dt, nx))
        builder.Connect(state, learner_hold.get_input_port())
        builder.Connect(learner_hold.get_output_port(), learner_system.GetInputPort("previous_state"))
        # The torque that acted over the tick just ended, sampled mid-tick: at a tick, Drake's
        # RandomSource (an unrestricted update) redraws before discrete updates run, so the adder
        # would already show the next tick's noise. (This adds a step per tick when learning.)
        torque_hold = builder.AddNamedSystem(
            "applied_torque_hold", ZeroOrderHold(config.dt, nu, offset_sec=config.dt / 2))
        builder.Connect(applied, torque_hold.get_input_port())
        builder.Connect(torque_hold.get_output_port(), learner_system.GetInputPort("applied_torque"))
        builder.Connect(responsibility, learner_system.GetInputPort("responsibility"))
    # Logged on its period only: a forced publish (SimulatorConfig's publish_every_time_step) must not
    # add samples, or the realignment below would pair x_k with another tick's λ.
    logger = LogVectorOutput(stack.get_output_port(), builder, {TriggerType.kPeriodic}, config.dt)
    logger.set_name("log")
    period = 4 * config.dt  # the views' publish period: a power-of-two multiple of the tick (no extra steps)
    replay = None
    if ghost is not None and (meshcat is not None or recording is not None):
        replay = builder.AddNamedSystem("teacher_replay", TrajectorySource(ghost.state_trajectory()))

    def draw(target):
        """(the plant and λ bars, the teacher's ghost) drawn into ``target``; Nones without one."""
        if target is None:
            return None, None
        view = AddMosaicVisualizer(builder, plant=spec, plant_state=state, meshcat=target,
                                   responsibility=responsibility, publish_period=period)
        if replay is None:
            return view, None
        return view, AddTeacherGhost(builder, plant=spec, teacher_state=replay.get_output_port(),
                                     meshcat=target, publish_period=period)

    visualizer, view_ghost = draw(meshcat)
    recorder, recorder_ghost = draw(recording)
    # The ports a user would log, exported: x, the commanded torque, λ and E.
    builder.ExportOutput(state, "state")
    builder.ExportOutput(torque, "torque")
    builder.ExportOutput(responsibility, "responsibility")
    builder.ExportOutput(errors, "prediction_errors")
    diagram = builder.Build()
    diagram.set_name("mosaic_swingup")
    return SwingUpDiagram(
        diagram=diagram, config=config, spec=spec, modules=modules, plant=plant, controller=controller,
        noise=noise, prior_source=prior_source, logger=logger, slices=slices, learner=learner_system,
        learner_hold=learner_hold,
        visualizer=visualizer, ghost=view_ghost, recorder=recorder, recorder_ghost=recorder_ghost)


class SwingUpRunner:
    """The ``Simulator`` on a :func:`MakeSwingUpDiagram` diagram; :meth:`run` simulates one trial.

    The arguments are :func:`MakeSwingUpDiagram`'s. The diagram is built once; each run resets the
    context, so many trials reuse it.
    """

    def __init__(self, config: SwingUpConfig, modules: Optional[list[Module]] = None, *, prior=None,
                 meshcat=None, ghost=None, learner=None, recording=None):
        self.parts = MakeSwingUpDiagram(config, modules, prior=prior, learner=learner, meshcat=meshcat,
                                        ghost=ghost, recording=recording)
        self.config = self.parts.config
        self.spec = self.parts.spec
        self.modules = list(self.parts.modules)
        self.diagram = self.parts.diagram
        self.plant = self.parts.plant
        # Whole ticks only: AdvanceTo(duration) can stop a rounding error short of the last tick.
        self._ticks = int(round(config.duration / config.dt))
        self._prior = prior
        self.simulator = Simulator(self.diagram)
        ApplySimulatorConfig(config.simulator, self.simulator)  # fixed step or error-controlled, as it says
        # Any integrator may run, so no run may loop for ever: under error control or an implicit scheme
        # a non-finite or runaway state, or more steps than the run could need, ends it with a
        # SimulationFailedError. A fixed-step explicit run takes one known step per tick and the mixer
        # stops it on a non-finite value, so it keeps its speed without a monitor.
        simulator = config.simulator
        if not (is_fixed_step(simulator) and simulator.integration_scheme in EXPLICIT_INTEGRATORS):
            install_divergence_guard(self.simulator, max_steps=step_budget(config.duration, config.dt))

    def run(
        self, *, initial_state=None, seed: Optional[int] = None, record: bool = False,
        realtime_rate: Optional[float] = None,
    ) -> SwingUpResult:
        """Simulates one trial from ``initial_state`` (default: the config's) with noise ``seed``.

        With a Meshcat: ``record`` stores the run as Meshcat's own recording too (published at the end;
        an ``HtmlRecording`` records always); ``realtime_rate`` = 1 paces the run for a live browser
        (0: as fast as possible).
        """
        config = self.config
        x0 = config.initial() if initial_state is None else check_finite_array(
            "initial_state", initial_state, (self.spec.num_states,))
        seed = config.seed if seed is None else check_seed("seed", seed)
        if realtime_rate is None:  # the config's simulator says (0: as fast as possible)
            realtime_rate = config.simulator.target_realtime_rate
        realtime_rate = check_positive("realtime_rate", realtime_rate, allow_zero=True)
        context = self.simulator.get_mutable_context()
        self.diagram.SetDefaultContext(context)
        context.SetTime(0.0)
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        self.spec.configure(self.plant, plant_context)
        plant_context.SetContinuousState(x0)
        # x_{−1} = x0 − dt·f(x0, 0): the first measured derivative (x0 − x_{−1})/dt is then f(x0, u_{−1} = 0),
        # the one the loop break asks for at tick 0, from rest or mid-motion.
        previous = x0 - config.dt * self.spec.rest_derivative(x0)
        self.parts.controller.SetInitialState(context, previous)
        if self.parts.learner_hold is not None:
            self.parts.learner_hold.GetMyMutableContextFromRoot(context).SetDiscreteState(previous)
        if self.parts.noise is not None:
            self.parts.noise.seed(context, seed)
        self.parts.logger.FindMutableLog(context).Clear()
        self.simulator.set_target_realtime_rate(realtime_rate)
        if record and self.parts.visualizer is not None:
            self.parts.visualizer.StartRecording()
        self.simulator.Initialize()
        for ghost in self.parts.ghosts:
            ghost.Restyle()
        try:
            status = self.simulator.AdvanceTo(self._ticks * config.dt)
        except RuntimeError as exc:
            raise SimulationFailedError(
                f"The swing-up (seed {seed}) stopped at t = {context.get_time():.2f} s: {exc}"
            ) from exc
        stopped = None
        if status.reason() != SimulatorStatus.ReturnReason.kReachedBoundaryTime:
            stopped = f"{status.reason().name} at t = {status.return_time():.6g} s" + (
                f": {status.message()}" if status.message() else "")
        if record and self.parts.visualizer is not None:
            self.parts.visualizer.PublishRecording()
        return self._result(context, x0, seed, stopped)

    def learned_models(self):
        """The forward models the learner holds after the last run (needs ``learner``)."""
        return self.learned_estimator().models()

    def learned_estimator(self):
        """The learner's estimator, loaded with its state after the last run (needs ``learner``)."""
        if self.parts.learner is None:
            raise InvalidParameterError("learner", "This runner was built without a learner.")
        return self.parts.learner.estimator(self.parts.learner.GetMyContextFromRoot(self.simulator.get_context()))

    def _result(self, context, x0, seed, stopped=None) -> SwingUpResult:
        config = self.config
        # Copy: the log array is a view of a buffer the next run clears and reuses.
        log = np.array(self.parts.logger.FindLog(context).data().T)
        data = {k: log[:, s] for k, s in self.parts.slices.items()}
        # A log sample at t_k holds x_k but the mixer's outputs from the tick before (Drake publishes
        # before the tick's update), so λ_k, u_k and E_k are the samples at t_{k+1}. A run that ended
        # early has fewer samples: keep the ticks whose x_k and λ_k both came.
        ticks = self._ticks if stopped is None else max(0, min(self._ticks, len(log) - 1))
        x_all = data["x"][:ticks + 1]
        x = x_all[:ticks]
        if not np.all(np.isfinite(x_all)):
            raise SimulationFailedError(f"The swing-up (seed {seed}) produced a non-finite state.")
        t = np.arange(ticks) * config.dt
        inside = config.success.inside(x_all, self.spec)
        success = bool(inside.any())
        time_to_goal, settle_time = goal_times(inside, config.dt)
        if stopped is not None:  # a run that ended early never showed that it stays
            settle_time = None
        stay_ticks = max(1, int(round(config.success.stay / config.dt)))
        # A stay longer than the run is never shown (as the batched engine judges it): a window of the
        # last stay_ticks ticks needs that many ticks.
        stays = stopped is None and stay_ticks <= len(inside) and bool(inside[-stay_ticks:].all())
        lam = data["lam"][1:ticks + 1]
        u = data["u"][1:ticks + 1, 0]
        u_applied = data["u_applied"][1:ticks + 1, 0]
        config = replace(config, initial_state=[float(v) for v in x0], seed=int(seed))
        errors = data["errors"][1:ticks + 1]
        # The prior each tick used, as the mixer logged it (the symbolic one: before that tick's E).
        log_prior = data["log_prior"][1:ticks + 1] if "log_prior" in data else None
        peak = float(np.max(np.abs(u))) if u.size else 0.0
        return SwingUpResult(
            config=config,
            t=t,
            x=x,
            lam=lam,
            u=u,
            errors=errors,
            log_lam=log_responsibility(errors, config.sigma, log_prior),
            u_applied=u_applied,
            final_state=np.array(self.plant.GetMyContextFromRoot(context).get_continuous_state_vector()
                                 .CopyToVector()),
            symbols=symbol_sequence(lam, config.dt, config.min_symbol_duration),
            success=success,
            time_to_goal=time_to_goal,
            settle_time=settle_time,
            stays=stays,
            peak_torque=peak,
            stopped=stopped,
            warnings=self.spec.implausible(peak, x_all),
        )


def simulate_swingup(*, config: Optional[SwingUpConfig] = None, modules=None) -> SwingUpResult:
    """Runs one swing-up trial (Sec. 3.2) and returns its result."""
    config = SwingUpConfig() if config is None else config
    return SwingUpRunner(config, modules).run()
