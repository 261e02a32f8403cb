"""The experiments' configurations: typed dataclasses, loadable from YAML scenarios as Drake's own.

A scenario file holds a config's own field names::

    # swingup.yaml
    R: 0.001
    seed: 3
    duration: 20
    initial_state: [0.5236, 0, 0, 0]
    success: {angle: 0.2}
    simulator: {integration_scheme: runge_kutta5}

:func:`load_config` reads it (unknown keys and wrong types are refused by name), and so does Drake's
``yaml_load_typed`` itself: ``yaml_load_typed(schema=SwingUpConfig, filename="swingup.yaml")``, or with a
config as a field of one's own scenario dataclass (the pattern of Drake's ``hardware_sim`` example, with
``defaults=`` layering). The simulator settings are Drake's own ``SimulatorConfig``, nested.

**Plain dataclasses, as Drake's configs.** The configs are mutable dataclasses, like ``SimulatorConfig``
and the scenarios of Drake's examples, because ``yaml_load_typed`` can load nothing else: it makes the
default instance (or copies ``defaults=``) and assigns each field the YAML gives with ``setattr``, so a
frozen dataclass raises ``FrozenInstanceError`` on the first key, loaded directly or nested in a user's
dataclass. (``LearnConfig``, in :mod:`~mosaic_drake.experiments.learn`, is still frozen; :func:`load_config`
reads it through a mutable copy of its schema.) They compare equal when their fields are equal
(``SimulatorConfig``, which has no ``__eq__``, by its fields), survive ``copy.deepcopy`` and ``pickle``
as equal (``SimulatorConfig`` does not pickle; a config pickles through its fields), and, being mutable,
are not hashable.

**Checked when made, and when used.** A config checks itself when it is made (a bad field raises
:class:`~mosaic_drake.core.errors.InvalidParameterError` naming it) and :meth:`Config.check` checks it
again. ``yaml_load_typed`` assigns fields after the config was made, so :func:`load_config` checks what
it loaded; a config loaded by ``yaml_load_typed`` directly, or changed after it was made, is checked when
an experiment uses it: ``plant_spec()``, which every experiment calls on entry, runs :meth:`~Config.check`
first, so a bad value is refused by name before any work. ``R = None`` stays "the plant's default" until
it is read, so a scenario that sets only ``plant: pendulum`` gets the pendulum's R.

**Integrators.** The paper's results were measured with Drake's fixed-step ``runge_kutta3``, one step per
tick (``max_step_size`` = ``dt`` = 0.01 s) and error control off: :func:`default_simulator`. A config
takes any ``SimulatorConfig`` with one of Drake's schemes (:data:`INTEGRATORS`) starting at t = 0: fixed
step (error control off, or a scheme without an error estimate, :data:`FIXED_STEP_INTEGRATORS`) with a
step that divides the tick into whole steps, or error-controlled (then any ``max_step_size`` and an
``accuracy`` > 0: a negative one makes Drake's step control loop forever), explicit or implicit
(``radau3``, ``implicit_euler``, ...). A run that can shrink its step has no bound on its steps, so a
runner of such a config guards its Simulator with
:func:`~mosaic_drake.experiments.guard.install_divergence_guard`. The batched engine of
sweeps (:mod:`mosaic_drake.systems.batched`) takes fixed-step explicit schemes only
(:data:`EXPLICIT_INTEGRATORS`): there all the trials of a batch are one system, so error control would
give them one shared step and an implicit scheme one Newton iteration, and a trial's result would depend
on the other trials of its batch (tried: with error-controlled RK3, ``radau3`` or ``implicit_euler``, a
trial alone and the same trial in a batch of 40 differ), while one stiff trial would slow them all.
"""

import copy
import dataclasses
import json
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
from pydrake.common.yaml import yaml_load, yaml_load_typed
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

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
from ..core.modules import check_cost, check_wrap, wrap_angles
from ..core.tick import check_error_scale
from ..plants import PlantSpec, plant_spec
from .priors import prior_spec
from ..storage.files import path_kind
from ..systems.noise import NOISE_SOURCES, check_noise_input
from .pool import max_workers

#: The integration schemes a config takes: Drake's, but ``cenic`` (it needs a ``MultibodyPlant``
#: named "plant").
INTEGRATORS = tuple(s for s in GetIntegrationSchemes() if s != "cenic")

