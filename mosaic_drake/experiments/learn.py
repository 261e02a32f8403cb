"""The learning experiment: start from wrong models, swing up K episodes while learning them.

Episode e runs one noisy swing-up (noise seed ``seed + e``) with a
:class:`~mosaic_drake.systems.learner.ModuleLearner` in the loop; afterwards the controllers are re-derived
from the learned forward models (:func:`~mosaic_drake.core.learning.resynthesize`) and the estimator, with
everything it has learned, carries on into the next episode. Reported per episode: each module's model
error ‖Â_i − A_i‖/‖A_i‖ against the analytic linearization, success, whether it stays, time to goal.

Choices beyond the paper, all parameters of :class:`LearnConfig`:

* an *exploration* noise of ``exploration_std`` N·m (the paper's N(0, dt) is too weak to tell A_i from
  B_i in closed loop, where u ≈ −K_i·x);
* a compact receptive field around each operating point, in the state (``receptive_field``) and the
  torque (``torque_field``): MOSAIC's λ alone hands a module samples from anywhere it was least wrong,
  far outside the range of its linear model (see
  :class:`~mosaic_drake.core.learning.ResponsibilityWeightedRLS`);
* a torque limit during the learning episodes (``torque_limit``, 300 N·m): wrong gains can drive the
  unclipped acrobot to 10⁴ N·m and a non-finite state within seconds, and an episode that diverges
  teaches little. (An episode that does diverge keeps what it learned up to the tick before.)
"""

from dataclasses import asdict, dataclass, field, replace
from typing import Optional

import numpy as np

from ..core.errors import (
    InvalidParameterError,
    MosaicError,
    SimulationFailedError,
    check_int,
    check_positive,
    check_seed,
    check_ticks,
    limit,
)
from ..core.learning import (
    ResponsibilityWeightedRLS,
    check_forgetting,
    check_perturb,
    check_widths,
    model_errors,
    perturb_modules,
    resynthesize,
)
from ..core.modules import check_cost
from ..plants import plant_spec
from .config import Config, SwingUpConfig
from .swingup import SwingUpRunner


@dataclass(frozen=True)
class LearnConfig(Config):
    """The learning experiment (see the module docstring).

    Attributes:
        plant: ``"acrobot"`` or ``"pendulum"``.
        episodes: K, the number of swing-up episodes.
        perturb: the starting models' relative error per coefficient (seeded by ``seed``).
        seed: the perturbation's seed; episode e uses noise seed ``seed + e``.
        R: torque cost; None: the plant's default.
        duration: seconds per episode.
        exploration_std: the torque noise [N·m] per tick.
        forgetting: γ in (0, 1] (1 = none).
        initial_covariance: P_0 = this × I.
        receptive_field: radii in the state (nx); None: the plant's (acrobot: 0.5 rad per angle and
            2 rad/s per velocity; pendulum: 1 rad and 4 rad/s).
        torque_field: radii in the torque (nu) [N·m]; None: 10 N·m.
        torque_limit: |u| limit [N·m] during the episodes; None: none, as in the paper.
    """

    plant: str = "acrobot"
    episodes: int = 10
    perturb: float = 0.3
    seed: int = 0
    R: Optional[float] = None  # None: the plant's default
    duration: float = 30.0
    exploration_std: float = 1.0
    forgetting: float = 1.0
    initial_covariance: float = 100.0
    receptive_field: Optional[list[float]] = None
    torque_field: Optional[list[float]] = None
    torque_limit: Optional[float] = 300.0

    def __post_init__(self):
        """Raises :class:`InvalidParameterError` naming the first bad field; normalizes the rest
        (integers to int, radii to lists of float, so the config round-trips through JSON)."""
        spec = plant_spec(self.plant)

        def set_(name, value):
            object.__setattr__(self, name, value)

        set_("episodes", check_int("episodes", self.episodes, minimum=1, maximum=limit("max_episodes")))
        set_("perturb", check_perturb(self.perturb))
        set_("seed", check_seed("seed", self.seed))
        check_seed("seed + episodes", self.seed + self.episodes - 1)
        if self.R is not None:
            set_("R", check_cost("R", self.R))
        set_("duration", check_positive("duration", self.duration))
        check_ticks("duration", self.duration, 0.01)
        set_("exploration_std", check_positive("exploration_std", self.exploration_std))
        set_("forgetting", check_forgetting(self.forgetting))
        if self.torque_limit is not None:
            set_("torque_limit", check_positive("torque_limit", self.torque_limit))
        set_("initial_covariance", check_positive("initial_covariance", self.initial_covariance))
        if self.receptive_field is not None:
            set_("receptive_field", check_widths("receptive_field", self.receptive_field, spec.num_states).tolist())
        if self.torque_field is not None:
            set_("torque_field", check_widths("torque_field", self.torque_field, spec.num_inputs).tolist())

    def field_widths(self) -> np.ndarray:
        if self.receptive_field is not None:
            return np.asarray(self.receptive_field, dtype=float)
        return np.asarray(plant_spec(self.plant).receptive_field, dtype=float)

    def torque_widths(self) -> np.ndarray:
        if self.torque_field is not None:
            return np.asarray(self.torque_field, dtype=float)
        return np.full(plant_spec(self.plant).num_inputs, 10.0)


