"""The swing-up experiment (Sec. 3.2, Fig. 5): MOSAIC's four modules swing the acrobot up from rest.

``simulate_swingup(config=SwingUpConfig())`` runs one trial on Drake's ``Simulator``; for many trials
build a :class:`SwingUpRunner` once and call :meth:`SwingUpRunner.run` per trial (the diagram is reused,
only the context is reset).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Optional

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, Multiplexer, TrajectorySource, ZeroOrderHold
from pydrake.trajectories import Trajectory

from .controller import AddMosaicController
from .errors import (
    InvalidParameterError,
    SimulationFailedError,
    check_finite_array,
    check_positive,
    check_seed,
)
from .modules import Module, wrap_angles
from .noise import AddTorqueNoise
from .plants import PlantSpec, plant_spec
from .symbols import symbol_sequence

#: Drake's fixed-step explicit Runge–Kutta schemes (error control off, one step per tick).
INTEGRATORS = ("runge_kutta2", "runge_kutta3", "runge_kutta5")


@dataclass
class SuccessRegion:
    """The swing-up region around the goal (the paper does not define it; DESIGN.md does).

    For the acrobot: inside when |wrap(θ1 − π)| and |wrap(θ2)| are below ``angle`` [rad] and |θ̇1|,
    |θ̇2| below ``velocity`` [rad/s]; for another plant, every position's wrapped distance to the goal
    below ``angle`` and every velocity below ``velocity``. A run *stays* when it is inside at every tick
    of its last ``stay`` seconds.
    """

    angle: float = 0.3
    velocity: float = 1.5
    stay: float = 3.0

    def validate(self) -> None:
        check_positive("success.angle", self.angle)
        check_positive("success.velocity", self.velocity)
        check_positive("success.stay", self.stay)

    def inside(self, x: np.ndarray, plant: Optional[PlantSpec] = None) -> np.ndarray:
        """Per row of x (…, nx): is the state inside the region around ``plant``'s goal (default acrobot)?"""
        plant = plant_spec("acrobot") if plant is None else plant
        nq = plant.num_positions
        dx = wrap_angles(np.asarray(x) - plant.goal, plant.angle_indices)
        return np.all(np.abs(dx[..., :nq]) < self.angle, axis=-1) & np.all(
            np.abs(dx[..., nq:]) < self.velocity, axis=-1
        )


@dataclass
class SwingUpConfig:
    """One swing-up trial. The defaults are the paper's Fig. 5 run (R = 0.002, θ1 = π/6, noise on).

    Attributes:
        plant: ``"acrobot"`` (the paper's) or ``"pendulum"`` (see :mod:`mosaic_drake.plants`).
        R: torque cost of Eq. 19 [1/(N·m)²], > 0; None: the plant's default (0.002 for the acrobot, the
            paper's; 0.01 for the pendulum), filled in on construction.
        sigma: responsibility width σ (Eq. 4), > 0.
        epsilon: brief-average time constant ε [s] (Eq. 7); 0 = off.
        dt: controller tick [s]; λ and u update every tick and u is held in between.
        duration: simulated time [s].
        initial_state: x0, e.g. (θ1, θ2, θ̇1, θ̇2) [rad, rad, rad/s, rad/s] for the acrobot; None: the
            plant's default (θ1 = π/6 at rest).
        noise: add torque noise N(0, dt) per tick (Appendix 1).
        noise_std: its standard deviation [N·m] when not the paper's √dt (e.g. more excitation for
            learning); None: √dt.
        seed: the noise seed (same seed, same run).
        torque_limit: optional |u| limit [N·m]; the paper has none.
        integrator: one of :data:`INTEGRATORS`, fixed step dt (the paper's RK4 is not in Drake).
        success: the swing-up region.
        min_symbol_duration: the shortest run kept in the symbol sequence [s].
    """

    R: Optional[float] = None
    sigma: float = 1.0
    epsilon: float = 0.0
    dt: float = 0.01
    duration: float = 30.0
    initial_state: Optional[list[float]] = None
    noise: bool = True
    noise_std: Optional[float] = None
    seed: int = 0
    torque_limit: Optional[float] = None
    integrator: str = "runge_kutta3"
    success: SuccessRegion = field(default_factory=SuccessRegion)
    min_symbol_duration: float = 0.1
    plant: str = "acrobot"

    def __post_init__(self):
        if self.R is None and isinstance(self.plant, str):
            self.R = plant_spec(self.plant).default_R

    def plant_spec(self) -> PlantSpec:
        return plant_spec(self.plant)

    def initial(self) -> np.ndarray:
        """x0: ``initial_state``, or the plant's default."""
        spec = self.plant_spec()
        x0 = spec.default_initial_state if self.initial_state is None else self.initial_state
        return check_finite_array("initial_state", x0, (spec.num_states,))

    def validate(self) -> None:
        """Raises :class:`InvalidParameterError` naming the first bad field."""
        spec = self.plant_spec()
        if self.R is None:
            self.R = spec.default_R
        check_positive("R", self.R)
        check_positive("sigma", self.sigma)
        check_positive("epsilon", self.epsilon, allow_zero=True)
        check_positive("dt", self.dt)
        check_positive("duration", self.duration)
        if self.duration < self.dt:
            raise InvalidParameterError(
                "duration", f"duration must be at least one tick (dt = {self.dt}), got {self.duration}."
            )
        self.initial()
        check_seed("seed", self.seed)
        if self.torque_limit is not None:
            check_positive("torque_limit", self.torque_limit)
        if self.noise_std is not None:
            check_positive("noise_std", self.noise_std)
        if self.integrator not in INTEGRATORS:
            raise InvalidParameterError(
                "integrator", f"integrator must be one of {', '.join(INTEGRATORS)}, got {self.integrator!r}."
            )
        if not isinstance(self.success, SuccessRegion):
            raise InvalidParameterError(
                "success", f"success must be a SuccessRegion, got {type(self.success).__name__}.")
        self.success.validate()
        check_positive("min_symbol_duration", self.min_symbol_duration, allow_zero=True)

    def to_dict(self) -> dict:
        return asdict(self)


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
        time_to_goal: when it first did [s], or None.
        stays: it was inside at every tick of the last ``config.success.stay`` seconds.
        peak_torque: max |u_k| [N·m].
        u_applied: the torque that acted over [t_k, t_k + dt): u_k plus its noise [N·m], shape (N,).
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

    def summary(self) -> dict:
        """The JSON-ready summary the CLI prints."""
        return {
            "success": bool(self.success),
            "stays": bool(self.stays),
            "time_to_goal": self.time_to_goal,
            "symbols": self.symbols,
            "peak_torque": float(self.peak_torque),
            "final_state": [float(v) for v in self.final_state],
            "config": self.config.to_dict(),
        }