#: Drake's schemes without an error estimate: they always take fixed steps (``use_error_control`` is
#: ignored).
FIXED_STEP_INTEGRATORS = ("explicit_euler", "runge_kutta2", "semi_explicit_euler")

#: The explicit schemes, the ones the batched engine takes (with fixed steps).
EXPLICIT_INTEGRATORS = ("explicit_euler", "semi_explicit_euler", "runge_kutta2", "runge_kutta3",
                        "runge_kutta5", "bogacki_shampine3")

#: The sweep's engines: all trials of a batch in one system, or one diagram per trial.
ENGINES = ("batched", "per-trial")

#: The paper's seven torque costs of Fig. 8.
PAPER_R_VALUES = (0.0001, 0.0002, 0.0005, 0.001, 0.002, 0.005, 0.01)

#: The most teacher candidates a sweep or a study tries (each is a full run; the first that swings
#: up and stays is taken, so more than a few hundred only costs time when none does).
MAX_TEACHER_CANDIDATES = 1000

#: The paper's controller tick [s] (the sweep's).
PAPER_DT = 0.01


def default_simulator(dt: float = PAPER_DT, scheme: str = "runge_kutta3") -> SimulatorConfig:
    """Fixed-step ``scheme`` with one step per tick ``dt`` and error control off (the paper's results:
    runge_kutta3 at dt = 0.01 s)."""
    return SimulatorConfig(integration_scheme=scheme, max_step_size=dt, use_error_control=False)


def _check_whole_ticks(duration: float, dt: float) -> None:
    """A run is a whole number of ticks: 0.025 s at dt = 0.01 s would run 2 ticks (or 3) and say 0.025."""
    ticks = duration / dt
    if abs(ticks - round(ticks)) > 1e-9 * max(1.0, ticks):
        raise InvalidParameterError(
            "duration", f"duration must be a whole number of ticks (dt = {dt:g} s), got {duration:g} s "
            f"({ticks:.6g} ticks).")


def is_fixed_step(simulator: SimulatorConfig) -> bool:
    """Does ``simulator`` take fixed steps (error control off, or a scheme without an error estimate)?"""
    return not simulator.use_error_control or simulator.integration_scheme in FIXED_STEP_INTEGRATORS


def _plain(value):
    """A JSON-ready copy of a config value (dataclasses, Drake config structs, tuples, numpy)."""
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if hasattr(type(value), "__fields__"):  # a Drake config struct, e.g. SimulatorConfig
        return {f.name: _plain(getattr(value, f.name)) for f in type(value).__fields__}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    return value


class _PlantDefault:
    """A config field whose None reads as the plant's value (``attribute`` of its PlantSpec).

    The None is kept, not filled in when the config is made: ``yaml_load_typed`` sets ``plant`` on a
    config made for the default plant, and the field must then follow the new plant.
    """

    def __init__(self, attribute: str):
        self._attribute = attribute

    def __set_name__(self, owner, name):
        self._key = f"_{name}_given"

    def __get__(self, config, owner=None):
        if config is None:
            return None  # the dataclass field's default
        value = config.__dict__.get(self._key)
        if value is not None:
            return value
        try:
            return getattr(plant_spec(config.plant), self._attribute)
        except InvalidParameterError:  # an unknown plant: check() names it
            return None

    def __set__(self, config, value):
        config.__dict__[self._key] = value

    def given(self, config):
        """The value as given (None: the plant's)."""
        return config.__dict__.get(self._key)


def _given(config, name: str):
    """Field ``name`` of ``config`` as given: a :class:`_PlantDefault` field's None stays None."""
    for klass in type(config).__mro__:
        if name in klass.__dict__:
            descriptor = klass.__dict__[name]
            if isinstance(descriptor, _PlantDefault):
                return descriptor.given(config)
            break
    return getattr(config, name)


class Config:
    """Behaviour shared by the configs: :meth:`check`, equality by fields, a JSON-ready dict, pickling."""

    def check(self) -> None:
        """Checks every field as making the config does.

        Raises:
            InvalidParameterError: the first bad field, named.
        """
        dataclasses.replace(self)  # __init__ runs __post_init__'s checks on a copy

    def to_dict(self) -> dict:
        return _plain(self)

    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # mutable

    def __reduce__(self):  # SimulatorConfig does not pickle; its fields do
        state = {}
        for f in dataclasses.fields(self):
            value = _given(self, f.name)
            state[f.name] = _plain(value) if isinstance(value, SimulatorConfig) else value
        return (_from_dict, (type(self), state))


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