@dataclass
class EpisodeReport:
    episode: int
    model_error: list[float]
    success: bool
    stays: bool
    time_to_goal: Optional[float]
    symbols: Optional[str]
    samples: list[float]
    error: Optional[str] = None


@dataclass
class LearningResult:
    config: LearnConfig
    initial_model_error: list[float]
    episodes: list[EpisodeReport] = field(default_factory=list)

    def summary(self) -> dict:
        return {"config": self.config.to_dict(), "initial_model_error": self.initial_model_error,
                "episodes": [asdict(e) for e in self.episodes]}


def run_learning(config: Optional[LearnConfig] = None, *, progress=None) -> LearningResult:
    """Runs the learning experiment; ``progress(report)`` is called after each episode."""
    config = LearnConfig() if config is None else config
    if not isinstance(config, LearnConfig):
        raise InvalidParameterError("config", f"config must be a LearnConfig, got {type(config).__name__}.")
    if progress is not None and not callable(progress):
        raise InvalidParameterError("progress", f"progress must be callable, got {progress!r}.")
    spec = plant_spec(config.plant)
    # SwingUpConfig resolves R = None to the plant's default.
    swing = SwingUpConfig(plant=config.plant, R=config.R, duration=config.duration,
                          noise_std=config.exploration_std, torque_limit=config.torque_limit)
    truth = spec.modules(swing.R)
    modules = perturb_modules(truth, config.perturb, seed=config.seed)
    estimator = ResponsibilityWeightedRLS(
        modules, forgetting=config.forgetting, initial_covariance=config.initial_covariance,
        receptive_field=config.field_widths(), torque_field=config.torque_widths())
    result = LearningResult(config=replace(config, R=swing.R),  # the R it ran with
                            initial_model_error=model_errors(modules, truth))
    for episode in range(config.episodes):
        saved = estimator.pack()
        runner = SwingUpRunner(swing, modules, learner=estimator)
        run, problem = None, None
        try:
            run = runner.run(seed=config.seed + episode)
        except SimulationFailedError as exc:
            problem = exc  # a diverged run: the learner keeps what it took in up to the tick before
        try:
            estimator = runner.learned_estimator()  # checks that what it holds is finite
            modules = resynthesize(modules, estimator.models())
        except MosaicError as exc:  # an unusable learned model: back to the last models
            estimator.unpack(saved)
            problem = problem or exc
        report = EpisodeReport(
            episode=episode, model_error=model_errors(modules, truth),
            success=bool(run and run.success), stays=bool(run and run.stays),
            time_to_goal=run.time_to_goal if run else None, symbols=run.symbols if run else None,
            samples=estimator.samples.tolist(),
            error=None if problem is None else f"{type(problem).__name__}: {problem}")
        result.episodes.append(report)
        if progress is not None:
            progress(report)
    return result
