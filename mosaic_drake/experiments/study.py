"""The reproduction study: the paper's claims scored under every reading of what it leaves unstated.

The paper fixes R, σ = 1, σ_obs = 2, ε = 0.02 for observation and the 30 s limit, but not the torque
limit, the averaging in control, how the λ ↔ u loop is broken, the integrator, the success region, or
which teacher run is imitated. A *reading* fixes all of them (:class:`Reading`); :func:`run_study`
runs, per reading, the Fig. 8 grid (7 R × with/without imitation), Fig. 6's runs (R = 0.0009, 0.001,
0.002 from θ1 = π/6) and Fig. 7's (R = 0.002 from π/12, with and without imitating the π/6 teacher) on
the batched engine, and scores each claim (:data:`CLAIMS`) with Wilson 95 % intervals.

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
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..core.errors import (MAX_SEED, IncompleteRunError, InvalidParameterError, MosaicError, check_int,
                           check_positive, check_seed, check_ticks, limit)
from ..io.files import atomic_write, output_lock
from ..io.teacher import Teacher
from ..plants import plant_spec
from ..systems.batched import BatchTrial
from .batch import BatchResult, run_batch
from ..core.symbolic import symbolic_schedule
from .config import MAX_TEACHER_CANDIDATES, PAPER_R_VALUES, PRIORS, ObserveConfig, SuccessRegion, default_simulator
from .observe import observe
from .pool import check_scheduler_address, cluster, run_tasks
from .sweep import summarize

#: The claims of Sec. 3.2.2 and 3.3.2, by id: what each checks (the paper's sentence is in
#: :data:`PAPER_SENTENCES`). The ``-loose`` ones are the earlier, looser readings of three of them, kept
#: beside the strict ones; they do not count in a reading's score.
CLAIMS = {
    "fails-alone-0.01": "no success without imitation at R = 0.01",
    "fails-alone-0.005": "no success without imitation at R = 0.005",
    "imitation-rescues": "with imitation, R = 0.005 and 0.01 succeed (rate ≥ 0.5 at both)",
    "imitation-raises-rate": "at every other R where the rate alone is below 1, imitation raises it "
                             "significantly (one-sided two-proportion z > 1.645; at least one such R)",
    "imitation-faster": "mean time to goal shorter with imitation at every R but 0.0001 (the paper's exception)",
    "fig7-no-rotation": "the teacher does not turn link 2 a full turn; most of Fig. 7's imitating learners "
                        "(R = 0.002 from π/12) reach the goal without a full turn; most alone reach it after one",
    "fig6-pumping": "at R = 0.0009, 0.001, 0.002 from π/6, most runs alternate the postures of modules 1 "
                    "and 2 before the first 3: only 1s and 2s before it, starting 1-2, at least two 2s",
}

#: The looser readings, reported beside the strict claims and not scored.
LOOSE_CLAIMS = {
    "imitation-raises-rate-loose": "at every R the rate with imitation is not significantly below the rate alone",
    "fig7-no-rotation-loose": "most imitating Fig. 7 learners do not turn link 2 a full turn; most alone do",
    "fig6-pumping-loose": "at R = 0.0009, 0.001, 0.002, most runs have a 2 anywhere before the first 3",
}

#: The paper's own sentences behind the three claims it states most loosely (Sec. 3.2.2, 3.3.1, 3.3.2).
PAPER_SENTENCES = {
    "fig6-pumping": "a posture in which the upper body and foot are raised (θ1 = 0, θ2 = 0) and a posture in "
                    "which only the foot is lifted (θ1 = 0, θ2 = π) are alternated several times with R = "
                    "0.0009, 0.001, and then a posture in which only the upper body is lifted (θ1 = π, θ2 = π) "
                    "is implemented; the transition is 1-2-1-2-1-3-4-… (and 1-2-1-2-1-2-1-3-4-1-3-4 at R = 0.002)",
    "imitation-raises-rate": "The success rate rises for any other parameter, meaning that imitation can "
                             "provide more robust swing-up.",
    "fig7-no-rotation": "When started from an initial value of θ1 = π/12 without using imitation, link 2 "
                        "slowly decreased its speed while rotating and came to rest at the inversion point "
                        "after link 1 swung up. When observing and imitating the movement pattern …, link 2 "
                        "came to rest at the inversion point without rotating after link 1 swung up.",
}


def pumps_before_swinging_up(symbols: str) -> bool:
    """Fig. 6's pumping as the paper describes it: a 3 comes, and before the first 3 there are only 1s
    and 2s, starting 1-2, with at least two 2s (the two postures "alternated several times").
    ``1-2-1-2-1-3-4`` pumps; ``1-4-2-4-3`` (module 4, upright, acting at the bottom) does not."""
    tokens = symbols.split("-") if symbols else []
    if "3" not in tokens:
        return False
    before = tokens[:tokens.index("3")]
    return before[:2] == ["1", "2"] and set(before) <= {"1", "2"} and before.count("2") >= 2


def has_a_2_before_the_first_3(symbols: str) -> bool:
    """The looser reading of Fig. 6's pumping: any 2 before the first 3 (or anywhere without a 3)."""
    tokens = symbols.split("-") if symbols else []
    return "2" in tokens[:tokens.index("3") if "3" in tokens else len(tokens)]