def _is_frozen(schema) -> bool:
    return dataclasses.is_dataclass(schema) and schema.__dataclass_params__.frozen


def _twin(schema):
    """A mutable dataclass with a frozen ``schema``'s fields, for ``yaml_load_typed`` to fill."""
    fields = []
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        kind = hints[f.name]
        default = {} if f.default is dataclasses.MISSING else {"default": f.default}
        if f.default_factory is not dataclasses.MISSING:
            default = {"default_factory": f.default_factory}
        if _is_frozen(kind):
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
        if _is_frozen(hints[f.name]) and value is not None:
            value = _freeze(hints[f.name], value)
        kwargs[f.name] = value
    return schema(**kwargs)


def load_config(schema, *, filename=None, data: Optional[str] = None):
    """Reads a ``schema`` config (e.g. :class:`SwingUpConfig`) from a YAML file or string, and checks it.

    Raises:
        InvalidParameterError: an unreadable file, an unknown key, a wrong type or a bad value.
    """
    return load_config_and_keys(schema, filename=filename, data=data)[0]


#: The largest config file read [bytes], and its longest line [characters]: a scenario is a few
#: hundred bytes; both are checked before anything is parsed, so a huge file costs no more than this.
MAX_CONFIG_BYTES = 1 * 2**20
MAX_CONFIG_LINE = 10_000
#: The most YAML nodes a config may expand to once its aliases are followed (a "billion laughs" file is
#: a few lines that expand to 10⁹ nodes).
MAX_CONFIG_NODES = 100_000


def _read_config_text(filename) -> str:
    path = Path(filename)
    if not path.exists():
        raise InvalidParameterError("config", f"config file {filename} does not exist.")
    if not path.is_file():
        raise InvalidParameterError("config", f"config file {filename} is {path_kind(path)}; a config is read from a regular file.")
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_CONFIG_BYTES + 1)  # never more than the limit, whatever the file claims
    except OSError as exc:
        raise InvalidParameterError("config", f"config file {filename} cannot be read: {exc.strerror or exc}.") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise InvalidParameterError(
            "config", f"config file {filename} is larger than {MAX_CONFIG_BYTES} bytes, the limit for a config.")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InvalidParameterError(
            "config", f"config file {filename} is not UTF-8 text (byte {exc.start}: {exc.reason}).") from None


def _check_yaml_text(text: str, source: str) -> None:
    """Before yaml_load_typed: the size and line length, then (composing, not constructing) duplicate
    keys and the size the aliases expand to."""
    import yaml

    if len(text) > MAX_CONFIG_BYTES:
        raise InvalidParameterError("config", f"config {source} is longer than {MAX_CONFIG_BYTES} characters.")
    for number, line in enumerate(text.splitlines(), start=1):
        if len(line) > MAX_CONFIG_LINE:
            raise InvalidParameterError(
                "config", f"config {source}: line {number} is {len(line)} characters long; the limit is "
                f"{MAX_CONFIG_LINE}.")
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        raise InvalidParameterError("config", f"config {source} is not valid YAML: {_one_line(exc)}") from None
    except RecursionError:
        raise InvalidParameterError("config", f"config {source} is nested too deeply.") from None
    if root is None:
        return
    sizes: dict = {}

    def size(node, path, depth) -> int:  # memoized on the node: an alias is counted, not walked again
        if depth > 100:
            raise InvalidParameterError("config", f"config {source}: {path or 'the top level'} is nested more "
                                        "than 100 levels deep.")
        known = sizes.get(id(node))
        if known is not None:
            return known
        total = 1
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key, value in node.value:
                if isinstance(key, yaml.ScalarNode) and key.value != "<<":
                    where = f"{path}.{key.value}" if path else key.value
                    if key.value in seen:
                        raise InvalidParameterError(
                            where, f"config {source}: {where} is given twice (lines {seen[key.value]} and "
                            f"{key.start_mark.line + 1}); give each field once.")
                    seen[key.value] = key.start_mark.line + 1
                else:
                    where = path
                total += size(key, where, depth + 1) + size(value, where, depth + 1)
        elif isinstance(node, yaml.SequenceNode):
            for k, item in enumerate(node.value):
                total += size(item, f"{path}[{k}]", depth + 1)
        sizes[id(node)] = total
        if total > MAX_CONFIG_NODES:
            raise InvalidParameterError(
                "config", f"config {source} expands to more than {MAX_CONFIG_NODES} values once its aliases "
                "are followed.")
        return total

    size(root, "", 0)


