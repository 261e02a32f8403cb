"""Symbol recognition: replay someone else's movement through one's own modules (Sec. 2.2.1).

The observer diagram replays the teacher's x_obs(t) from a ``TrajectorySource`` into the same module
systems the controller uses. Each module's controller proposes its own torque u_i = μ_i(x_obs)
(Eq. 5), each forward model predicts with its OWN controller's torque (Eq. 6), and a
:class:`~mosaic_drake.systems.mixer.ResponsibilityMixer` in observation mode (σ_obs = 2, ε = 0.02) turns the
briefly averaged errors (Eq. 7) into λ_obs (Eq. 8). As in the swing-up, time runs in ticks of dt and ẋ is
the backward difference over the tick just ended, predicted at its midpoint; the torque u_i is what
module i would have applied over that tick, μ_i(x_{k−1}).
"""

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder, TriggerType
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from ..core.errors import InvalidParameterError, SimulationFailedError, check_ticks
from ..core.modules import Module, hysteresis_branch, saturate, with_wrap, wrap_angles
from ..core.responsibility import log_responsibility
from ..core.symbols import dominant_modules, symbol_sequence
from ..core.tick import (
    brief_average,
    brief_average_decays,
    error_scale,
    logits,
    module_arrays,
    module_torques,
    residuals,
    softmax,
    squared_errors,
)
from ..storage.teacher import Teacher, TeacherFileError, as_teacher, resample_to_tick
from ..systems.controller import AddMosaicObserver, MosaicObserver
from ..systems.wiring import check_modules_fit
from .config import ObserveConfig