def rate_rises(imitating: dict, alone: dict) -> Optional[bool]:
    """Whether imitation's rate is significantly above the rate alone (one-sided z > 1.645, 95 %); None
    where the rate alone is already 1, so it cannot rise (the claim is not tested there)."""
    if alone["successes"] == alone["trials"]:
        return None
    return _z(imitating, alone) > 1.645


def stops_without_turning(turned: list, reached: list, teacher_turned: bool) -> bool:
    """Fig. 7: the teacher does not turn link 2 a full turn, most imitating learners reach the goal
    without one; ``turned``/``reached`` are per-trial flags {False: alone, True: imitating}. Most
    learners alone must reach the goal after a full turn. (The paper's "after link 1 swung up" orders
    the turn and the swing; the batched engine records no time of the turn, so that is not checked.)"""
    imitating, alone = fig7_fractions(turned, reached)
    return (not teacher_turned) and imitating > 0.5 and alone > 0.5


def fig7_fractions(turned: dict, reached: dict) -> tuple[float, float]:
    """The fractions of imitating learners that reach the goal without a full turn of link 2, and of
    learners alone that reach it after one (flags as in :func:`stops_without_turning`)."""
    imitating = np.mean([r and not t for t, r in zip(turned[True], reached[True])])
    alone = np.mean([r and t for t, r in zip(turned[False], reached[False])])
    return float(imitating), float(alone)


FIG6_R = (0.0009, 0.001, 0.002)
TIGHT = SuccessRegion(angle=0.15, velocity=0.75)


