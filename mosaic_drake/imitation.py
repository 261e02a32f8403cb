"""Imitation through the responsibility signal (Sec. 2.2.2, Fig. 7).

The learner observes the teacher with its own modules (:func:`~mosaic_drake.observer.observe`) and
swings up with λ_obs(t) fed into its mixer's prior port (Eq. 4) at the same t; after the teacher's
record ends, the prior holds its last value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .observer import Observation, ObserveConfig, observe
from .swingup import SwingUpConfig, SwingUpResult, SwingUpRunner
from .symbols import symbol_sequence
from .errors import InvalidParameterError
from .teacher import Teacher, TeacherFileError


def learner_config(**overrides) -> SwingUpConfig:
    """The paper's learner (Sec. 3.3.1): R = 0.002, starting from θ1 = π/12."""
    values = {"initial_state": [math.pi / 12, 0.0, 0.0, 0.0]}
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


def imitate(
    teacher: Teacher,
    *,
    config: Optional[SwingUpConfig] = None,
    observe_config: Optional[ObserveConfig] = None,
    meshcat=None,
    record: bool = False,
    realtime_rate: float = 0.0,
) -> ImitationResult:
    """Observes ``teacher`` with the learner's modules, then swings up with λ_obs as the prior.

    With a ``meshcat``, the learner is drawn with the teacher as a ghost beside it; ``record`` and
    ``realtime_rate`` are passed to :meth:`~mosaic_drake.swingup.SwingUpRunner.run`.
    """
    from .observer import _as_teacher

    teacher = _as_teacher(teacher)
    config = learner_config() if config is None else config
    if not isinstance(config, SwingUpConfig):
        raise InvalidParameterError("config", f"config must be a SwingUpConfig, got {type(config).__name__}.")
    config.validate()
    if not config.success.inside(teacher.x, config.plant_spec()).any():
        raise TeacherFileError(
            f"Teacher {teacher.source}: never reaches the swing-up region; a teacher must be a "
            "successful run (DESIGN.md).")
    observe_config = ObserveConfig(R=config.R, dt=config.dt) if observe_config is None else observe_config
    observation = observe(teacher, config=observe_config)
    runner = SwingUpRunner(config, prior=observation.prior_trajectory(), meshcat=meshcat,
                           ghost=teacher if meshcat is not None else None)
    swingup = runner.run(record=record, realtime_rate=realtime_rate)
    teacher_symbols = None
    if teacher.lam is not None:
        teacher_dt = float(np.median(np.diff(teacher.t)))
        teacher_symbols = symbol_sequence(teacher.lam, teacher_dt, config.min_symbol_duration)
    return ImitationResult(swingup=swingup, observation=observation, teacher_symbols=teacher_symbols)
