"""Imitation through the responsibility signal (Sec. 2.2.2, Fig. 7).

The learner observes the teacher with its own modules (:func:`~mosaic_drake.experiments.observe.observe`)
and swings up with λ_obs(t) fed into its mixer's prior port (Eq. 4) at the same t; after the teacher's
record ends, the prior holds its last value.
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..core.errors import InvalidParameterError
from ..core.symbols import symbol_sequence
from ..storage.teacher import TeacherFileError, as_teacher
from ..plants import plant_spec
from .config import ObserveConfig, SwingUpConfig
from .priors import prior_spec
from .observe import Observation, check_teacher_span, observe
from .swingup import SwingUpResult, SwingUpRunner


def learner_config(**overrides) -> SwingUpConfig:
    """The paper's learner (Sec. 3.3.1): R = 0.002, starting from the plant's imitation start (the
    acrobot's θ1 = π/12)."""
    values = {"initial_state": plant_spec(overrides.get("plant", "acrobot")).learner_initial_state}
    values.update(overrides)
    return SwingUpConfig(**values)


@dataclass
class ImitationResult:
    """A learner's swing-up with the teacher's recognized λ as its prior."""

    swingup: SwingUpResult
    observation: Observation
    teacher_symbols: Optional[str]

    @property
    def recognized_symbols(self) -> str:
        return self.observation.symbols

    def summary(self) -> dict:
        out = self.swingup.summary()
        out["teacher_symbols"] = self.teacher_symbols
        out["recognized_symbols"] = self.recognized_symbols
        return out


def imitation_prior(observation: Observation, kind: str, *, dt: float, sigma: float, min_symbol_duration: float):
    """The per-trial prior of imitation from ``observation`` by the prior ``kind``
    (:data:`~mosaic_drake.experiments.priors.PRIORS`): a log trajectory (``"time"``), a
    :class:`~mosaic_drake.core.symbolic.SymbolicBelief` (``"symbolic"``), or None (no prior)."""
    spec = prior_spec(kind)
    payload = spec.payload(observation, dt=dt, min_symbol_duration=min_symbol_duration)
    return spec.per_trial(payload, dt=dt, sigma=sigma, num_modules=observation.log_lam.shape[1])


def imitate(
    teacher,
    *,
    config: Optional[SwingUpConfig] = None,
    observe_config: Optional[ObserveConfig] = None,
    prior: str = "time",
    meshcat=None,
    record: bool = False,
    realtime_rate: float = 0.0,
    recording=None,
) -> ImitationResult:
    """Observes ``teacher`` with the learner's modules, then swings up with λ_obs as the prior:
    ``prior="time"`` feeds λ_obs(t) at the same t (the paper's), ``"symbolic"`` a belief that follows
    the recognized sequence.

    With a ``meshcat`` (live) or a ``recording`` (an :class:`~mosaic_drake.viz.recording.HtmlRecording`),
    the learner is drawn with the teacher as a ghost beside it; ``record`` and ``realtime_rate`` are
    passed to :meth:`~mosaic_drake.experiments.swingup.SwingUpRunner.run`.
    """
    config = learner_config() if config is None else config
    if not isinstance(config, SwingUpConfig):
        raise InvalidParameterError("config", f"config must be a SwingUpConfig, got {type(config).__name__}.")
    prior_spec(prior)
    spec = config.plant_spec()
    teacher = check_teacher_span(as_teacher(teacher, spec), config.dt)
    if not config.success.inside(teacher.x, spec).any():
        raise TeacherFileError(
            f"Teacher {teacher.source}: never reaches the swing-up region; a teacher must be a "
            "successful run.")
    if observe_config is None:
        observe_config = ObserveConfig(plant=config.plant, R=config.R, dt=config.dt)
    observation = observe(teacher, config=observe_config)
    belief = imitation_prior(observation, prior, dt=config.dt, sigma=config.sigma,
                             min_symbol_duration=config.min_symbol_duration)
    runner = SwingUpRunner(config, prior=belief, meshcat=meshcat, recording=recording, ghost=teacher)
    swingup = runner.run(record=record, realtime_rate=realtime_rate)
    teacher_symbols = None
    if teacher.lam is not None:
        teacher_dt = float(np.median(np.diff(teacher.t)))
        teacher_symbols = symbol_sequence(teacher.lam, teacher_dt, config.min_symbol_duration)
    return ImitationResult(swingup=swingup, observation=observation, teacher_symbols=teacher_symbols)
