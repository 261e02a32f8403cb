"""Symbol recognition: replay someone else's movement through one's own modules (Sec. 2.2.1).

The observer diagram replays the teacher's x_obs(t) from a ``TrajectorySource`` into the same module
systems the controller uses. Each module's controller proposes its own torque u_i = μ_i(x_obs)
(Eq. 5), each forward model predicts with its OWN controller's torque (Eq. 6), and a
:class:`~mosaic_drake.mixer.ResponsibilityMixer` in observation mode (σ_obs = 2, ε = 0.02) turns the
briefly averaged errors (Eq. 7) into λ_obs (Eq. 8). As in the swing-up, time runs in ticks of dt and ẋ is
the backward difference over the tick just ended, predicted at its midpoint; the torque u_i is what
module i would have applied over that tick, μ_i(x_{k−1}).
"""

from __future__ import annotations

import os

from dataclasses import asdict, dataclass
from typing import Optional, Sequence

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, OutputPort
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource, ZeroOrderHold
from pydrake.trajectories import PiecewisePolynomial

from .acrobot import acrobot_modules
from .controller import HoldsPreviousState, check_wiring
from .errors import InvalidParameterError, check_positive
from .mixer import ResponsibilityMixer
from .module_systems import AddForwardModels, AddModuleControllers, check_modules
from .modules import Module
from .symbols import dominant_modules, symbol_sequence
from .teacher import Teacher


@dataclass(frozen=True)
class MosaicObserver(HoldsPreviousState):
    """The systems :func:`AddMosaicObserver` added; log ``mixer``'s ``responsibility`` for λ_obs."""

    mixer: ResponsibilityMixer
    state_hold: ZeroOrderHold
    modules: tuple[Module, ...]


def AddMosaicObserver(
    builder: DiagramBuilder,
    *,
    observed_state: OutputPort,
    modules: Sequence[Module],
    dt: float = 0.01,
    sigma: float = 2.0,
    epsilon: float = 0.02,
) -> MosaicObserver:
    """Adds the recognition half of Fig. 2: λ_obs from an observed state signal (Eqs. 5–8)."""
    check_wiring(builder, outputs={"observed_state": observed_state},
                 names=("observation_mixer", "observed_state_hold"))
    modules = check_modules(modules)
    n, nx, nu = len(modules), modules[0].num_states, modules[0].num_inputs
    if observed_state.size() != nx:
        raise InvalidParameterError(
            "observed_state", f"observed_state must have size {nx}, got {observed_state.size()}."
        )
    dt = check_positive("dt", dt)
    mixer = builder.AddNamedSystem(
        "observation_mixer", ResponsibilityMixer(n, nx, nu, dt=dt, sigma=sigma, epsilon=epsilon)
    )
    forward = AddForwardModels(
        builder, modules, derivative="backward_difference", dt=dt, shared_torque=False
    )
    control = AddModuleControllers(builder, modules)
    hold = builder.AddNamedSystem("observed_state_hold", ZeroOrderHold(dt, nx))
    builder.Connect(observed_state, hold.get_input_port())
    builder.Connect(observed_state, forward.state)
    builder.Connect(hold.get_output_port(), forward.previous_state)
    builder.Connect(hold.get_output_port(), control.state)
    builder.Connect(control.torques, forward.torque)
    builder.Connect(control.torques, mixer.GetInputPort("module_torques"))
    builder.Connect(forward.prediction_residuals, mixer.GetInputPort("prediction_residuals"))
    return MosaicObserver(mixer=mixer, state_hold=hold, modules=modules)


@dataclass
class ObserveConfig:
    """How to observe: the observer's own modules (torque cost ``R``), σ_obs, ε (Sec. 3.3.1)."""

    R: float = 0.002
    sigma: float = 2.0
    epsilon: float = 0.02
    dt: float = 0.01
    min_symbol_duration: float = 0.1

    def validate(self) -> None:
        check_positive("R", self.R)
        check_positive("sigma", self.sigma)
        check_positive("epsilon", self.epsilon, allow_zero=True)
        check_positive("dt", self.dt)
        check_positive("min_symbol_duration", self.min_symbol_duration, allow_zero=True)