def _one_line(exc) -> str:
    return " ".join(str(exc).split())


_NONE = type(None)


def _expected(kind) -> tuple:
    """(what a YAML value of a field of type ``kind`` must be, as words; a test of a value)."""
    origin = typing.get_origin(kind)
    if origin is typing.Union:
        inner = [a for a in typing.get_args(kind) if a is not _NONE]
        words, test = _expected(inner[0])
        return f"{words} or null", (lambda v: v is None or test(v))
    if kind is bool:
        return "true or false", (lambda v: isinstance(v, bool))
    if kind is int:
        return "an integer", (lambda v: isinstance(v, int) and not isinstance(v, bool))
    if kind is float:  # Drake reads a float field's string as a float (YAML 1.1 reads 1.0e9 as a string)
        return "a number", (lambda v: (isinstance(v, (int, float)) and not isinstance(v, bool))
                            or (isinstance(v, str) and _number_text(v)))
    if kind is str:
        return "a string", (lambda v: isinstance(v, str))
    if origin is list:
        words, test = _expected(typing.get_args(kind)[0])
        return f"a list of {words.replace('a ', '', 1).replace('an ', '', 1)}s", (
            lambda v: isinstance(v, list) and all(test(x) for x in v))
    return None, None


def _number_text(text: str) -> bool:
    """Is ``text`` a plain decimal number (as ``float`` reads it, without ``_`` separators)?"""
    if "_" in text:
        return False
    try:
        float(text)
    except ValueError:
        return False
    return True


def _fields_of(kind) -> Optional[dict]:
    """{field: type} of a config dataclass or a Drake config struct; None for anything else."""
    if dataclasses.is_dataclass(kind):
        return typing.get_type_hints(kind)
    if hasattr(kind, "__fields__"):
        return {f.name: f.type for f in kind.__fields__}
    return None


