"""The reproduction study: the paper's claims scored under every reading of what it leaves unstated.

The paper fixes R, σ = 1, σ_obs = 2, ε = 0.02 for observation and the 30 s limit, but not the torque
limit, the averaging in control, how the λ ↔ u loop is broken, the integrator, the success region, or
which teacher run is imitated. A *reading* fixes all of them (:class:`Reading`); :func:`run_study`
runs, per reading, the cells of trials the registered claims declare (:mod:`.claims`; the paper's are
in :mod:`.paper_claims`: the Fig. 8 grid, 7 R × with/without imitation, Fig. 6's runs from θ1 = π/6
and Fig. 7's from π/12) on the batched engine, each cell once, and scores each claim on them, with
Wilson 95 % intervals. A new claim is one declaration (:func:`~.claims.register_claim`).

Each finished reading is stored as its own JSON file under ``OUT/readings/`` at once, named by a
digest of the reading and the study's settings, so a rerun reuses it and a study stopped part-way
resumes where it stopped, with identical results (every trial's noise comes from its own seed).

A study holds the lock of its folder while it runs (a second study on it is refused, naming this one's
PID). A reading whose work is lost (its worker process killed, the Dask scheduler gone) is run again
where it can be (:func:`~mosaic_drake.experiments.pool.run_tasks`); one that still did not run is not a
result: the study raises :class:`~mosaic_drake.core.errors.IncompleteRunError` after storing the others,
and a rerun runs only the missing readings.
"""

import contextlib
import functools
import hashlib
import importlib.metadata
import itertools
import json
import math
import os
import types
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..core.errors import (MAX_SEED, STATE_RANGE, IncompleteRunError, InvalidParameterError, MosaicError,
                           check_int, check_positive, check_seed, check_ticks, limit)
from ..core.modules import check_wrap, with_wrap
from ..core.tick import check_error_scale
from ..storage.files import atomic_write, output_lock
from ..storage.teacher import Teacher
from ..plants import plant_spec
from ..systems.batched import BatchTrial
from .batch import BatchResult, run_batch
from . import paper_claims  # noqa: F401  (registers the paper's claims)
from .claims import PAPER_SENTENCES, REGISTRY, Evidence, claim_ids, claim_text
from .config import (MAX_TEACHER_CANDIDATES, PAPER_DT, ObserveConfig, SuccessRegion, SwingUpConfig,
                     default_simulator)
from .observe import observe_batched
from .pool import check_scheduler_address, cluster, run_tasks
from .priors import batch_priors, prior_spec
from .teachers import select_teacher

TIGHT = SuccessRegion(angle=0.15, velocity=0.75)


#: The torque noise's standard deviation per tick [N·m] by name, as a function of dt: the paper's
#: "N(0, dt)" read as variance dt (``sqrt_dt``, the package's default), as standard deviation dt
#: (``dt``), one N·m (``unit``), or none.
NOISES = {"sqrt_dt": math.sqrt, "dt": lambda dt: dt, "unit": lambda dt: 1.0, "white": lambda dt: 1.0 / math.sqrt(dt),
          "velocity": math.sqrt, "none": lambda dt: 0.0}