@dataclass
class Observation:
    """λ_obs of a replayed movement, one row per tick t_k = t_0 + k·dt.

    Attributes:
        t: tick times on the teacher's clock [s], shape (N,).
        lam: λ_obs, shape (N, n). errors: the averaged errors E_obs behind it, shape (N, n).
        log_lam: log λ_obs = log-softmax(−E_obs/2σ_obs²), shape (N, n): finite even where λ_obs
            underflows to exactly 0 (two errors apart by more than ~6,000 at σ_obs = 2), so as the prior
            it never becomes a hard mask.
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
    log_lam: Optional[np.ndarray] = None

    def summary(self) -> dict:
        out = {
            "symbols": self.symbols,
            "dominant": [int(d) for d in self.dominant],
            "duration": self.duration,
            "config": self.config.to_dict(),
        }
        if self.agreement is not None:
            out["agreement"] = self.agreement
        return out

    def prior_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """(breaks, values) of :meth:`prior_trajectory`: log λ_obs on the learner's clock (t_0 → 0).

        A zero-order hold never reaches its last sample's value, so the last sample is repeated one
        tick later: the hold then reads λ_obs[k] over tick k and λ_obs[-1] from the last tick on.
        """
        breaks = np.append(self.t - self.t[0], self.t[-1] - self.t[0] + self.config.dt)
        values = np.vstack([self.log_lam, self.log_lam[-1:]]).T
        return breaks, values

    def prior_trajectory(self) -> PiecewisePolynomial:
        """log λ_obs as a zero-order hold for the mixer's ``log_prior`` port (Eq. 4), holding its last
        value after its end."""
        return prior_from_samples(*self.prior_samples())


def prior_from_samples(breaks, values) -> PiecewisePolynomial:
    """The prior trajectory from :meth:`Observation.prior_samples` (the picklable form worker
    processes receive: Drake's trajectories do not pickle)."""
    return PiecewisePolynomial.ZeroOrderHold(breaks, values)


def check_teacher_span(teacher: Teacher, dt: float) -> Teacher:
    """The teacher, after checking its replay at tick ``dt`` stays within the ticks limit."""
    try:
        check_ticks("teacher", teacher.duration, dt)
    except InvalidParameterError as exc:
        raise TeacherFileError(f"Teacher {teacher.source}: spans {teacher.duration:g} s: {exc}") from None
    return teacher


def _teacher_lambda_at(teacher: Teacher, times: np.ndarray) -> np.ndarray:
    """The teacher's own λ at ``times`` (zero-order hold on its samples)."""
    index = np.clip(np.searchsorted(teacher.t, times + 1e-9, side="right") - 1, 0, teacher.t.size - 1)
    return teacher.lam[index]


@dataclass(frozen=True)
class ObserverDiagram:
    """The observer diagram :func:`MakeObserverDiagram` built, with its handles."""

    diagram: Diagram
    observer: MosaicObserver
    responsibility_log: VectorLogSink
    error_log: VectorLogSink


def MakeObserverDiagram(teacher: Teacher, config: ObserveConfig, modules: Sequence[Module]) -> ObserverDiagram:
    """The observer diagram for ``teacher``: its replay (``TrajectorySource``) → the observer
    (:func:`~mosaic_drake.systems.controller.MakeMosaicObserver`: ``module_1`` … ``module_n`` → the
    observation mixer), with λ_obs and E_obs logged. It exports ``observed_state``, ``responsibility``,
    ``log_responsibility`` and ``prediction_errors``."""
    builder = DiagramBuilder()
    replay = builder.AddNamedSystem("replay_teacher", TrajectorySource(teacher.state_trajectory()))
    observer = AddMosaicObserver(
        builder, observed_state=replay.get_output_port(), modules=modules, dt=config.dt,
        sigma=config.sigma, epsilon=config.epsilon, error_scale=config.error_scale,
    )
    periodic = {TriggerType.kPeriodic}  # not on forced publishes: one sample per tick, always
    lam_log = LogVectorOutput(observer.get_responsibility_output_port(), builder, periodic, config.dt)
    err_log = LogVectorOutput(observer.get_prediction_errors_output_port(), builder, periodic, config.dt)
    lam_log.set_name("log_responsibility")
    err_log.set_name("log_prediction_errors")
    # The ports a user would log, exported: the replayed state, λ_obs and log λ_obs, E_obs.
    builder.ExportOutput(replay.get_output_port(), "observed_state")
    for name in ("responsibility", "log_responsibility", "prediction_errors"):
        builder.ExportOutput(observer.system.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("mosaic_observation")
    return ObserverDiagram(diagram=diagram, observer=observer, responsibility_log=lam_log, error_log=err_log)


def _prepared(teacher, config: Optional[ObserveConfig], modules) -> tuple:
    """(config, the teacher on the tick, the checked modules, ticks, x_{−1}) for an observation."""
    config = ObserveConfig() if config is None else config
    if not isinstance(config, ObserveConfig):
        raise InvalidParameterError("config", f"config must be an ObserveConfig, got {type(config).__name__}.")
    spec = config.plant_spec()
    teacher = resample_to_tick(check_teacher_span(as_teacher(teacher, spec), config.dt), config.dt)
    modules = check_modules_fit(with_wrap(spec.modules(config.R) if modules is None else modules, config.wrap), spec)
    if modules[0].num_states != teacher.x.shape[1]:
        raise TeacherFileError(
            f"Teacher {teacher.source}: holds {teacher.x.shape[1]} states per sample, but the modules "
            f"have {modules[0].num_states}.")
    ticks = int(np.floor(teacher.duration / config.dt + 1e-9)) + 1
    # x_{−1} extrapolated from the first two samples: the first measured derivative is then the
    # forward difference (x_1 − x_0)/Δt, whether the record starts at rest or mid-motion.
    step = (teacher.x[1] - teacher.x[0]) * (config.dt / (teacher.t[1] - teacher.t[0]))
    return config, teacher, modules, ticks, teacher.x[0] - step


def _observation(config, teacher, lam, errors) -> Observation:
    ticks = len(lam)
    times = float(teacher.t[0]) + np.arange(ticks) * config.dt
    dominant = dominant_modules(lam)
    agreement = None
    if teacher.lam is not None and teacher.lam.shape[1] == lam.shape[1]:
        own = dominant_modules(_teacher_lambda_at(teacher, times))
        agreement = float(np.mean(own == dominant))
    return Observation(
        config=config, t=times, lam=lam, errors=errors, dominant=dominant,
        symbols=symbol_sequence(lam, config.dt, config.min_symbol_duration),
        agreement=agreement, duration=float(teacher.duration),
        log_lam=log_responsibility(errors, config.sigma),
    )


def observe(
    teacher, *, config: Optional[ObserveConfig] = None, modules: Optional[list[Module]] = None
) -> Observation:
    """Recovers λ_obs of ``teacher`` (a :class:`Teacher` or a teacher file's path) with one's own
    modules (default: ``config.plant``'s at ``config.R``), by simulating :func:`MakeObserverDiagram`."""
    config, teacher, modules, ticks, x_before = _prepared(teacher, config, modules)
    parts = MakeObserverDiagram(teacher, config, modules)
    simulator = Simulator(parts.diagram)
    context = simulator.get_mutable_context()
    parts.observer.SetInitialState(context, x_before)
    simulator.Initialize()
    simulator.AdvanceTo(ticks * config.dt)
    # As in the swing-up, the sample at t_{k+1} holds what the mixer computed at tick k.
    lam = np.array(parts.responsibility_log.FindLog(context).data().T)[1:ticks + 1]
    errors = np.array(parts.error_log.FindLog(context).data().T)[1:ticks + 1]
    return _observation(config, teacher, lam, errors)


def observe_batched(
    teacher, *, config: Optional[ObserveConfig] = None, modules: Optional[list[Module]] = None
) -> Observation:
    """:func:`observe`'s observation computed for every tick at once by :mod:`mosaic_drake.core.tick`'s
    array functions, the batched engine's (the ticks on the trials axis), without a simulation.

    The observer has no feedback (each module predicts with its own controller's torque from the
    replayed state), so tick k needs only x_k and x_{k−1}: r_i = c_i + A_i·wrap(½(x_k + x_{k−1}) − x_i)
    + B_i·u_i − (x_k − x_{k−1})/dt with u_i = −K_i·wrap(x_{k−1} − x_i); then e, Eq. 7's average (the one
    recurrence, from E = 0) and λ_obs. The numbers agree with :func:`observe`'s to rounding (its modules
    are Drake's affine systems, which add in their own order); the sweep's and the study's batched
    engine use this one.

    Raises:
        SimulationFailedError: an error that is not finite, naming the tick (as the observer's mixer).
    """
    config, teacher, modules, ticks, x_before = _prepared(teacher, config, modules)
    if modules[0].num_inputs != 1:
        raise InvalidParameterError("modules", "the batched observation takes modules of one input (nu = 1).")
    x = teacher.x[:ticks].T  # (nx, ticks): tick k on the trials axis
    previous = np.concatenate([x_before[:, None], x[:, :-1]], axis=1)
    xi = np.array([m.x for m in modules])  # (n, nx)

    angles = list(modules[0].angle_indices)

    def wrapped(v):  # wrap(v − x_i) per module under the modules' wrap convention, (n, nx, ticks)
        if modules[0].wrap == "hysteresis":  # each signal on its own branches, tick after tick
            d = v.T[None] - xi[:, None, :]
            turns = np.full((len(modules), len(angles)), np.nan)
            for k in range(d.shape[1]):
                turns = hysteresis_branch(d[:, k, angles], turns)
                d[:, k, angles] = d[:, k, angles] - 2.0 * np.pi * turns
            return d.transpose(0, 2, 1)
        d = wrap_angles(v.T[None] - xi[:, None, :], angles)
        if modules[0].wrap == "saturated" and angles:
            d[..., angles] = saturate(d[..., angles])
        return d.transpose(0, 2, 1)

    along = lambda a: np.broadcast_to(a[..., None], a.shape + (ticks,))  # noqa: E731  one module per tick
    arrays = module_arrays(along(np.array([m.A for m in modules])), along(np.array([m.B[:, 0] for m in modules])),
                           along(np.array([m.c for m in modules])), along(np.array([m.K[0] for m in modules])))
    with np.errstate(all="ignore"):
        torques = module_torques(wrapped(previous), arrays)
        e = squared_errors(residuals(wrapped(0.5 * (x + previous)), (x - previous) / config.dt, torques, arrays),
                           *error_scale(config.error_scale, config.dt))
        if config.epsilon > 0:
            a = float(brief_average_decays(config.dt, np.array([config.epsilon]))[0])
            E = np.zeros(e.shape[0])
            for k in range(ticks):
                E = e[:, k] = brief_average(E, e[:, k], a)
        lam = softmax(logits(e, 1.0 / (2.0 * config.sigma ** 2)))
    bad = ~np.isfinite(e).all(axis=0) | ~np.isfinite(lam).all(axis=0)
    if bad.any():
        k = int(np.argmax(bad))
        raise SimulationFailedError(f"The observation at t = {k * config.dt:.2f} s: the prediction errors are "
                                    f"not finite: {e[:, k].tolist()!r}.")
    return _observation(config, teacher, lam.T.copy(), e.T.copy())
