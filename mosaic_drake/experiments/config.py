"""The experiments' configurations: frozen typed dataclasses, loadable from YAML scenarios.

Each config checks itself once, when it is made (a bad field raises
:class:`~mosaic_drake.core.errors.InvalidParameterError` naming it), and never changes afterwards. A
scenario file holds a config's own field names::

    # swingup.yaml
    R: 0.001
    seed: 3
    duration: 20
    initial_state: [0.5236, 0, 0, 0]
    success: {angle: 0.2}
    simulator: {integration_scheme: runge_kutta5}

and :func:`load_config` reads it with Drake's ``yaml_load_typed`` (unknown keys and wrong types are
refused by name). ``yaml_load_typed`` writes fields one by one with ``setattr``, which a frozen dataclass
refuses, so it fills a mutable twin of the schema that is then frozen. The simulator settings are Drake's
own ``SimulatorConfig``, nested.
"""

import copy
import dataclasses
import json
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
from pydrake.common.yaml import yaml_load, yaml_load_typed
from pydrake.systems.analysis import SimulatorConfig

from ..core.errors import (
    DT_RANGE,
    EPSILON_RANGE,
    SIGMA_RANGE,
    STATE_RANGE,
    InvalidParameterError,
    check_finite_array,
    check_int,
    check_positive,
    check_range,
    check_seed,
    check_ticks,
    limit,
)
from ..core.modules import check_cost, wrap_angles
from ..plants import PlantSpec, plant_spec
from .pool import max_workers

#: Drake's fixed-step explicit Runge–Kutta schemes (error control off, fixed step).
INTEGRATORS = ("runge_kutta2", "runge_kutta3", "runge_kutta5")

#: How imitation feeds the observation back: at the same t (the paper's) or following the symbols.
PRIORS = ("time", "symbolic")

#: The sweep's engines: all trials of a batch in one system, or one diagram per trial.
ENGINES = ("batched", "per-trial")

#: The paper's seven torque costs of Fig. 8.
PAPER_R_VALUES = (0.0001, 0.0002, 0.0005, 0.001, 0.002, 0.005, 0.01)


def default_simulator(dt: float = 0.01, scheme: str = "runge_kutta3") -> SimulatorConfig:
    """Fixed-step ``scheme`` with one step per tick ``dt`` and error control off (DESIGN.md)."""
    return SimulatorConfig(integration_scheme=scheme, max_step_size=dt, use_error_control=False)


def _plain(value):
    """A JSON-ready copy of a config value (dataclasses, Drake config structs, tuples, numpy)."""
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if hasattr(type(value), "__fields__"):  # a Drake config struct, e.g. SimulatorConfig
        return {f.name: _plain(getattr(value, f.name)) for f in type(value).__fields__}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


class Config:
    """Behaviour shared by the configs: a JSON-ready dict and pickling through it."""

    def to_dict(self) -> dict:
        return _plain(self)

    def __reduce__(self):  # SimulatorConfig does not pickle; its fields do
        return (_from_dict, (type(self), self.to_dict()))


def _from_dict(schema, data):
    return from_dict(schema, data)


def from_dict(schema, data: dict):
    """The config ``schema`` from a dict of its fields (as :meth:`Config.to_dict` gives)."""
    if not isinstance(data, dict):
        raise InvalidParameterError("config", f"a {schema.__name__} must be a mapping, got {data!r}.")
    kwargs = {}
    hints = typing.get_type_hints(schema)
    names = {f.name for f in dataclasses.fields(schema)}
    for key, value in data.items():
        if key not in names:
            raise InvalidParameterError(key, f"{schema.__name__} has no field {key!r}; it has {sorted(names)}.")
        kind = hints[key]
        if dataclasses.is_dataclass(kind) and isinstance(value, dict):
            value = from_dict(kind, value)
        elif kind is SimulatorConfig and isinstance(value, dict):
            value = SimulatorConfig(**value)
        kwargs[key] = value
    return schema(**kwargs)