@dataclass(frozen=True)
class Reading:
    """One reading of the paper's unstated parameters (the config's own field names where there is one).

    ``learner_start`` and ``teacher_start``: θ1 [rad] (the first state entry, the others at rest) of the
    learners whose cells name no start (the Fig. 8 grid's) and of the teachers; None: the plant's
    imitation start and default start (for the acrobot π/12 and π/6). ``noise``: a name of
    :data:`NOISES`, the torque noise's standard deviation per tick: √dt (the paper's N(0, dt)), dt,
    1 N·m, or 1/√dt (unit white noise averaged over the tick); or ``"velocity"``, no torque noise but an
    increment of std √dt of each velocity per tick (a unit Wiener increment; the batched engine's only,
    so a single run under it, as the mechanism figures draw, is refused). ``error_scale``: what the prediction
    errors measure (:data:`~mosaic_drake.core.tick.ERROR_SCALES`), for the learners, the teachers and
    the observer alike; ``wrap``: which angles the modules wrap (:data:`~mosaic_drake.core.modules.WRAPS`)."""

    torque_limit: Optional[float] = None
    epsilon: float = 0.0
    sigma: float = 1.0
    loop_break: str = "midpoint"
    integrator: str = "runge_kutta3"
    success: str = "default"
    teacher: str = "first"
    learner_start: Optional[float] = None
    teacher_start: Optional[float] = None
    noise: str = "sqrt_dt"
    error_scale: str = "derivative"
    wrap: str = "all"

    def __post_init__(self):
        for name in ("learner_start", "teacher_start"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value)
                                          and abs(value) <= STATE_RANGE):
                raise InvalidParameterError(name, f"{name} must be None or an angle within ±{STATE_RANGE:g} "
                                                  f"rad, got {value!r}.")
        if self.noise not in NOISES:
            raise InvalidParameterError("noise", f"noise must be one of {', '.join(NOISES)}, got {self.noise!r}.")
        check_error_scale(self.error_scale)
        check_wrap(self.wrap)

    def region(self) -> SuccessRegion:
        return TIGHT if self.success == "tight" else SuccessRegion()

    @property
    def noise_input(self) -> str:
        """Where the reading's noise enters (:data:`~mosaic_drake.systems.noise.NOISE_INPUTS`)."""
        return "velocity" if self.noise == "velocity" else "torque"

    def noise_std(self, dt: float) -> float:
        """The torque noise's standard deviation per tick [N·m]."""
        return float(NOISES[self.noise](dt))

    def start(self, base, theta1: Optional[float]) -> tuple:
        """``base`` (a plant's start) with its first entry set to ``theta1`` (None: ``base`` itself)."""
        base = tuple(float(v) for v in base)
        return base if theta1 is None else (float(theta1),) + base[1:]


#: The paper read literally: no torque limit, no averaging in control, σ = 1, today's loop break.
LITERAL = Reading()

GRID_VALUES = {
    "torque_limit": (None, 200.0, 100.0, 50.0, 40.0),
    "epsilon": (0.0, 0.01, 0.02),
    "sigma": (0.5, 1.0, 2.0),
    "loop_break": ("midpoint", "exact"),
    "integrator": ("runge_kutta3", "runge_kutta5"),
    "success": ("default", "tight"),
    "teacher": ("first", "median"),
}


def grid(name: str) -> list[Reading]:
    """``"quick"``: the literal reading and one change of each unstated parameter at a time (11
    readings); ``"full"``: every combination (720)."""
    if name == "full":
        keys = list(GRID_VALUES)
        return [Reading(**dict(zip(keys, values))) for values in itertools.product(*GRID_VALUES.values())]
    if name == "quick":
        readings = [LITERAL]
        for key, value in (("torque_limit", 50.0), ("torque_limit", 200.0), ("epsilon", 0.02),
                           ("sigma", 0.5), ("sigma", 2.0), ("loop_break", "exact"),
                           ("integrator", "runge_kutta5"), ("success", "tight"), ("teacher", "median")):
            readings.append(replace(LITERAL, **{key: value}))
        readings.append(replace(LITERAL, torque_limit=50.0, epsilon=0.02))
        return readings
    raise InvalidParameterError("grid", f"grid must be 'quick' or 'full', got {name!r}.")