@dataclass(frozen=True)
class Reading:
    """One reading of the paper's unstated parameters (the config's own field names)."""

    torque_limit: Optional[float] = None
    epsilon: float = 0.0
    sigma: float = 1.0
    loop_break: str = "midpoint"
    integrator: str = "runge_kutta3"
    success: str = "default"
    teacher: str = "first"

    def region(self) -> SuccessRegion:
        return TIGHT if self.success == "tight" else SuccessRegion()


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

    def __post_init__(self):
        if self.prior not in PRIORS:
            raise InvalidParameterError("prior", f"prior must be one of {', '.join(PRIORS)}, got {self.prior!r}.")
        check_int("trials", self.trials, minimum=1, maximum=max(1, limit("max_trials") // 20))
        check_seed("seed", self.seed)
        last = self.seed + self.trials - 1
        if last > MAX_SEED:
            raise InvalidParameterError(
                "seed", f"seed + trials - 1 must be <= {MAX_SEED} (trial j uses noise seed seed + j), got "
                f"{self.seed} + {self.trials} - 1 = {last}; lower seed or trials.")
        check_int("candidates", self.candidates, minimum=1, maximum=MAX_TEACHER_CANDIDATES)
        check_positive("duration", self.duration)
        check_ticks("duration", self.duration, 0.01)


def _trial(modules, x0, seed, reading: Reading, prior=None, schedules=None) -> BatchTrial:
    """A trial; ``prior`` indexes the log-prior tables, or, given ``schedules``, their schedules."""
    schedule = None if prior is None or schedules is None else schedules[prior]
    return BatchTrial(modules=modules, x0=x0, seed=seed, sigma=reading.sigma, epsilon=reading.epsilon,
                      torque_limit=reading.torque_limit, prior=None if schedule else prior, schedule=schedule)


def _batch(trials, tables, reading: Reading, settings: StudySettings, **kw) -> list[BatchResult]:
    return run_batch(trials, tables, success=reading.region(), duration=settings.duration,
                     simulator=default_simulator(scheme=reading.integrator), loop_break=reading.loop_break, **kw)


def _teacher(reading: Reading, settings: StudySettings, modules, R: float) -> tuple[Teacher, dict]:
    """The torque-cost-R candidates from π/6 under the reading; the first that succeeds and stays, or
    the one of median time to goal among those that do. The others (diverged, failed, fell) are named
    in the info's ``skipped``; only when none works is it refused."""
    start = (math.pi / 6, 0.0, 0.0, 0.0)
    seeds = [10_000 + s for s in range(settings.candidates)]
    runs = _batch([_trial(modules[R], start, s, reading) for s in seeds], [], reading, settings, states=True)
    good = [(r.time_to_goal, s, r) for s, r in zip(seeds, runs) if r.success and r.stays]
    # A candidate that diverged or failed is skipped like one that did not swing up, and named.
    skipped = [{"seed": s, "reason": r.error or ("swung up but did not stay up" if r.success
                                                 else "did not swing up")}
               for s, r in zip(seeds, runs) if not (r.success and r.stays)]
    if not good:
        reasons = "; ".join(f"seed {k['seed']}: {k['reason']}" for k in skipped[:3])
        raise MosaicError(f"no R = {R:g} teacher candidate swung up and stayed under {reading} ({reasons})")
    if reading.teacher == "median":
        good.sort(key=lambda g: (g[0], g[1]))
        time, seed, run = good[(len(good) - 1) // 2]
    else:
        time, seed, run = good[0]
    dt = 0.01
    teacher = Teacher(t=np.arange(len(run.states)) * dt, x=run.states, source=f"<study teacher, seed {seed}>")
    return teacher, {"R": R, "seed": seed, "time_to_goal": time, "successful_candidates": len(good),
                     "skipped": skipped}


def _rate(results, R: float, imitation: bool) -> dict:
    """A cell's successes, rate, Wilson interval, mean first entry into the goal region (``mean_time``,
    Fig. 8(b)'s reading and the one ``imitation-faster`` compares) and mean settle time (the sweep's
    summary)."""
    cell = summarize(R, imitation, results)
    return {"successes": cell.successes, "trials": cell.trials, "rate": cell.success_rate,
            "ci": [cell.ci_low, cell.ci_high], "mean_time": cell.mean_time,
            "mean_settle_time": cell.mean_settle_time}


def _z(a: dict, b: dict) -> float:
    """The two-proportion z of a's rate over b's."""
    p = (a["successes"] + b["successes"]) / (a["trials"] + b["trials"])
    if p in (0.0, 1.0):
        return 0.0
    return (a["rate"] - b["rate"]) / math.sqrt(p * (1 - p) * (1 / a["trials"] + 1 / b["trials"]))


def run_reading(reading: Reading, settings: StudySettings) -> dict:
    """One reading: its runs and the scored claims (a JSON-ready dict)."""
    spec = plant_spec("acrobot")
    costs = sorted(set(PAPER_R_VALUES) | set(FIG6_R))
    modules = {R: tuple(spec.modules(R)) for R in costs}
    teacher, teacher_info = _teacher(reading, settings, modules, 0.001)  # Fig. 8's teacher
    fig7_teacher, fig7_info = _teacher(reading, settings, modules, 0.002)  # Fig. 7's (Sec. 3.3.1)
    tables = [observe(teacher, config=ObserveConfig(R=R), modules=modules[R]).log_lam for R in PAPER_R_VALUES]
    tables.append(observe(fig7_teacher, config=ObserveConfig(R=0.002), modules=modules[0.002]).log_lam)
    schedules = None
    if settings.prior == "symbolic":
        schedules = [tuple(tuple(v.tolist()) for v in symbolic_schedule(table, 0.01)) for table in tables]
    learner = (math.pi / 12, 0.0, 0.0, 0.0)
    seeds = [settings.seed + j for j in range(settings.trials)]
    trials, cells = [], []
    for i, R in enumerate(PAPER_R_VALUES):
        for imitation in (False, True):
            cells.append(("fig8", R, imitation))
            trials += [_trial(modules[R], learner, s, reading, prior=i if imitation else None,
                              schedules=schedules) for s in seeds]
    for R in FIG6_R:
        cells.append(("fig6", R, False))
        trials += [_trial(modules[R], (math.pi / 6, 0.0, 0.0, 0.0), s, reading) for s in seeds]
    cells.append(("fig7", 0.002, True))
    trials += [_trial(modules[0.002], learner, s, reading, prior=len(PAPER_R_VALUES), schedules=schedules)
               for s in seeds]
    results = _batch(trials, tables, reading, settings, symbols=True)
    by_cell = {cell: results[k * len(seeds):(k + 1) * len(seeds)] for k, cell in enumerate(cells)}
    fig8 = {(R, imitation): _rate(by_cell[("fig8", R, imitation)], R, imitation)
            for R in PAPER_R_VALUES for imitation in (False, True)}
    claims = []

    def claim(id_, holds, scored=True, **numbers):
        claims.append({"id": id_, "holds": bool(holds), "scored": scored, **numbers})

    for R in (0.01, 0.005):
        alone = fig8[(R, False)]
        claim(f"fails-alone-{R:g}", alone["successes"] == 0, rate=alone["rate"], ci=alone["ci"])
    rescued = [fig8[(R, True)] for R in (0.005, 0.01)]
    claim("imitation-rescues", all(r["rate"] >= 0.5 for r in rescued),
          rates=[r["rate"] for r in rescued], ci=[r["ci"] for r in rescued])
    z = {R: _z(fig8[(R, True)], fig8[(R, False)]) for R in PAPER_R_VALUES}
    others = [R for R in PAPER_R_VALUES if R not in (0.005, 0.01)]
    rises = {f"{R:g}": rate_rises(fig8[(R, True)], fig8[(R, False)]) for R in others}
    claim("imitation-raises-rate", all(v is not False for v in rises.values()) and any(rises.values()),
          per_R=rises, z={f"{R:g}": round(z[R], 3) for R in others}, trials_per_cell=settings.trials,
          rates={f"{R:g}": [fig8[(R, False)]["rate"], fig8[(R, True)]["rate"]] for R in others})
    claim("imitation-raises-rate-loose", all(v > -1.96 for v in z.values()), scored=False,
          z={f"{R:g}": round(v, 3) for R, v in z.items()})
    faster = {}
    for R in PAPER_R_VALUES:
        alone, imitating = fig8[(R, False)]["mean_time"], fig8[(R, True)]["mean_time"]
        faster[f"{R:g}"] = (imitating is not None) and (alone is None or imitating < alone)
    claim("imitation-faster", all(v for R, v in faster.items() if R != "0.0001"), per_R=faster,
          mean_times={f"{R:g}": [fig8[(R, False)]["mean_time"], fig8[(R, True)]["mean_time"]]
                      for R in PAPER_R_VALUES})
    # Fig. 7: R = 0.002 from π/12, alone or imitating the R = 0.002 π/6 teacher: a full turn of link 2
    # is an excursion of θ2 of 2π or more.
    fig7 = {imitation: by_cell[("fig7" if imitation else "fig8", 0.002, imitation)] for imitation in (False, True)}
    turned = {k: [r.excursion[1] >= 2 * math.pi for r in v] for k, v in fig7.items()}
    reached = {k: [bool(r.success) for r in v] for k, v in fig7.items()}
    teacher_turned = bool(np.ptp(fig7_teacher.x[:, 1]) >= 2 * math.pi)
    imitating_fraction, alone_fraction = fig7_fractions(turned, reached)
    claim("fig7-no-rotation", stops_without_turning(turned, reached, teacher_turned),
          teacher_turns=teacher_turned, trials_per_cell=settings.trials,
          reached_without_turn_imitating=imitating_fraction, reached_after_turn_alone=alone_fraction)
    claim("fig7-no-rotation-loose", np.mean(turned[False]) > 0.5 and np.mean(turned[True]) < 0.5, scored=False,
          full_turn_alone=float(np.mean(turned[False])), full_turn_imitating=float(np.mean(turned[True])))
    pumping, loose = {}, {}
    for R in FIG6_R:
        sequences = [r.symbols or "" for r in by_cell[("fig6", R, False)]]
        pumping[f"{R:g}"] = float(np.mean([pumps_before_swinging_up(q) for q in sequences]))
        loose[f"{R:g}"] = float(np.mean([has_a_2_before_the_first_3(q) for q in sequences]))
    claim("fig6-pumping", all(v > 0.5 for v in pumping.values()), pumping_fraction=pumping,
          trials_per_cell=settings.trials)
    claim("fig6-pumping-loose", all(v > 0.5 for v in loose.values()), scored=False, pumping_fraction=loose)
    return {"params": _params(reading), "claims": claims, "score": sum(c["holds"] for c in claims if c["scored"]),
            "teacher": teacher_info, "fig7_teacher": fig7_info, "fig8": {f"{R:g}/{'with' if imitation else 'without'}": v
                                              for (R, imitation), v in fig8.items()}}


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


def reading_key(reading: Reading, settings: StudySettings) -> str:
    """The name of a reading's stored file: a digest of the reading, the settings and :func:`code_version`."""
    text = json.dumps({"reading": asdict(reading), "settings": asdict(settings), "code": code_version()},
                      sort_keys=True)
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

    A reading is stored under ``OUT/readings/`` by :func:`reading_key` (a digest of the reading, the
    settings and :func:`code_version`), with that key, the code version and a digest of the result in
    the file. A stored file is reused only when it parses and all of these match; any other (truncated,
    empty, binary, another reading's, another version's) is set aside as ``<name>.rejected`` and the
    reading is run again, said so through ``notice(message)`` (default: a
    :class:`StoredReadingWarning`). The study then equals a clean run's.

    ``out_dir`` is locked while it runs (:func:`~mosaic_drake.io.files.output_lock`). ``scheduler``: a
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
    """The table of readings × claims, the best reading, and what no reading reproduces."""
    ids = list(CLAIMS)
    head = "| reading | " + " | ".join(ids) + " | score |\n|" + "---|" * (len(ids) + 2) + "\n"
    rows = []
    for r in study["readings"]:
        p = r["params"]
        name = ", ".join(f"{k}={v}" for k, v in p.items() if v != getattr(LITERAL, k)) or "literal"
        marks = {c["id"]: ("✓" if c["holds"] else "✗") for c in r["claims"]}
        rows.append(f"| {name} | " + " | ".join(marks[i] for i in ids) + f" | {r['score']}/{len(ids)} |")
    never = [i for i in ids if not any(c["holds"] for r in study["readings"] for c in r["claims"] if c["id"] == i)]
    best = study["best"]["params"]
    lines = ["# Reproduction study", "", f"{study['settings']['trials']} trials per cell (every verdict rests on "
             "that many trials per cell it names); claims:", ""]
    lines += [f"- `{i}`: {text}" + (f"\n  The paper: \"{PAPER_SENTENCES[i]}\"" if i in PAPER_SENTENCES else "")
              for i, text in CLAIMS.items()]
    lines += ["", head + "\n".join(rows), "", f"Best reading: {best} (score {study['best']['score']}).", ""]
    lines.append("No reading reproduces: " + (", ".join(f"`{i}`" for i in never) if never else "(none)") + ".")
    loose = [(i, sum(c["holds"] for r in study["readings"] for c in r["claims"] if c["id"] == i))
             for i in LOOSE_CLAIMS]
    if any(any(c["id"] == i for c in r["claims"]) for r in study["readings"] for i in LOOSE_CLAIMS):
        lines += ["", "The looser readings, not scored (readings where each holds):", ""]
        lines += [f"- `{i}` ({LOOSE_CLAIMS[i]}): {n} of {len(study['readings'])}" for i, n in loose]
    return "\n".join(lines) + "\n"


def figure_study(study: dict) -> "Figure":
    """Which claims hold under which reading: a readings × claims grid."""
    ids = list(CLAIMS)
    grid_ = np.array([[next(c["holds"] for c in r["claims"] if c["id"] == i) for i in ids]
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