@dataclass
class Observation:
    """λ_obs of a replayed movement, one row per tick t_k = t_0 + k·dt.

    Attributes:
        t: tick times on the teacher's clock [s], shape (N,).
        lam: λ_obs, shape (N, n). errors: the averaged errors E_obs behind it, shape (N, n).
        dominant: the 1-based dominant module per tick, shape (N,).
        symbols: the recognized symbol sequence.
        agreement: where the teacher has its own λ, the fraction of ticks whose argmax matches it.
        duration: the replayed span [s].
    """

    config: ObserveConfig
    t: np.ndarray
    lam: np.ndarray
    errors: np.ndarray
    dominant: np.ndarray
    symbols: str
    agreement: Optional[float]
    duration: float

    def summary(self) -> dict:
        out = {
            "symbols": self.symbols,
            "dominant": [int(d) for d in self.dominant],
            "duration": self.duration,
            "config": asdict(self.config),
        }
        if self.agreement is not None:
            out["agreement"] = self.agreement
        return out

    def prior_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """(breaks, values) of :meth:`prior_trajectory`: λ_obs on the learner's clock (t_0 → 0).

        A zero-order hold never reaches its last sample's value, so the last sample is repeated one
        tick later: the hold then reads λ_obs[k] over tick k and λ_obs[-1] from the last tick on.
        """
        breaks = np.append(self.t - self.t[0], self.t[-1] - self.t[0] + self.config.dt)
        values = np.vstack([self.lam, self.lam[-1:]]).T
        return breaks, values

    def prior_trajectory(self) -> PiecewisePolynomial:
        """λ_obs as a zero-order hold for the prior port (Eq. 4), holding its last value after its end."""
        return prior_from_samples(*self.prior_samples())


def prior_from_samples(breaks, values) -> PiecewisePolynomial:
    """The prior trajectory from :meth:`Observation.prior_samples` (the picklable form worker
    processes receive: Drake's trajectories do not pickle)."""
    return PiecewisePolynomial.ZeroOrderHold(breaks, values)


def _as_teacher(teacher) -> Teacher:
    """A :class:`Teacher`, loading it when given the path of a teacher file."""
    if isinstance(teacher, Teacher):
        return teacher
    if isinstance(teacher, (str, os.PathLike)):
        from .teacher import load_teacher

        return load_teacher(teacher)
    raise InvalidParameterError(
        "teacher", f"teacher must be a Teacher or the path of a teacher file, got {type(teacher).__name__}.")


def _teacher_lambda_at(teacher: Teacher, times: np.ndarray) -> np.ndarray:
    """The teacher's own λ at ``times`` (zero-order hold on its samples)."""
    index = np.clip(np.searchsorted(teacher.t, times + 1e-9, side="right") - 1, 0, teacher.t.size - 1)
    return teacher.lam[index]


def build_observer_diagram(teacher: Teacher, config: ObserveConfig, modules: Sequence[Module]):
    """The observer diagram for ``teacher``: (diagram, observer, λ logger, error logger)."""
    builder = DiagramBuilder()
    replay = builder.AddNamedSystem("replay_teacher", TrajectorySource(teacher.state_trajectory()))
    observer = AddMosaicObserver(
        builder, observed_state=replay.get_output_port(), modules=modules, dt=config.dt,
        sigma=config.sigma, epsilon=config.epsilon,
    )
    lam_log = LogVectorOutput(observer.mixer.GetOutputPort("responsibility"), builder, config.dt)
    err_log = LogVectorOutput(observer.mixer.GetOutputPort("prediction_errors"), builder, config.dt)
    lam_log.set_name("log_responsibility")
    err_log.set_name("log_prediction_errors")
    diagram = builder.Build()
    diagram.set_name("mosaic_observer")
    return diagram, observer, lam_log, err_log


def observe(
    teacher: Teacher, *, config: Optional[ObserveConfig] = None, modules: Optional[list[Module]] = None
) -> Observation:
    """Recovers λ_obs of ``teacher`` with one's own modules (default: the acrobot's at ``config.R``)."""
    teacher = _as_teacher(teacher)
    config = ObserveConfig() if config is None else config
    if not isinstance(config, ObserveConfig):
        raise InvalidParameterError("config", f"config must be an ObserveConfig, got {type(config).__name__}.")
    config.validate()
    modules = acrobot_modules(config.R) if modules is None else modules
    dt = config.dt
    t0 = float(teacher.t[0])
    ticks = int(np.floor(teacher.duration / dt + 1e-9)) + 1
    diagram, observer, lam_log, err_log = build_observer_diagram(teacher, config, modules)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    # x_{−1} extrapolated from the first two samples: the first measured derivative is then the
    # forward difference (x_1 − x_0)/Δt, whether the record starts at rest or mid-motion.
    step = (teacher.x[1] - teacher.x[0]) * (dt / (teacher.t[1] - teacher.t[0]))
    observer.SetInitialState(context, teacher.x[0] - step)
    simulator.Initialize()
    simulator.AdvanceTo(ticks * dt)
    # As in the swing-up, the sample at t_{k+1} holds what the mixer computed at tick k.
    lam = np.array(lam_log.FindLog(context).data().T)[1:ticks + 1]
    errors = np.array(err_log.FindLog(context).data().T)[1:ticks + 1]
    times = t0 + np.arange(ticks) * dt
    dominant = dominant_modules(lam)
    agreement = None
    if teacher.lam is not None and teacher.lam.shape[1] == lam.shape[1]:
        own = dominant_modules(_teacher_lambda_at(teacher, times))
        agreement = float(np.mean(own == dominant))
    return Observation(
        config=config, t=times, lam=lam, errors=errors, dominant=dominant,
        symbols=symbol_sequence(lam, dt, config.min_symbol_duration),
        agreement=agreement, duration=float(teacher.duration),
    )