def _shown(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _check_yaml_fields(schema, data, source: str, path: str = "") -> None:
    """Every key of ``data`` (as yaml_load gives it) a field of ``schema``, of the field's type; the
    first that is not is refused naming the field (its dotted path) and the file."""
    fields = _fields_of(schema)
    name = typing.cast(type, schema).__name__.lstrip("_").replace("Yaml", "")
    if not isinstance(data, dict):
        what = path or "the top level"
        raise InvalidParameterError(
            path or "config", f"config {source}: {what} must be a mapping of {name}'s fields, got {_shown(data)}.")
    for key, value in data.items():
        where = f"{path}.{key}" if path else str(key)
        if key not in fields:
            raise InvalidParameterError(
                where, f"config {source}: {name} has no field {key!r}"
                + (f" (at {path})" if path else "") + f"; its fields are {', '.join(fields)}.")
        kind = fields[key]
        if _fields_of(kind) is not None:
            _check_yaml_fields(kind, value, source, where)
            continue
        words, test = _expected(kind)
        if test is not None and not test(value):
            raise InvalidParameterError(where, f"config {source}: {where} must be {words}, got {_shown(value)}.")


def load_config_and_keys(schema, *, filename=None, data: Optional[str] = None):
    """:func:`load_config`, and the top-level keys the YAML sets (the fields it gives), from one read.

    Before anything is parsed the text is checked for size (:data:`MAX_CONFIG_BYTES`, read no further)
    and line length (:data:`MAX_CONFIG_LINE`); then a key given twice, an unknown key and a value of
    the wrong type are refused naming the field (``success.stay``) and the file.
    """
    if (filename is None) == (data is None):
        raise InvalidParameterError("filename", "give exactly one of filename and data.")
    if filename is not None:
        data = _read_config_text(filename)
    elif not isinstance(data, str):
        raise InvalidParameterError("data", f"data must be YAML text (a str), got {type(data).__name__}.")
    source = str(filename) if filename is not None else "<string>"
    _check_yaml_text(data, source)
    target = _twin(schema) if _is_frozen(schema) else schema
    try:
        top = yaml_load(data=data) if data.strip() else {}
    except Exception as exc:  # composed above, so rarely: a bad tag or scalar
        raise InvalidParameterError("config", f"config {source}: {_one_line(exc)}") from None
    if top is None:
        top = {}
    _check_yaml_fields(schema, top, source)
    try:
        loaded = yaml_load_typed(schema=target, data=data if data.strip() else "{}",
                                 allow_schema_with_no_yaml=True)
    except InvalidParameterError:
        raise
    except Exception as exc:  # yaml_load_typed raises RuntimeError/yaml errors with the key named
        message = str(exc).replace(target.__name__, schema.__name__).splitlines()[0]
        raise InvalidParameterError("config", f"config {source}: {message}") from None
    # yaml_load_typed set the fields after the config was made: remake it, which checks them.
    try:
        config = _freeze(schema, loaded) if target is not schema else dataclasses.replace(loaded)
    except InvalidParameterError as exc:
        if source in str(exc):
            raise
        raise InvalidParameterError(exc.parameter, f"config {source}: {exc}") from None
    return config, tuple(top)


# --- the configs -----------------------------------------------------------------------------------

@dataclass(eq=False)
class SuccessRegion(Config):
    """The swing-up region around the goal (the paper does not define it; this package does).

    Inside when every counted position's distance to the goal (wrapped for angles) is below ``angle``
    and every velocity below ``velocity``; for the acrobot |wrap(θ1 − π)|, |wrap(θ2)| < 0.3 rad and
    |θ̇1|, |θ̇2| < 1.5 rad/s. A run *stays* when it is inside at every tick of its last ``stay`` seconds.
    """

    angle: float = 0.3
    velocity: float = 1.5
    stay: float = 3.0

    def __post_init__(self):
        self.angle = check_positive("success.angle", self.angle)
        self.velocity = check_positive("success.velocity", self.velocity)
        self.stay = check_positive("success.stay", self.stay)

    def inside(self, x: np.ndarray, plant) -> np.ndarray:
        """Per row of x (…, nx): is the state inside the region around ``plant``'s goal? ``plant``: a
        :class:`~mosaic_drake.plants.base.PlantSpec` or a plant's name."""
        plant = plant_spec(plant)
        nq = plant.num_positions
        dx = wrap_angles(np.asarray(x) - plant.goal, plant.angle_indices)
        positions = list(range(nq)) if plant.success_positions is None else list(plant.success_positions)
        return np.all(np.abs(dx[..., positions]) < self.angle, axis=-1) & np.all(
            np.abs(dx[..., nq:2 * nq]) < self.velocity, axis=-1
        )


def check_simulator(simulator, dt: float, *, batched: bool = False, duration: Optional[float] = None) -> SimulatorConfig:
    """Checks a Drake ``SimulatorConfig`` for runs ticking every ``dt`` s (see the module docstring)
    and returns a copy of it; ``batched``: for the batched engine (fixed-step explicit schemes only).
    With ``duration``, a fixed step that would take more steps per run than the tick limit
    (``MOSAIC_DRAKE_MAX_TICKS``) is refused: such a run would not finish (1e-8 s is 10⁸ steps a second).

    Raises:
        InvalidParameterError: naming ``simulator`` or the bad field of it.
    """
    if not isinstance(simulator, SimulatorConfig):
        raise InvalidParameterError(
            "simulator", f"simulator must be a Drake SimulatorConfig, got {type(simulator).__name__}.")
    scheme = simulator.integration_scheme
    if scheme not in INTEGRATORS:
        extra = " (cenic needs a MultibodyPlant named 'plant')" if scheme == "cenic" else ""
        raise InvalidParameterError(
            "simulator.integration_scheme",
            f"simulator.integration_scheme must be one of {', '.join(INTEGRATORS)}, got {scheme!r}{extra}.")
    step = check_positive("simulator.max_step_size", simulator.max_step_size)
    check_positive("simulator.target_realtime_rate", simulator.target_realtime_rate, allow_zero=True)
    if simulator.start_time != 0.0:
        raise InvalidParameterError(
            "simulator.start_time", f"simulator.start_time must be 0 (the runs start at t = 0), got "
            f"{simulator.start_time!r}.")
    fixed = is_fixed_step(simulator)
    if batched and (not fixed or scheme not in EXPLICIT_INTEGRATORS):
        kind = "error-controlled" if not fixed else "implicit"
        raise InvalidParameterError(
            "simulator", f"With the batched engine, simulator must be a fixed-step explicit scheme "
            f"({', '.join(EXPLICIT_INTEGRATORS)}; use_error_control: false), got the {kind} {scheme}: the "
            "trials of a batch are one system, so error control would give them one step and an implicit "
            "scheme one Newton iteration, and a trial's result would depend on the others. The per-trial "
            "engine takes any simulator.")
    if fixed:
        steps = dt / step
        if step > dt or abs(steps - round(steps)) > 1e-9:
            raise InvalidParameterError(
                "simulator.max_step_size",
                f"simulator.max_step_size must divide the tick dt = {dt} into whole steps (fixed steps), "
                f"got {step}.")
        if duration is not None:
            steps_per_run = duration / step
            most = limit("max_ticks")
            if steps_per_run > most:
                raise InvalidParameterError(
                    "simulator.max_step_size",
                    f"simulator.max_step_size {step:g} s makes {steps_per_run:.3g} fixed steps in a run of "
                    f"{duration:g} s; at most {most} steps per run are allowed (MOSAIC_DRAKE_MAX_TICKS).")
    else:
        check_positive("simulator.accuracy", simulator.accuracy)
    return copy.deepcopy(simulator)  # not the caller's object


def _start(name: str, spec: PlantSpec, state) -> Optional[list[float]]:
    if state is None:
        return None
    x0 = check_finite_array(name, state, (spec.num_states,))
    if np.any(np.abs(x0) > STATE_RANGE):
        raise InvalidParameterError(
            name, f"{name} entries must lie within ±{STATE_RANGE:g} ({', '.join(spec.state_names)}), got "
            f"{x0.tolist()!r}.")
    return [float(v) for v in x0]


def check_region(success) -> SuccessRegion:
    """A checked copy of ``success`` (a :class:`SuccessRegion`); refused naming ``success`` otherwise."""
    return _region(success)


def _check_reading(config) -> None:
    """A config's error scale and wrap convention: names of ERROR_SCALES and WRAPS."""
    check_error_scale(config.error_scale)
    check_wrap(config.wrap)


def _region(success) -> SuccessRegion:
    if not isinstance(success, SuccessRegion):
        raise InvalidParameterError(
            "success", f"success must be a SuccessRegion, got {type(success).__name__}.")
    return dataclasses.replace(success)  # checked, and not the caller's object


@dataclass(eq=False)
class SwingUpConfig(Config):
    """One swing-up trial. The defaults are the paper's Fig. 5 run (R = 0.002, θ1 = π/6, noise on).

    Attributes:
        plant: a plant name from :data:`mosaic_drake.plants.PLANTS` (default the paper's acrobot).
        R: torque cost of Eq. 19 [1/(N·m)²], > 0; None: the plant's default (0.002 for the acrobot,
            the paper's), read as the plant's whenever ``R`` is read.
        sigma: responsibility width σ (Eq. 4), > 0.
        epsilon: brief-average time constant ε [s] (Eq. 7); 0 = off.
        dt: controller tick [s]; λ and u update every tick and u is held in between.
        duration: simulated time [s].
        initial_state: x0 (the plant's state order, e.g. θ1, θ2, θ̇1, θ̇2 for the acrobot), stored as
            a list of floats; None: the plant's default (θ1 = π/6 at rest).
        noise: add torque noise N(0, dt) per tick (Appendix 1).
        noise_std: its standard deviation [N·m] when not the paper's √dt; None: √dt.
        noise_source: where its standard normals come from: ``"drake"`` (Drake's ``RandomSource``, the
            default) or ``"numpy"`` (``numpy.random.default_rng(seed)``, the batched engine's draws for the
            same seed, so a noisy run can be compared with the batched engine's trial of that seed).
        seed: the noise seed (same seed, same run).
        torque_limit: optional |u| limit [N·m]; the paper has none.
        simulator: Drake's ``SimulatorConfig``: any of Drake's schemes, fixed step (a step dividing dt;
            the default, the paper's: runge_kutta3 with one step per tick) or error-controlled (see the
            module docstring). The paper's RK4 is not in Drake.
        success: the swing-up region.
        min_symbol_duration: the shortest run kept in the symbol sequence [s].
        error_scale: what the prediction errors measure, one of
            :data:`~mosaic_drake.core.tick.ERROR_SCALES` (the paper's ``"derivative"``: errors on ẋ).
        wrap: which angles the modules wrap, one of :data:`~mosaic_drake.core.modules.WRAPS` (``"all"``).
        noise_input: where the noise enters, one of :data:`~mosaic_drake.systems.noise.NOISE_INPUTS`:
            the torque (the paper's), or each velocity by an increment of std ``noise_std`` per tick,
            which the batched engine runs and a single run's diagram refuses.
    """

    plant: str = "acrobot"
    R: Optional[float] = _PlantDefault("default_R")
    sigma: float = 1.0
    epsilon: float = 0.0
    dt: float = PAPER_DT
    duration: float = 30.0
    initial_state: Optional[list[float]] = None
    noise: bool = True
    noise_std: Optional[float] = None
    noise_source: str = "drake"
    seed: int = 0
    torque_limit: Optional[float] = None
    simulator: SimulatorConfig = field(default_factory=default_simulator)
    success: SuccessRegion = field(default_factory=SuccessRegion)
    min_symbol_duration: float = 0.1
    error_scale: str = "derivative"
    wrap: str = "all"
    noise_input: str = "torque"

    def __post_init__(self):
        spec = plant_spec(self.plant)
        if _given(self, "R") is not None:
            self.R = check_cost("R", self.R)
        self.sigma = check_range("sigma", self.sigma, *SIGMA_RANGE)
        self.epsilon = check_range("epsilon", self.epsilon, *EPSILON_RANGE, unit=" s")
        self.dt = check_range("dt", self.dt, *DT_RANGE, unit=" s")
        _check_reading(self)
        self.duration = check_positive("duration", self.duration)
        if self.duration < self.dt:
            raise InvalidParameterError(
                "duration", f"duration must be at least one tick (dt = {self.dt}), got {self.duration}.")
        check_ticks("duration", self.duration, self.dt)
        _check_whole_ticks(self.duration, self.dt)
        self.initial_state = _start("initial_state", spec, self.initial_state)
        if not isinstance(self.noise, bool):
            raise InvalidParameterError("noise", f"noise must be true or false, got {self.noise!r}.")
        check_noise_input(self.noise_input)
        if self.noise_source not in NOISE_SOURCES:
            raise InvalidParameterError("noise_source", f"noise_source must be one of {', '.join(NOISE_SOURCES)}, "
                                                        f"got {self.noise_source!r}.")
        self.seed = check_seed("seed", self.seed)
        if self.torque_limit is not None:
            self.torque_limit = check_range("torque_limit", self.torque_limit, 1e-9, 1e9)
        if self.noise_std is not None:
            self.noise_std = check_range("noise_std", self.noise_std, 1e-12, 1e6)
        self.simulator = check_simulator(self.simulator, self.dt, duration=self.duration)
        self.success = _region(self.success)
        check_ticks("success.stay", self.success.stay, self.dt)
        self.min_symbol_duration = check_positive("min_symbol_duration", self.min_symbol_duration, allow_zero=True)

    def plant_spec(self) -> PlantSpec:
        """The plant's ``PlantSpec``, after :meth:`check` (the experiments call this on entry)."""
        self.check()
        return plant_spec(self.plant)

    def initial(self) -> np.ndarray:
        """x0: ``initial_state``, or the plant's default."""
        x0 = plant_spec(self.plant).default_initial_state if self.initial_state is None else self.initial_state
        return np.array(x0, dtype=float)

    @property
    def integrator(self) -> str:
        return self.simulator.integration_scheme


@dataclass(eq=False)
class ObserveConfig(Config):
    """How to observe: the observer's own modules (plant, torque cost ``R``), σ_obs, ε (Sec. 3.3.1).

    Attributes:
        plant: whose modules observe (and whose states the teacher holds).
        R: the observer's torque cost; None: the plant's default (read as the plant's).
        sigma: σ_obs of Eq. 8 (the paper's 2). epsilon: ε of Eq. 7 [s] (the paper's 0.02).
        dt: the tick [s]. min_symbol_duration: the shortest run kept in the symbols [s].
        error_scale, wrap: as :class:`SwingUpConfig`'s.
    """

    plant: str = "acrobot"
    R: Optional[float] = _PlantDefault("default_R")
    sigma: float = 2.0
    epsilon: float = 0.02
    dt: float = PAPER_DT
    min_symbol_duration: float = 0.1
    error_scale: str = "derivative"
    wrap: str = "all"

    def __post_init__(self):
        plant_spec(self.plant)
        if _given(self, "R") is not None:
            self.R = check_cost("R", self.R)
        self.sigma = check_range("sigma", self.sigma, *SIGMA_RANGE)
        self.epsilon = check_range("epsilon", self.epsilon, *EPSILON_RANGE, unit=" s")
        self.dt = check_range("dt", self.dt, *DT_RANGE, unit=" s")
        _check_reading(self)
        self.min_symbol_duration = check_positive("min_symbol_duration", self.min_symbol_duration, allow_zero=True)

    def plant_spec(self) -> PlantSpec:
        """The plant's ``PlantSpec``, after :meth:`check` (the experiments call this on entry)."""
        self.check()
        return plant_spec(self.plant)


@dataclass(eq=False)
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
            paper's) or ``"symbolic"`` (a belief that follows the recognized sequence).
        simulator: Drake's ``SimulatorConfig`` of every run (teacher and learners; default the paper's
            fixed-step runge_kutta3, one step per tick). The batched engine takes fixed-step explicit
            schemes only (see the module docstring); the per-trial engine any a
            :class:`SwingUpConfig` takes.
    """

    plant: str = "acrobot"
    R_values: list[float] = field(default_factory=lambda: list(PAPER_R_VALUES))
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
    simulator: SimulatorConfig = field(default_factory=default_simulator)

    def __post_init__(self):
        spec = plant_spec(self.plant)
        if self.engine not in ENGINES:
            raise InvalidParameterError("engine", f"engine must be one of {', '.join(ENGINES)}, got {self.engine!r}.")
        if self.engine == "batched" and spec.derivative is None:
            raise InvalidParameterError(
                "engine", f"the batched engine needs the {spec.name}'s vectorized derivative; it has none.")
        try:
            values = list(self.R_values)
        except TypeError:
            raise InvalidParameterError("R_values", f"R_values must be a list of numbers, got {self.R_values!r}.") from None
        if not values:
            raise InvalidParameterError("R_values", "R_values must hold at least one R.")
        values = [check_cost("R_values", R) for R in values]
        if len(set(values)) != len(values):
            raise InvalidParameterError("R_values", f"R_values must be distinct, got {values!r}.")
        self.R_values = values
        self.trials = check_int(
            "trials", self.trials, minimum=1, maximum=max(1, limit("max_trials") // (2 * len(values))))
        self.teacher_candidates = check_int("teacher_candidates", self.teacher_candidates, minimum=1,
                                            maximum=MAX_TEACHER_CANDIDATES)
        self.seed = check_seed("seed", self.seed)
        check_seed("seed + trials", self.seed + self.trials - 1)
        self.workers = check_int("workers", self.workers, minimum=0, maximum=max_workers())
        self.batch_size = check_int("batch_size", self.batch_size, minimum=0, maximum=100_000)
        prior_spec(self.prior)
        self.learner_initial_state = _start("learner_initial_state", spec, self.learner_initial_state)
        self.teacher_initial_state = _start("teacher_initial_state", spec, self.teacher_initial_state)
        self.duration = check_positive("duration", self.duration)
        check_ticks("duration", self.duration, PAPER_DT)
        _check_whole_ticks(self.duration, PAPER_DT)
        if self.teacher_R is not None:
            self.teacher_R = check_cost("teacher_R", self.teacher_R)
        self.sigma_obs = check_range("sigma_obs", self.sigma_obs, *SIGMA_RANGE)
        self.epsilon_obs = check_range("epsilon_obs", self.epsilon_obs, *EPSILON_RANGE, unit=" s")
        self.simulator = check_simulator(self.simulator, PAPER_DT, batched=self.engine == "batched",
                                         duration=self.duration)

    def plant_spec(self) -> PlantSpec:
        """The plant's ``PlantSpec``, after :meth:`check` (the experiments call this on entry)."""
        self.check()
        return plant_spec(self.plant)

    def learner_state(self) -> tuple[float, ...]:
        if self.learner_initial_state is not None:
            return tuple(self.learner_initial_state)
        return plant_spec(self.plant).learner_initial_state

    def teacher(self) -> "SwingUpConfig":
        """The teacher candidates' config (its seed is set per candidate), after :meth:`check`."""
        spec = self.plant_spec()
        R = spec.teacher_R if self.teacher_R is None else self.teacher_R
        return SwingUpConfig(plant=self.plant, R=R, duration=self.duration,
                             initial_state=self.teacher_initial_state, simulator=self.simulator)

    def learner(self, R: float) -> SwingUpConfig:
        return SwingUpConfig(plant=self.plant, R=R, duration=self.duration,
                             initial_state=self.learner_state(), simulator=self.simulator)

    def observer(self, R: float) -> ObserveConfig:
        return ObserveConfig(plant=self.plant, R=R, sigma=self.sigma_obs, epsilon=self.epsilon_obs)


def config_json(config: Config) -> str:
    return json.dumps(config.to_dict(), sort_keys=True)