class SwingUpRunner:
    """The swing-up diagram, built once; :meth:`run` simulates one trial on it.

    Diagram: ``AcrobotPlant`` ← torque-noise adder ← :func:`AddMosaicController` ← plant state, with
    one ``VectorLogSink`` on [x; λ; u; E; u_applied]. With ``prior`` (a trajectory of λ̂(t), e.g.
    :meth:`~mosaic_drake.observer.Observation.prior_trajectory`), a ``TrajectorySource`` feeds it into
    the mixer's prior port (imitation, Eq. 4); Drake's ``PiecewisePolynomial`` holds its last value
    after its end. With a ``meshcat``, the acrobot and its λ bars are drawn there
    (:func:`~mosaic_drake.visualization.AddMosaicVisualizer`), and a ``ghost`` teacher
    (:class:`~mosaic_drake.teacher.Teacher`) replays beside it; ``run(record=True)`` records the run.
    With a ``learner`` (a :class:`~mosaic_drake.learning.ResponsibilityWeightedRLS`), a
    :class:`~mosaic_drake.learning.ModuleLearner` learns the forward models while the controller runs;
    :meth:`learned_models` reads them after a run.
    """

    def __init__(
        self,
        config: SwingUpConfig,
        modules: Optional[list[Module]] = None,
        *,
        prior: Optional[Trajectory] = None,
        meshcat=None,
        ghost=None,
        learner=None,
    ):
        _check_config(config)
        config.validate()
        self.config = config
        self.spec = config.plant_spec()
        self.modules = self.spec.modules(config.R) if modules is None else list(modules)
        builder = DiagramBuilder()
        self.plant = self.spec.add(builder)
        torque_input = self.plant.get_input_port()
        self.noise = None
        if config.noise:
            self.noise = AddTorqueNoise(builder, torque_input=torque_input, dt=config.dt,
                                        std=config.noise_std)
            torque_input = self.noise.command_input
        self.controller = AddMosaicController(
            builder,
            plant_state=self.plant.get_output_port(),
            plant_torque=torque_input,
            modules=self.modules,
            dt=config.dt,
            sigma=config.sigma,
            epsilon=config.epsilon,
            use_prior=prior is not None,
            torque_limit=config.torque_limit,
        )
        self.prior_source = None
        if prior is not None:
            if not isinstance(prior, Trajectory):
                raise InvalidParameterError(
                    "prior", f"prior must be a Drake Trajectory, got {type(prior).__name__}.")
            if prior.rows() != len(self.modules) or prior.cols() != 1:
                raise InvalidParameterError(
                    "prior", f"prior must be a trajectory of {len(self.modules)} values, "
                    f"got {prior.rows()}x{prior.cols()}."
                )
            self.prior_source = builder.AddNamedSystem("prior_responsibility", TrajectorySource(prior))
            builder.Connect(
                self.prior_source.get_output_port(), self.controller.mixer.GetInputPort("prior")
            )
        # One logger on [x; λ; u; E; u_applied]: each VectorLogSink costs a publish event per tick.
        mixer = self.controller.mixer
        n, nx, nu = len(self.modules), self.spec.num_states, 1
        sizes = {"x": nx, "lam": n, "u": nu, "errors": n, "u_applied": nu}
        ends = np.cumsum(list(sizes.values()))
        self._slices = {k: slice(e - s, e) for (k, s), e in zip(sizes.items(), ends)}
        applied = self.noise.adder.get_output_port() if self.noise else mixer.GetOutputPort("torque")
        stack = builder.AddNamedSystem("stack_logged_signals", Multiplexer(list(sizes.values())))
        for i, port in enumerate((self.plant.get_output_port(), mixer.GetOutputPort("responsibility"),
                                  mixer.GetOutputPort("torque"), mixer.GetOutputPort("prediction_errors"),
                                  applied)):
            builder.Connect(port, stack.get_input_port(i))
        self.learner = None
        if learner is not None:
            from .learning import ModuleLearner

            self.learner = builder.AddNamedSystem("module_learner", ModuleLearner(learner, dt=config.dt))
            builder.Connect(self.plant.get_output_port(), self.learner.GetInputPort("state"))
            builder.Connect(self.controller.state_hold.get_output_port(),
                            self.learner.GetInputPort("previous_state"))
            # The torque that acted over the tick just ended, sampled mid-tick: at a tick, Drake's
            # RandomSource (an unrestricted update) redraws before discrete updates run, so the adder
            # would already show the next tick's noise. (This adds a step per tick when learning.)
            torque_hold = builder.AddNamedSystem(
                "applied_torque_hold", ZeroOrderHold(config.dt, nu, offset_sec=config.dt / 2))
            builder.Connect(applied, torque_hold.get_input_port())
            builder.Connect(torque_hold.get_output_port(), self.learner.GetInputPort("applied_torque"))
            builder.Connect(mixer.GetOutputPort("responsibility"), self.learner.GetInputPort("responsibility"))
        self._logger = LogVectorOutput(stack.get_output_port(), builder, config.dt)
        self._logger.set_name("log")
        self.visualizer = None
        self.ghost = None
        if meshcat is not None:
            from .visualization import AddMosaicVisualizer, AddTeacherGhost

            if self.spec.name != "acrobot":
                raise InvalidParameterError(
                    "meshcat", f"The Meshcat view draws the acrobot only, not the {self.spec.name}."
                )

            period = 4 * config.dt  # a power-of-two multiple of the tick: no extra steps (see there)
            self.visualizer = AddMosaicVisualizer(
                builder, acrobot_state=self.plant.get_output_port(), meshcat=meshcat,
                responsibility=mixer.GetOutputPort("responsibility"), publish_period=period)
            if ghost is not None:
                replay = builder.AddNamedSystem("teacher_replay", TrajectorySource(ghost.state_trajectory()))
                self.ghost = AddTeacherGhost(
                    builder, teacher_state=replay.get_output_port(), meshcat=meshcat,
                    publish_period=period)
        self.diagram = builder.Build()
        self.diagram.set_name("mosaic_swingup")
        # Whole ticks only: AdvanceTo(duration) can stop a rounding error short of the last tick.
        self._ticks = int(round(config.duration / config.dt))
        self.simulator = Simulator(self.diagram)
        ApplySimulatorConfig(
            SimulatorConfig(
                integration_scheme=config.integrator,
                max_step_size=config.dt,
                use_error_control=False,
            ),
            self.simulator,
        )
        self.simulator.get_mutable_integrator().set_fixed_step_mode(True)

    def run(
        self, *, initial_state=None, seed: Optional[int] = None, record: bool = False,
        realtime_rate: float = 0.0,
    ) -> SwingUpResult:
        """Simulates one trial from ``initial_state`` (default: the config's) with noise ``seed``.

        With a Meshcat: ``record`` stores the run as Meshcat's recording (publish it, then
        :func:`~mosaic_drake.visualization.write_recording`); ``realtime_rate`` = 1 paces the run for a
        live browser (0: as fast as possible).
        """
        config = self.config
        x0 = config.initial() if initial_state is None else check_finite_array(
            "initial_state", initial_state, (self.spec.num_states,))
        seed = config.seed if seed is None else check_seed("seed", seed)
        realtime_rate = check_positive("realtime_rate", realtime_rate, allow_zero=True)
        context = self.simulator.get_mutable_context()
        self.diagram.SetDefaultContext(context)
        context.SetTime(0.0)
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        self.spec.configure(self.plant, plant_context)
        plant_context.SetContinuousState(x0)
        self.controller.SetInitialState(context, x0 - config.dt * self._rest_derivative(x0))
        if self.noise is not None:
            self.noise.seed(context, seed)
        self._logger.FindMutableLog(context).Clear()
        self.simulator.set_target_realtime_rate(realtime_rate)
        if record and self.visualizer is not None:
            self.visualizer.StartRecording()
        self.simulator.Initialize()
        if self.ghost is not None:
            self.ghost.Restyle()
        try:
            self.simulator.AdvanceTo(self._ticks * config.dt)
        except RuntimeError as exc:
            raise SimulationFailedError(
                f"The swing-up (seed {seed}) stopped at t = {context.get_time():.2f} s: {exc}"
            ) from exc
        if record and self.visualizer is not None:
            self.visualizer.PublishRecording()
        return self._result(context, x0, seed)

    def _rest_derivative(self, x0) -> np.ndarray:
        """f(x0, u = 0): the derivative under the torque u_{−1} = 0 that "acted" before tick 0.

        The state hold starts at x_{−1} = x0 − dt·f(x0, 0), so the first measured derivative
        (x0 − x_{−1})/dt is exactly the one DESIGN.md asks for at tick 0, from rest or mid-motion.
        """
        context = self.plant.CreateDefaultContext()
        self.spec.configure(self.plant, context)
        context.SetContinuousState(x0)
        self.plant.get_input_port().FixValue(context, np.zeros(self.plant.get_input_port().size()))
        return np.array(self.plant.EvalTimeDerivatives(context).CopyToVector())

    def learned_models(self):
        """The forward models the learner holds after the last run (needs ``learner``)."""
        return self.learned_estimator().models()

    def learned_estimator(self):
        """The learner's estimator, loaded with its state after the last run (needs ``learner``)."""
        if self.learner is None:
            raise InvalidParameterError("learner", "This runner was built without a learner.")
        return self.learner.estimator(self.learner.GetMyContextFromRoot(self.simulator.get_context()))

    def _result(self, context, x0, seed) -> SwingUpResult:
        config = self.config
        # Copy: the log array is a view of a buffer the next run clears and reuses.
        log = np.array(self._logger.FindLog(context).data().T)
        data = {k: log[:, s] for k, s in self._slices.items()}
        # A log sample at t_k holds x_k but the mixer's outputs from the tick before (Drake publishes
        # before the tick's update), so λ_k, u_k and E_k are the samples at t_{k+1}.
        ticks = self._ticks
        x_all = data["x"][:ticks + 1]
        x = x_all[:ticks]
        if not np.all(np.isfinite(x_all)):
            raise SimulationFailedError(f"The swing-up (seed {seed}) produced a non-finite state.")
        t = np.arange(ticks) * config.dt
        inside = config.success.inside(x_all, self.spec)
        success = bool(inside.any())
        time_to_goal = round(float(np.argmax(inside) * config.dt), 9) if success else None
        stay_ticks = max(1, int(round(config.success.stay / config.dt)))
        stays = bool(inside[-stay_ticks:].all())
        lam = data["lam"][1:ticks + 1]
        u = data["u"][1:ticks + 1, 0]
        u_applied = data["u_applied"][1:ticks + 1, 0]
        config = replace(config, initial_state=[float(v) for v in x0], seed=int(seed))
        return SwingUpResult(
            config=config,
            t=t,
            x=x,
            lam=lam,
            u=u,
            errors=data["errors"][1:ticks + 1],
            u_applied=u_applied,
            final_state=np.array(self.plant.GetMyContextFromRoot(context).get_continuous_state_vector()
                                 .CopyToVector()),
            symbols=symbol_sequence(lam, config.dt, config.min_symbol_duration),
            success=success,
            time_to_goal=time_to_goal,
            stays=stays,
            peak_torque=float(np.max(np.abs(u))) if u.size else 0.0,
        )


def simulate_swingup(*, config: Optional[SwingUpConfig] = None, modules=None) -> SwingUpResult:
    """Runs one swing-up trial (Sec. 3.2) and returns its result."""
    config = SwingUpConfig() if config is None else config
    return SwingUpRunner(config, modules).run()


def _check_config(config) -> None:
    if not isinstance(config, SwingUpConfig):
        raise InvalidParameterError("config", f"config must be a SwingUpConfig, got {type(config).__name__}.")