def _twin(schema):
    """A mutable dataclass with ``schema``'s fields, nested config dataclasses twinned too."""
    fields = []
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        kind = hints[f.name]
        default = {} if f.default is dataclasses.MISSING else {"default": f.default}
        if f.default_factory is not dataclasses.MISSING:
            default = {"default_factory": f.default_factory}
        if dataclasses.is_dataclass(kind):
            kind = _twin(kind)
            default = {"default_factory": kind}
        if isinstance(default.get("default"), (list, tuple)):  # a mutable default needs a factory
            default = {"default_factory": (lambda v: (lambda: list(v)))(default["default"])}
        fields.append((f.name, kind, field(**default)))
    return dataclasses.make_dataclass(f"_{schema.__name__}Yaml", fields)


def _freeze(schema, twin_value):
    kwargs = {}
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        value = getattr(twin_value, f.name)
        if dataclasses.is_dataclass(hints[f.name]) and value is not None:
            value = _freeze(hints[f.name], value)
        kwargs[f.name] = value
    return schema(**kwargs)


def load_config(schema, *, filename=None, data: Optional[str] = None):
    """Reads a ``schema`` config (e.g. :class:`SwingUpConfig`) from a YAML file or string.

    Raises:
        InvalidParameterError: an unreadable file, an unknown key, a wrong type or a bad value.
    """
    return load_config_and_keys(schema, filename=filename, data=data)[0]


def load_config_and_keys(schema, *, filename=None, data: Optional[str] = None):
    """:func:`load_config`, and the top-level keys the YAML sets (the fields it gives), from one read."""
    if (filename is None) == (data is None):
        raise InvalidParameterError("filename", "give exactly one of filename and data.")
    if filename is not None:
        path = Path(filename)
        if not path.is_file():
            raise InvalidParameterError("config", f"config file {filename} does not exist or is not a file.")
        try:
            data = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise InvalidParameterError("config", f"config file {filename} cannot be read: {exc}") from None
    source = filename or "<string>"
    twin = _twin(schema)
    try:
        loaded = yaml_load_typed(schema=twin, data=data or "{}", allow_schema_with_no_yaml=True)
    except Exception as exc:  # yaml_load_typed raises RuntimeError/yaml errors with the key named
        message = str(exc).replace(twin.__name__, schema.__name__).splitlines()[0]
        raise InvalidParameterError("config", f"config {source}: {message}") from None
    top = yaml_load(data=data) if data and data.strip() else {}  # parsed above: it is YAML
    return _freeze(schema, loaded), tuple(top) if isinstance(top, dict) else ()


# --- the configs -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class SuccessRegion(Config):
    """The swing-up region around the goal (the paper does not define it; DESIGN.md does).

    Inside when every counted position's distance to the goal (wrapped for angles) is below ``angle``
    and every velocity below ``velocity``; for the acrobot |wrap(θ1 − π)|, |wrap(θ2)| < 0.3 rad and
    |θ̇1|, |θ̇2| < 1.5 rad/s. A run *stays* when it is inside at every tick of its last ``stay`` seconds.
    """

    angle: float = 0.3
    velocity: float = 1.5
    stay: float = 3.0

    def __post_init__(self):
        check_positive("success.angle", self.angle)
        check_positive("success.velocity", self.velocity)
        check_positive("success.stay", self.stay)

    def inside(self, x: np.ndarray, plant: Optional[PlantSpec] = None) -> np.ndarray:
        """Per row of x (…, nx): is the state inside the region around ``plant``'s goal (default acrobot)?"""
        plant = plant_spec("acrobot") if plant is None else plant
        nq = plant.num_positions
        dx = wrap_angles(np.asarray(x) - plant.goal, plant.angle_indices)
        positions = list(range(nq)) if plant.success_positions is None else list(plant.success_positions)
        return np.all(np.abs(dx[..., positions]) < self.angle, axis=-1) & np.all(
            np.abs(dx[..., nq:2 * nq]) < self.velocity, axis=-1
        )