@dataclass(frozen=True)
class StudySettings:
    """How many trials per cell and from which seeds; the teacher candidates."""

    trials: int = 30
    seed: int = 0
    candidates: int = 10
    duration: float = 30.0
    prior: str = "time"
    plant: str = "acrobot"

    def __post_init__(self):
        prior_spec(self.prior)
        plant_spec(self.plant)
        check_int("trials", self.trials, minimum=1, maximum=max(1, limit("max_trials") // 20))
        check_seed("seed", self.seed)
        last = self.seed + self.trials - 1
        if last > MAX_SEED:
            raise InvalidParameterError(
                "seed", f"seed + trials - 1 must be <= {MAX_SEED} (trial j uses noise seed seed + j), got "
                f"{self.seed} + {self.trials} - 1 = {last}; lower seed or trials.")
        check_int("candidates", self.candidates, minimum=1, maximum=MAX_TEACHER_CANDIDATES)
        check_positive("duration", self.duration)
        check_ticks("duration", self.duration, PAPER_DT)


def _trial(modules, x0, seed, reading: Reading, **prior) -> BatchTrial:
    """A trial; ``prior``: its prior's fields (``prior=`` a table's index or ``schedule=``), none alone."""
    return BatchTrial(modules=modules, x0=x0, seed=seed, sigma=reading.sigma, epsilon=reading.epsilon,
                      torque_limit=reading.torque_limit, noise_std=reading.noise_std(PAPER_DT),
                      error_scale=reading.error_scale, noise_input=reading.noise_input, **prior)


def _batch(trials, tables, reading: Reading, settings: StudySettings, **kw) -> list[BatchResult]:
    return run_batch(trials, tables, plant=settings.plant, success=reading.region(), duration=settings.duration,
                     simulator=default_simulator(scheme=reading.integrator), loop_break=reading.loop_break, **kw)


def swingup_config(reading: Reading, settings: StudySettings, R: float, initial_state=None) -> SwingUpConfig:
    """A single swing-up under the reading: torque cost R from ``initial_state`` (None: the reading's
    teacher start), as the teacher candidates run it."""
    spec = plant_spec(settings.plant)
    if initial_state is None:
        initial_state = reading.start(spec.default_initial_state, reading.teacher_start)
    return SwingUpConfig(plant=settings.plant, R=R, sigma=reading.sigma, epsilon=reading.epsilon,
                         torque_limit=reading.torque_limit, duration=settings.duration,
                         initial_state=[float(v) for v in initial_state],
                         noise=reading.noise != "none",
                         noise_std=reading.noise_std(PAPER_DT) if reading.noise != "none" else None,
                         simulator=default_simulator(scheme=reading.integrator), success=reading.region(),
                         error_scale=reading.error_scale, wrap=reading.wrap, noise_input=reading.noise_input)


def _teacher(reading: Reading, settings: StudySettings, modules, R: float) -> tuple[Teacher, dict]:
    """The torque-cost-R teacher under the reading: :func:`~mosaic_drake.experiments.teachers.select_teacher`
    over seeds 10000 to 10000 + ``candidates`` − 1 on the batched engine, by the reading's rule (the
    first good candidate, or the median one); the others are named in the info's ``skipped``."""
    choice = select_teacher(swingup_config(reading, settings, R), [10_000 + s for s in range(settings.candidates)],
                            engine="batched", rule=reading.teacher, modules=modules[R],
                            loop_break=reading.loop_break, hint=f"under {reading}")
    return choice.teacher, {"R": R, "seed": choice.seed, "time_to_goal": choice.time_to_goal,
                            "successful_candidates": choice.successful, "skipped": choice.skipped}


def run_reading(reading: Reading, settings: StudySettings, claims=None) -> dict:
    """One reading: the cells the claims declare, each run once on one batch, and every claim scored on
    them (a JSON-ready dict). ``claims``: the claims to score, default every registered one
    (:data:`~mosaic_drake.experiments.claims.REGISTRY`), in their order."""
    spec = plant_spec(settings.plant)
    if claims is None:
        claims = [claim for claim in REGISTRY.values() if claim.applies_to(spec.name)]
        if not claims:
            raise InvalidParameterError("plant", f"no registered claim is the {spec.name}'s or any "
                                                 "plant's; register one (experiments.claims.register_claim).")
    claims = list(claims)
    learner_start = reading.start(spec.learner_initial_state, reading.learner_start)
    resolve = lambda cell: cell.on(spec, learner_start)  # noqa: E731
    cells = list(dict.fromkeys(resolve(cell) for claim in claims for cell in claim.cells))  # each once, in order
    imitated = sorted({(cell.teacher_R, cell.R) for cell in cells if cell.imitation})
    costs = sorted({cell.R for cell in cells} | {teacher_R for teacher_R, _ in imitated})
    modules = {R: with_wrap(spec.modules(R), reading.wrap) for R in costs}
    try:
        teachers = {R: _teacher(reading, settings, modules, R) for R in sorted({t for t, _ in imitated})}
    except MosaicError as exc:  # no teacher under this reading: no claim can hold, and the result says why
        scored = [{"id": c.id, "holds": False, "scored": c.scored, "margin": 0.0} for c in claims]
        return {"params": _params(reading), "claims": scored, "score": 0, "error": str(exc), "teachers": {},
                "cells": {}}
    prior = prior_spec(settings.prior)
    observations = {(teacher_R, R): observe_batched(teachers[teacher_R][0], modules=modules[R],
                                                    config=ObserveConfig(plant=settings.plant, R=R,
                                                                        error_scale=reading.error_scale,
                                                                        wrap=reading.wrap))
                    for teacher_R, R in imitated}
    forms = {pair: prior.batch(prior.payload(observation, dt=PAPER_DT, min_symbol_duration=0.1))
             for pair, observation in observations.items()}
    tables, fields = batch_priors(forms)
    seeds = [settings.seed + j for j in range(settings.trials)]
    trials = []
    for cell in cells:
        prior_fields = fields[(cell.teacher_R, cell.R)] if cell.imitation else {}
        trials += [_trial(modules[cell.R], cell.start, s, reading, **prior_fields) for s in seeds]
    results = _batch(trials, tables, reading, settings, symbols=True)
    evidence = Evidence({cell: results[k * len(seeds):(k + 1) * len(seeds)] for k, cell in enumerate(cells)},
                        {R: teacher for R, (teacher, _) in teachers.items()}, settings.trials, resolve)
    scored = []
    for claim in claims:
        numbers = dict(claim.score(evidence))
        holds, claimed = bool(numbers.pop("holds")), numbers.pop("margin", 0.0)
        # How close it came (1 when it holds; below 1 when not, whatever the claim said): the search's
        # tie-break between readings of one score.
        margin = 1.0 if holds else min(0.99, max(0.0, float(claimed)))
        scored.append({"id": claim.id, "holds": holds, "scored": claim.scored, "margin": round(margin, 6), **numbers})
    return {"params": _params(reading), "claims": scored, "score": sum(c["holds"] for c in scored if c["scored"]),
            "teachers": {f"{R:g}": info for R, (_, info) in teachers.items()},
            "cells": {cell.label(): evidence.rate(cell) for cell in cells},
            "one_hot": {f"{teacher_R:g} by {R:g}": one_hot_share(observation.lam)
                        for (teacher_R, R), observation in observations.items()}}


#: λ counts as one-hot in a tick when its largest entry exceeds this.
ONE_HOT = 0.99


def one_hot_share(lam) -> float:
    """The share of ticks in which λ (ticks, n) is one-hot: its largest entry above :data:`ONE_HOT`."""
    return round(float(np.mean(np.max(np.asarray(lam), axis=1) > ONE_HOT)), 6)


def _params(reading: Reading) -> dict:
    return asdict(reading)


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """The version of the code that computes a reading: the package's version and a digest of its
    source files, so a reading stored by other code is run again, never mixed with this code's."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for source in sorted(root.rglob("*.py")):
        digest.update(source.relative_to(root).as_posix().encode() + b"\0")
        digest.update(source.read_bytes() + b"\0")
    try:
        version = importlib.metadata.version("mosaic_drake")
    except importlib.metadata.PackageNotFoundError:  # run from a source tree that is not installed
        version = "unknown"
    return f"{version}+{digest.hexdigest()[:12]}"


def claims_fingerprint() -> list:
    """What the registered claims are, for :func:`reading_key`: each one's id, cells, whether it is
    scored and its score function (name and compiled code), so a claim registered, changed or removed
    outside the package (a user's file, a test) makes a stored reading stale."""
    def compiled(body, digest) -> None:  # nested code objects by their own bytes, not their repr's address
        digest.update(body.co_code + repr(body.co_names).encode())
        for constant in body.co_consts:
            if isinstance(constant, types.CodeType):
                compiled(constant, digest)
            else:
                digest.update(repr(constant).encode())

    def code(function) -> str:
        digest = hashlib.sha256()
        if isinstance(getattr(function, "__code__", None), types.CodeType):
            compiled(function.__code__, digest)
        for cell in getattr(function, "__closure__", None) or ():  # e.g. the R a closure was made for
            value = cell.cell_contents
            simple = isinstance(value, (bool, int, float, str, tuple, type(None)))
            digest.update((repr(value) if simple else type(value).__qualname__).encode())
        name = f"{getattr(function, '__module__', '?')}.{getattr(function, '__qualname__', repr(function))}"
        return f"{name}:{digest.hexdigest()[:12]}"

    return [[c.id, [cell.label() for cell in c.cells], c.scored, code(c.score)] for c in REGISTRY.values()]


def reading_key(reading: Reading, settings: StudySettings) -> str:
    """The name of a reading's stored file: a digest of the reading, the settings, :func:`code_version`
    and the registered claims (:func:`claims_fingerprint`)."""
    text = json.dumps({"reading": asdict(reading), "settings": asdict(settings), "code": code_version(),
                       "claims": claims_fingerprint()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


#: The largest stored reading read back [bytes]; one is a few kB.
MAX_STORED_BYTES = 16 * 2**20


class StoredReadingWarning(UserWarning):
    """A stored reading could not be used (it does not parse, or it is another reading's or another
    code version's); it is run again."""


def _digest(result: dict) -> str:
    return hashlib.sha256(json.dumps(result, sort_keys=True, separators=(",", ":"), allow_nan=False)
                          .encode()).hexdigest()


def _stored_text(reading: Reading, settings: StudySettings, result: dict) -> str:
    """What a finished reading is stored as: the result with its key, code version and digest."""
    return json.dumps({"key": reading_key(reading, settings), "code": code_version(),
                       "reading": asdict(reading), "settings": asdict(settings),
                       "digest": _digest(result), "result": result}, indent=1, allow_nan=False)


def _load_stored(path: Path, reading: Reading, settings: StudySettings) -> tuple[Optional[dict], str]:
    """(the stored result of ``reading`` at ``path``, "") when the file is that reading's, whole and
    written by this code; else (None, why not)."""
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_STORED_BYTES + 1)
    except OSError as exc:
        return None, f"cannot be read ({exc.strerror or exc})"
    if len(raw) > MAX_STORED_BYTES:
        return None, f"is larger than {MAX_STORED_BYTES} bytes"
    if not raw.strip():
        return None, "is empty"
    try:
        stored = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        return None, "is not text"
    except (ValueError, RecursionError):
        return None, "does not parse as JSON (truncated?)"
    if not isinstance(stored, dict) or not {"key", "code", "digest", "result"} <= set(stored):
        return None, "is not a stored reading of this version's format"
    if stored["code"] != code_version():
        return None, f"was computed by other code ({stored['code']!r})"
    if stored["key"] != path.stem or stored.get("reading") != asdict(reading) \
            or stored.get("settings") != asdict(settings):
        return None, f"holds another reading (key {str(stored['key'])[:16]!r}, not {path.stem!r})"
    result = stored["result"]
    try:
        whole = _digest(result) == stored["digest"]
    except (TypeError, ValueError):
        whole = False
    if not whole or not isinstance(result, dict) or result.get("params") != asdict(reading) \
            or not isinstance(result.get("score"), int) or not isinstance(result.get("claims"), list):
        return None, "does not match its digest (changed or damaged)"
    return result, ""


def _task(args):
    reading, settings = args
    return reading, run_reading(reading, settings)


def run_study(
    readings: list[Reading],
    settings: StudySettings,
    out_dir,
    *,
    workers: int = 0,
    scheduler: Optional[str] = None,
    progress: Optional[Callable[[int, int], None]] = None,
    notice: Optional[Callable[[str], None]] = None,
) -> dict:
    """Runs (or reuses) every reading, storing each as it finishes; returns the study as a dict.

    Every registered claim is scored (:data:`~mosaic_drake.experiments.claims.REGISTRY`): local workers
    are forked and see a claim registered in the calling process; on a Dask cluster, register it in a
    module the workers import. A reading is stored under ``OUT/readings/`` by :func:`reading_key` (a
    digest of the reading, the settings, :func:`code_version` and the registered claims), with that key, the code version and a digest of the result in
    the file. A stored file is reused only when it parses and all of these match; any other (truncated,
    empty, binary, another reading's, another version's) is set aside as ``<name>.rejected`` and the
    reading is run again, said so through ``notice(message)`` (default: a
    :class:`StoredReadingWarning`). The study then equals a clean run's.

    ``out_dir`` is locked while it runs (:func:`~mosaic_drake.storage.files.output_lock`). ``scheduler``: a
    Dask scheduler's address, checked and connected to before any work (see
    :func:`~mosaic_drake.experiments.pool.cluster`).

    Raises:
        IncompleteRunError: some readings were lost and could not be run again (the others are stored;
            a rerun runs only the missing ones).
        InvalidParameterError: a bad argument, or the output folder in use by another run; a worker's
            refusal, as itself.
    """
    if scheduler is not None:
        scheduler = check_scheduler_address(scheduler)
    with output_lock(out_dir, "out_dir"):
        store = Path(out_dir) / "readings"
        store.mkdir(parents=True, exist_ok=True)
        done, todo = {}, []
        for reading in readings:
            path = store / f"{reading_key(reading, settings)}.json"
            if os.path.lexists(path):
                result, why = _load_stored(path, reading, settings) if path.is_file() else (None, "is not a file")
                if result is not None:
                    done[reading] = result
                    continue
                aside = path.with_name(path.name + ".rejected")
                with contextlib.suppress(OSError):
                    if not os.path.isdir(aside):
                        os.replace(path, aside)
                message = (f"stored reading {path} {why}; it is run again"
                           + (f" (the file is kept as {aside.name})" if os.path.lexists(aside) else "") + ".")
                if notice is not None:
                    notice(message)
                else:
                    warnings.warn(message, StoredReadingWarning, stacklevel=2)
            todo.append(reading)

        def finished(task, value):
            reading, result = value
            text = _stored_text(reading, settings, result)
            atomic_write(store / f"{reading_key(reading, settings)}.json", text)
            done[reading] = json.loads(text)["result"]  # as a rerun reads it back
            if progress is not None:
                progress(len(done), len(readings))

        lost = []
        tasks = [(reading, settings) for reading in todo]
        workers = workers or os.cpu_count() or 1
        if len(tasks) <= 1:
            workers = 1
        with (cluster(scheduler) if scheduler is not None else _no_cluster()) as client:
            run_tasks(tasks, _task, workers=workers, client=client, on_done=finished,
                      on_lost=lambda task, reason: lost.append(reason))
        if lost:
            raise IncompleteRunError("readings", len(lost), len(readings), lost)
        results = [done[r] for r in readings]
        best = max(results, key=lambda r: (r["score"], -readings.index(Reading(**r["params"]))))
        return {"settings": asdict(settings), "readings": results, "best": best}


@contextlib.contextmanager
def _no_cluster():
    yield None


def report_markdown(study: dict) -> str:
    """The table of readings × claims, the best reading, and what no reading reproduces (the claims the
    study's readings scored, whatever is registered now)."""
    ids, loose_ids = claim_ids(study["readings"]), claim_ids(study["readings"], scored=False)
    head = "| reading | " + " | ".join(ids) + " | score |\n|" + "---|" * (len(ids) + 2) + "\n"
    rows = []
    for r in study["readings"]:
        p = r["params"]
        name = ", ".join(f"{k}={v}" for k, v in p.items() if v != getattr(LITERAL, k)) or "literal"
        marks = {c["id"]: ("✓" if c["holds"] else "✗") for c in r["claims"]}
        rows.append(f"| {name} | " + " | ".join(marks.get(i, "–") for i in ids) + f" | {r['score']}/{len(ids)} |")
    never = [i for i in ids if not any(c["holds"] for r in study["readings"] for c in r["claims"] if c["id"] == i)]
    best = study["best"]["params"]
    lines = ["# Reproduction study", "", f"{study['settings']['trials']} trials per cell (every verdict rests on "
             "that many trials per cell it names); claims:", ""]
    lines += [f"- `{i}`: {claim_text(i)}" + (f"\n  The paper: \"{PAPER_SENTENCES[i]}\"" if i in PAPER_SENTENCES else "")
              for i in ids]
    lines += ["", head + "\n".join(rows), "", f"Best reading: {best} (score {study['best']['score']}).", ""]
    lines.append("No reading reproduces: " + (", ".join(f"`{i}`" for i in never) if never else "(none)") + ".")
    if loose_ids:
        loose = [(i, sum(c["holds"] for r in study["readings"] for c in r["claims"] if c["id"] == i))
                 for i in loose_ids]
        lines += ["", "The looser readings, not scored (readings where each holds):", ""]
        lines += [f"- `{i}` ({claim_text(i)}): {n} of {len(study['readings'])}" for i, n in loose]
    return "\n".join(lines) + "\n"


def figure_study(study: dict) -> "Figure":
    """Which claims hold under which reading: a readings × claims grid."""
    ids = claim_ids(study["readings"])
    grid_ = np.array([[next((c["holds"] for c in r["claims"] if c["id"] == i), False) for i in ids]
                      for r in study["readings"]], dtype=float)
    from matplotlib.figure import Figure  # Matplotlib only when a figure is drawn

    fig = Figure(figsize=(9, 0.35 * len(study["readings"]) + 2))
    ax = fig.subplots()
    ax.imshow(grid_, cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
    ax.set_xticks(range(len(ids)), ids, rotation=30, ha="right", fontsize=8)
    names = [", ".join(f"{k}={v}" for k, v in r["params"].items() if v != getattr(LITERAL, k)) or "literal"
             for r in study["readings"]]
    ax.set_yticks(range(len(names)), names, fontsize=7)
    ax.set_title("claims that hold (green) per reading")
    fig.tight_layout()
    return fig