def _check_simulator(simulator, dt: float) -> None:
    if not isinstance(simulator, SimulatorConfig):
        raise InvalidParameterError(
            "simulator", f"simulator must be a Drake SimulatorConfig, got {type(simulator).__name__}.")
    if simulator.integration_scheme not in INTEGRATORS:
        raise InvalidParameterError(
            "simulator.integration_scheme",
            f"simulator.integration_scheme must be one of {', '.join(INTEGRATORS)} (fixed step), "
            f"got {simulator.integration_scheme!r}.")
    if simulator.use_error_control:
        raise InvalidParameterError(
            "simulator.use_error_control", "simulator.use_error_control must be false: the runs take "
            "fixed steps (a NaN makes error-controlled RK3 loop forever).")
    step = check_positive("simulator.max_step_size", simulator.max_step_size)
    steps = dt / step
    if step > dt or abs(steps - round(steps)) > 1e-9:
        raise InvalidParameterError(
            "simulator.max_step_size",
            f"simulator.max_step_size must divide the tick dt = {dt} into whole steps, got {step}.")


@dataclass(frozen=True)
class SwingUpConfig(Config):
    """One swing-up trial. The defaults are the paper's Fig. 5 run (R = 0.002, θ1 = π/6, noise on).

    Attributes:
        plant: a plant name from :data:`mosaic_drake.plants.PLANTS` (default the paper's acrobot).
        R: torque cost of Eq. 19 [1/(N·m)²], > 0; None: the plant's default (0.002 for the acrobot,
            the paper's), filled in when the config is made.
        sigma: responsibility width σ (Eq. 4), > 0.
        epsilon: brief-average time constant ε [s] (Eq. 7); 0 = off.
        dt: controller tick [s]; λ and u update every tick and u is held in between.
        duration: simulated time [s].
        initial_state: x0 (the plant's state order, e.g. θ1, θ2, θ̇1, θ̇2 for the acrobot), stored as
            a tuple; None: the plant's default (θ1 = π/6 at rest).
        noise: add torque noise N(0, dt) per tick (Appendix 1).
        noise_std: its standard deviation [N·m] when not the paper's √dt; None: √dt.
        seed: the noise seed (same seed, same run).
        torque_limit: optional |u| limit [N·m]; the paper has none.
        simulator: Drake's ``SimulatorConfig``: a fixed-step explicit Runge–Kutta scheme (the paper's
            RK4 is not in Drake), error control off, a step dividing dt.
        success: the swing-up region.
        min_symbol_duration: the shortest run kept in the symbol sequence [s].
    """

    plant: str = "acrobot"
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
    simulator: SimulatorConfig = field(default_factory=default_simulator)
    success: SuccessRegion = field(default_factory=SuccessRegion)
    min_symbol_duration: float = 0.1

    def __post_init__(self):
        spec = self.plant_spec()
        if self.R is None:
            object.__setattr__(self, "R", spec.default_R)
        object.__setattr__(self, "R", check_cost("R", self.R))
        check_range("sigma", self.sigma, *SIGMA_RANGE)
        check_range("epsilon", self.epsilon, *EPSILON_RANGE, unit=" s")
        check_range("dt", self.dt, *DT_RANGE, unit=" s")
        check_positive("duration", self.duration)
        if self.duration < self.dt:
            raise InvalidParameterError(
                "duration", f"duration must be at least one tick (dt = {self.dt}), got {self.duration}.")
        check_ticks("duration", self.duration, self.dt)
        if self.initial_state is not None:
            object.__setattr__(self, "initial_state", _start("initial_state", spec, self.initial_state))
        if not isinstance(self.noise, bool):
            raise InvalidParameterError("noise", f"noise must be true or false, got {self.noise!r}.")
        object.__setattr__(self, "seed", check_seed("seed", self.seed))
        if self.torque_limit is not None:
            check_range("torque_limit", self.torque_limit, 1e-9, 1e9)
        if self.noise_std is not None:
            check_range("noise_std", self.noise_std, 1e-12, 1e6)
        _check_simulator(self.simulator, self.dt)
        object.__setattr__(self, "simulator", copy.deepcopy(self.simulator))  # not the caller's object
        if not isinstance(self.success, SuccessRegion):
            raise InvalidParameterError(
                "success", f"success must be a SuccessRegion, got {type(self.success).__name__}.")
        check_positive("min_symbol_duration", self.min_symbol_duration, allow_zero=True)

    def plant_spec(self) -> PlantSpec:
        return plant_spec(self.plant)

    def initial(self) -> np.ndarray:
        """x0: ``initial_state``, or the plant's default."""
        spec = self.plant_spec()
        x0 = spec.default_initial_state if self.initial_state is None else self.initial_state
        return np.array(x0, dtype=float)

    @property
    def integrator(self) -> str:
        return self.simulator.integration_scheme


@dataclass(frozen=True)
class ObserveConfig(Config):
    """How to observe: the observer's own modules (plant, torque cost ``R``), σ_obs, ε (Sec. 3.3.1).

    Attributes:
        plant: whose modules observe (and whose states the teacher holds).
        R: the observer's torque cost; None: the plant's default.
        sigma: σ_obs of Eq. 8 (the paper's 2). epsilon: ε of Eq. 7 [s] (the paper's 0.02).
        dt: the tick [s]. min_symbol_duration: the shortest run kept in the symbols [s].
    """

    plant: str = "acrobot"
    R: Optional[float] = None
    sigma: float = 2.0
    epsilon: float = 0.02
    dt: float = 0.01
    min_symbol_duration: float = 0.1

    def __post_init__(self):
        spec = plant_spec(self.plant)
        object.__setattr__(self, "R", check_cost("R", spec.default_R if self.R is None else self.R))
        check_range("sigma", self.sigma, *SIGMA_RANGE)
        check_range("epsilon", self.epsilon, *EPSILON_RANGE, unit=" s")
        check_range("dt", self.dt, *DT_RANGE, unit=" s")
        check_positive("min_symbol_duration", self.min_symbol_duration, allow_zero=True)

    def plant_spec(self) -> PlantSpec:
        return plant_spec(self.plant)


def _start(name: str, spec: PlantSpec, state) -> Optional[tuple[float, ...]]:
    if state is None:
        return None
    x0 = check_finite_array(name, state, (spec.num_states,))
    if np.any(np.abs(x0) > STATE_RANGE):
        raise InvalidParameterError(
            name, f"{name} entries must lie within ±{STATE_RANGE:g} ({', '.join(spec.state_names)}), got "
            f"{x0.tolist()!r}.")
    return tuple(float(v) for v in x0)


@dataclass(frozen=True)
class SweepConfig(Config):
    """The Fig. 8 grid. Trial j of every cell uses noise seed ``seed + j``.

    Attributes:
        plant: the plant (default the paper's acrobot).
        R_values: the learners' torque costs (distinct, > 0).
        trials: noisy trials per cell. seed: trial j's noise seed is ``seed + j``.
        workers: local worker processes; 0: one per core; at most 4 per CPU (``MOSAIC_DRAKE_MAX_WORKERS``
            overrides the bound).
        learner_initial_state: where the learners start; None: the paper's θ1 = π/12 (acrobot) or the
            plant's default.
        teacher_R, teacher_initial_state: the teacher's torque cost and start (None: the paper's
            R = 0.001 from θ1 = π/6 for the acrobot; the plant's defaults otherwise).
        teacher_candidates: how many seeds to try for a teacher that succeeds and stays.
        duration: seconds per trial. sigma_obs, epsilon_obs: the observation's σ_obs and ε.
        engine: ``"batched"`` (default: each batch of trials is one Drake system, see
            :mod:`mosaic_drake.systems.batched`) or ``"per-trial"`` (one diagram per trial, the
            reference; its noise is Drake's ``RandomSource``, so the two agree in statistics, not bitwise).
        batch_size: with the batched engine, the most trials per batch (one task); 0: the trials split
            evenly over the workers, at most 1000 per batch.
        prior: how imitation feeds the observation back: ``"time"`` (λ_obs(t) at the same t, the
            paper's) or ``"symbolic"`` (a belief that follows the recognized sequence, DESIGN.md).
    """

    plant: str = "acrobot"
    R_values: list[float] = PAPER_R_VALUES  # stored as a tuple
    trials: int = 50
    seed: int = 0
    workers: int = 0
    learner_initial_state: Optional[list[float]] = None
    teacher_R: Optional[float] = None
    teacher_initial_state: Optional[list[float]] = None
    teacher_candidates: int = 10
    duration: float = 30.0
    sigma_obs: float = 2.0
    epsilon_obs: float = 0.02
    engine: str = "batched"
    batch_size: int = 0
    prior: str = "time"

    def __post_init__(self):
        spec = plant_spec(self.plant)
        if self.engine not in ENGINES:
            raise InvalidParameterError("engine", f"engine must be one of {', '.join(ENGINES)}, got {self.engine!r}.")
        if self.engine == "batched" and spec.derivative is None:
            raise InvalidParameterError(
                "engine", f"the batched engine needs the {spec.name}'s vectorized derivative; it has none.")
        try:
            values = tuple(self.R_values)
        except TypeError:
            raise InvalidParameterError("R_values", f"R_values must be a list of numbers, got {self.R_values!r}.") from None
        if not values:
            raise InvalidParameterError("R_values", "R_values must hold at least one R.")
        values = tuple(check_cost("R_values", R) for R in values)
        if len(set(values)) != len(values):
            raise InvalidParameterError("R_values", f"R_values must be distinct, got {list(values)!r}.")
        object.__setattr__(self, "R_values", values)
        object.__setattr__(self, "trials", check_int(
            "trials", self.trials, minimum=1, maximum=max(1, limit("max_trials") // (2 * len(values)))))
        check_int("teacher_candidates", self.teacher_candidates, minimum=1)
        check_seed("seed", self.seed)
        check_seed("seed + trials", self.seed + self.trials - 1)
        check_int("workers", self.workers, minimum=0, maximum=max_workers())
        check_int("batch_size", self.batch_size, minimum=0, maximum=100_000)
        if self.prior not in PRIORS:
            raise InvalidParameterError("prior", f"prior must be one of {', '.join(PRIORS)}, got {self.prior!r}.")
        object.__setattr__(self, "learner_initial_state",
                           _start("learner_initial_state", spec, self.learner_initial_state))
        object.__setattr__(self, "teacher_initial_state",
                           _start("teacher_initial_state", spec, self.teacher_initial_state))
        check_positive("duration", self.duration)
        check_ticks("duration", self.duration, 0.01)
        if self.teacher_R is not None:
            check_cost("teacher_R", self.teacher_R)
        check_range("sigma_obs", self.sigma_obs, *SIGMA_RANGE)
        check_range("epsilon_obs", self.epsilon_obs, *EPSILON_RANGE, unit=" s")

    def plant_spec(self) -> PlantSpec:
        return plant_spec(self.plant)

    def learner_state(self) -> tuple[float, ...]:
        if self.learner_initial_state is not None:
            return self.learner_initial_state
        return self.plant_spec().learner_initial_state

    def teacher(self) -> "SwingUpConfig":
        """The teacher candidates' config (its seed is set per candidate)."""
        R = self.plant_spec().teacher_R if self.teacher_R is None else self.teacher_R
        return SwingUpConfig(plant=self.plant, R=R, duration=self.duration,
                             initial_state=self.teacher_initial_state)

    def learner(self, R: float) -> SwingUpConfig:
        return SwingUpConfig(plant=self.plant, R=R, duration=self.duration,
                             initial_state=self.learner_state())

    def observer(self, R: float) -> ObserveConfig:
        return ObserveConfig(plant=self.plant, R=R, sigma=self.sigma_obs, epsilon=self.epsilon_obs)


def config_json(config: Config) -> str:
    return json.dumps(config.to_dict(), sort_keys=True)
