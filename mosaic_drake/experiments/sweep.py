"""The Fig. 8 sweep: success rate and time to goal against R, with and without imitation (Sec. 3.3).

The teacher is the first of ``teacher_candidates`` seeded swing-ups of the R = 0.001 controller from
θ1 = π/6 that succeeds and stays up; candidates that diverge or fail are skipped, and named in the
result (``teacher_skipped``, ``sweep.json``). For each R, the learner observes it with its own modules,
then runs ``trials`` noisy swing-ups from θ1 = π/12 with the same seeds with and without imitation. Trials
run in parallel worker processes, each reusing one diagram per (R, imitation) cell; a trial that raises
is recorded with its error, counted as a failure (and as not successful), and the sweep goes on.
"""

import csv
import hashlib
import io
import json
import math
import os
import sys
import time
from concurrent.futures import as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np
from tqdm import tqdm

from ..core.errors import InvalidParameterError, MosaicError
from ..systems.batched import BatchTrial
from ..io.files import atomic_write
from ..io.teacher import Teacher
from ..viz.plots import figure_fig8, figure_png
from .batch import run_batch
from .config import PAPER_R_VALUES, SweepConfig, config_json
from ..core.symbolic import SymbolicBelief, symbolic_schedule
from .observe import observe, prior_from_samples
from .pool import worker_pool
from .swingup import SwingUpRunner

@dataclass
class TrialOutcome:
    """One trial: its cell, seed, and what happened (``error`` is set when it raised)."""

    R: float
    imitation: bool
    seed: int
    success: bool = False
    stays: bool = False
    time_to_goal: Optional[float] = None
    peak_torque: Optional[float] = None
    symbols: Optional[str] = None
    error: Optional[str] = None


@dataclass
class CellSummary:
    """Per (R, imitation): rates with a Wilson 95 % interval, times of the successes, peak torque."""

    R: float
    imitation: bool
    trials: int
    successes: int
    success_rate: float
    ci_low: float
    ci_high: float
    mean_time: Optional[float]
    median_time: Optional[float]
    stays_rate: float
    peak_torque_median: Optional[float]
    failures: int


@dataclass
class SweepResult:
    config: SweepConfig
    teacher_seed: int
    teacher_symbols: str
    teacher_time_to_goal: float
    recognized_symbols: dict
    cells: list[CellSummary]
    trials: list[TrialOutcome]
    elapsed: float
    teacher_skipped: list = field(default_factory=list)  # {"seed", "reason"} per candidate passed over

    def to_dict(self) -> dict:
        return {
            "config": self.config.to_dict(),
            "teacher": {"R": self.config.teacher().R, "seed": self.teacher_seed,
                        "symbols": self.teacher_symbols, "time_to_goal": self.teacher_time_to_goal,
                        "skipped": list(self.teacher_skipped)},
            "recognized_symbols": {str(k): v for k, v in self.recognized_symbols.items()},
            "cells": [asdict(c) for c in self.cells],
            "failed_trials": [asdict(t) for t in self.trials if t.error is not None],
            "elapsed_seconds": self.elapsed,
        }


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval for a binomial proportion (95 % by default)."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    # Clamped so that rounding never puts p outside its own interval.
    return (max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half)))


def summarize(R: float, imitation: bool, outcomes: list[TrialOutcome]) -> CellSummary:
    n = len(outcomes)
    successes = [o for o in outcomes if o.success]
    times = [o.time_to_goal for o in successes]
    peaks = [o.peak_torque for o in outcomes if o.peak_torque is not None]
    low, high = wilson_interval(len(successes), n)
    return CellSummary(
        R=R, imitation=imitation, trials=n, successes=len(successes),
        success_rate=len(successes) / n if n else 0.0, ci_low=low, ci_high=high,
        mean_time=float(np.mean(times)) if times else None,
        median_time=float(np.median(times)) if times else None,
        stays_rate=sum(o.stays for o in outcomes) / n if n else 0.0,
        peak_torque_median=float(np.median(peaks)) if peaks else None,
        failures=sum(o.error is not None for o in outcomes),
    )


# --- what a worker does ------------------------------------------------------------------------

_RUNNERS: dict = {}  # per process: one diagram per (learner config, prior), reused across trials


def _runner_key(config: SweepConfig, R: float, prior) -> tuple:
    """prior: None, ("time", (breaks, values)) or ("symbolic", (symbols, durations))."""
    digest = None
    if prior is not None:
        digest = prior[0] + hashlib.sha256(np.ascontiguousarray(prior[1][0]).tobytes()
                                           + np.ascontiguousarray(prior[1][1]).tobytes()).hexdigest()
    return (config_json(config.learner(R)), digest)


def run_trial(runner: SwingUpRunner, seed: int) -> dict:
    """The default trial: one swing-up with noise ``seed``; returns the outcome's fields."""
    result = runner.run(seed=seed)
    return {"success": result.success, "stays": result.stays, "time_to_goal": result.time_to_goal,
            "peak_torque": result.peak_torque, "symbols": result.symbols}


def _run_task(task) -> list[TrialOutcome]:
    config, R, imitation, prior, seeds, trial = task
    outcomes = []
    key = _runner_key(config, R, prior)
    try:
        if key not in _RUNNERS:
            learner = config.learner(R)
            belief = None
            if prior is not None and prior[0] == "time":
                belief = prior_from_samples(*prior[1])
            elif prior is not None:
                belief = SymbolicBelief(prior[1][0], prior[1][1], config.plant_spec().num_modules,
                                        dt=learner.dt, sigma=learner.sigma)
            _RUNNERS[key] = SwingUpRunner(learner, prior=belief)
        runner = _RUNNERS[key]
    except Exception as exc:  # the cell cannot even be built: every trial fails with the reason
        message = f"{type(exc).__name__}: {exc}"
        return [TrialOutcome(R=R, imitation=imitation, seed=s, error=message) for s in seeds]
    for seed in seeds:
        try:
            outcomes.append(TrialOutcome(R=R, imitation=imitation, seed=seed, **trial(runner, seed)))
        except Exception as exc:
            outcomes.append(TrialOutcome(
                R=R, imitation=imitation, seed=seed, error=f"{type(exc).__name__}: {exc}"))
    return outcomes


# --- the sweep ---------------------------------------------------------------------------------

def search_teacher(config: SweepConfig, *, on_skip: Optional[Callable[[dict], None]] = None):
    """The first of the seeded candidates (:meth:`SweepConfig.teacher`) that succeeds and stays, and
    the ones passed over before it: ``(seed, result, skipped)``, each skipped candidate a dict
    ``{"seed", "reason"}``. A candidate that diverges or fails (``SimulationFailedError`` or any other
    error of its run) is skipped like one that does not swing up; ``on_skip`` is called with each.

    Raises:
        MosaicError: no candidate swung up and stayed up (the message lists why, per seed).
    """
    teacher_config = config.teacher()
    runner = SwingUpRunner(teacher_config)
    skipped = []
    for seed in range(config.teacher_candidates):
        try:
            result = runner.run(seed=seed)
        except Exception as exc:  # diverged or failed: this candidate only
            reason = f"{type(exc).__name__}: {exc}"
        else:
            if result.success and result.stays:
                return seed, result, skipped
            reason = "swung up but did not stay up" if result.success else "did not swing up"
        skipped.append({"seed": seed, "reason": reason})
        if on_skip is not None:
            on_skip(skipped[-1])
    reasons = "; ".join(f"seed {s['seed']}: {s['reason']}" for s in skipped[:5])
    more = f"; and {len(skipped) - 5} more" if len(skipped) > 5 else ""
    raise MosaicError(
        f"None of the {config.teacher_candidates} teacher candidates (R = {teacher_config.R}, "
        f"seeds 0-{config.teacher_candidates - 1}) swung up and stayed up ({reasons}{more}); raise "
        "teacher_candidates or change teacher_R.")


def choose_teacher(config: SweepConfig):
    """The first of the seeded candidates (:meth:`SweepConfig.teacher`) that succeeds and stays:
    ``(seed, result)``; candidates that diverge or fail are skipped (see :func:`search_teacher`)."""
    seed, result, _ = search_teacher(config)
    return seed, result


def _say_skipped(candidate: dict) -> None:
    print(f"sweep: teacher candidate seed {candidate['seed']} skipped: {candidate['reason']}",
          file=sys.stderr, flush=True)


def _run_batch_task(task) -> list[TrialOutcome]:
    """A batch of (R, imitation, seed) trials on the batched engine, in one system."""
    config, cells, modules, tables, schedules = task
    learner = config.learner(config.R_values[0])
    trials = [BatchTrial(modules=modules[R], x0=tuple(learner.initial()), seed=seed,
                         sigma=learner.sigma, epsilon=learner.epsilon, torque_limit=learner.torque_limit,
                         prior=config.R_values.index(R) if imitation and schedules is None else None,
                         schedule=schedules[R] if imitation and schedules is not None else None,
                         noise_std=learner.noise_std if learner.noise else 0.0)
              for R, imitation, seed in cells]
    results = run_batch(trials, [tables[R] for R in config.R_values], plant=config.plant,
                        success=learner.success, dt=learner.dt, duration=config.duration,
                        simulator=learner.simulator)
    return [TrialOutcome(R=R, imitation=imitation, seed=seed, success=r.success, stays=r.stays,
                         time_to_goal=r.time_to_goal, peak_torque=r.peak_torque, error=r.error)
            for (R, imitation, seed), r in zip(cells, results)]


#: The most trials one batch holds (its noise table is ticks × trials doubles: 24 MB at 1000 × 3000).
MAX_BATCH = 1000


def _batched_tasks(config: SweepConfig, tables: dict, workers: int, schedules: Optional[dict]) -> list:
    spec = config.plant_spec()
    modules = {R: tuple(spec.modules(R)) for R in config.R_values}
    cells = [(R, imitation, config.seed + j) for R in config.R_values for imitation in (False, True)
             for j in range(config.trials)]
    if config.batch_size:
        size = config.batch_size
    else:
        size = math.ceil(len(cells) / max(workers, math.ceil(len(cells) / MAX_BATCH)))
    return [(config, cells[i:i + size], modules, tables, schedules) for i in range(0, len(cells), size)]


def _execute(tasks, function, workers: int, scheduler, on_done) -> None:
    """Runs ``function`` over ``tasks`` in this process, in local worker processes or on a Dask
    cluster; ``on_done(task, outcomes or exception)`` as each finishes."""
    if scheduler is not None:
        from distributed import Client
        from distributed import as_completed as dask_completed

        with Client(scheduler, timeout="30s") as client:
            futures = {client.submit(function, task, pure=False, retries=2): task for task in tasks}
            for future in dask_completed(futures):
                try:
                    on_done(futures[future], future.result())
                except Exception as exc:  # the task itself failed on every try
                    on_done(futures[future], exc)
        return
    if workers == 1:
        for task in tasks:
            on_done(task, function(task))
        return
    with worker_pool(workers) as pool:
        futures = {pool.submit(function, task): task for task in tasks}
        for future in as_completed(futures):
            try:
                on_done(futures[future], future.result())
            except Exception as exc:  # the worker itself died
                on_done(futures[future], exc)


def run_sweep(
    config: Optional[SweepConfig] = None,
    *,
    progress: bool = True,
    trial: Callable[[SwingUpRunner, int], dict] = run_trial,
    chunk: int = 5,
    scheduler: Optional[str] = None,
    on_trials: Optional[Callable[[list], None]] = None,
) -> SweepResult:
    """Runs the Fig. 8 sweep.

    Args:
        config: the sweep; ``config.engine`` picks the batched engine (default) or the per-trial one.
        progress: show a progress bar (trials/s and the time left), and a line on stderr per teacher
            candidate skipped (they are in the result's ``teacher_skipped`` either way).
        trial: with the per-trial engine, a picklable function of (runner, seed) that runs one trial.
        chunk: with the per-trial engine, trials per task.
        scheduler: the address of a running ``dask.distributed`` scheduler (e.g. ``tcp://host:8786``):
            the batches run there as tasks; None: local worker processes.
        on_trials: called with each finished task's :class:`TrialOutcome` list, as it finishes.
    """
    config = SweepConfig() if config is None else config
    if trial is not run_trial and config.engine != "per-trial":
        raise InvalidParameterError("trial", "a custom trial function needs engine='per-trial'.")
    start = time.perf_counter()
    teacher_seed, teacher_run, skipped = search_teacher(config, on_skip=_say_skipped if progress else None)
    teacher = Teacher.from_result(teacher_run)

    priors, tables, recognized = {}, {}, {}
    for R in config.R_values:
        observation = observe(teacher, config=config.observer(R))
        priors[R] = ("time", observation.prior_samples())
        if config.prior == "symbolic":
            learner = config.learner(R)
            schedule = symbolic_schedule(observation.log_lam, learner.dt, learner.min_symbol_duration)
            priors[R] = ("symbolic", tuple(tuple(v.tolist()) for v in schedule))
        tables[R] = observation.log_lam
        recognized[R] = observation.symbols

    workers = config.workers or os.cpu_count() or 1
    if config.engine == "per-trial":
        seeds = [config.seed + j for j in range(config.trials)]
        tasks = [
            (config, R, imitation, priors[R] if imitation else None, seeds[i:i + chunk], trial)
            for R in config.R_values for imitation in (False, True) for i in range(0, len(seeds), chunk)
        ]
        function, cells_of = _run_task, lambda task: [(task[1], task[2], s) for s in task[4]]
    else:
        schedules = {R: p[1] for R, p in priors.items()} if config.prior == "symbolic" else None
        tasks = _batched_tasks(config, tables, workers, schedules)
        function, cells_of = _run_batch_task, lambda task: task[1]
    outcomes: list[TrialOutcome] = []
    bar = _progress(config.trials * len(config.R_values) * 2, progress)

    def done(task, result):
        if isinstance(result, Exception):
            result = [TrialOutcome(R=R, imitation=imitation, seed=seed,
                                   error=f"worker failed: {type(result).__name__}: {result}")
                      for R, imitation, seed in cells_of(task)]
        outcomes.extend(result)
        if on_trials is not None:
            on_trials(result)
        bar.update(len(result))

    _execute(tasks, function, workers, scheduler, done)
    bar.close()
    outcomes.sort(key=lambda o: (config.R_values.index(o.R), o.imitation, o.seed))
    cells = [
        summarize(R, imitation, [o for o in outcomes if o.R == R and o.imitation == imitation])
        for R in config.R_values for imitation in (False, True)
    ]
    return SweepResult(
        config=config, teacher_seed=teacher_seed, teacher_symbols=teacher_run.symbols,
        teacher_time_to_goal=teacher_run.time_to_goal, recognized_symbols=recognized,
        cells=cells, trials=outcomes, elapsed=time.perf_counter() - start, teacher_skipped=skipped,
    )


def _progress(total: int, enabled: bool):
    tqdm.monitor_interval = 0  # no monitor thread: the worker pool forks after this
    return tqdm(total=total, desc="sweep trials", unit="trial", disable=not enabled, leave=False,
                smoothing=0.1)  # the bar shows trials/s and the time left


# --- writing results ---------------------------------------------------------------------------

def cells_csv(cells: list[CellSummary]) -> str:
    out = io.StringIO()
    names = list(asdict(cells[0]).keys())
    writer = csv.DictWriter(out, fieldnames=names, lineterminator="\n")
    writer.writeheader()
    for c in cells:
        writer.writerow({k: ("" if v is None else v) for k, v in asdict(c).items()})
    return out.getvalue()


def write_sweep(result: SweepResult, out_dir) -> dict:
    """Writes ``sweep.csv``, ``sweep.json`` and ``sweep.png`` (Fig. 8) to ``out_dir``, each atomically."""
    out_dir = Path(out_dir)
    paths = {"csv": out_dir / "sweep.csv", "json": out_dir / "sweep.json", "png": out_dir / "sweep.png"}
    atomic_write(paths["csv"], cells_csv(result.cells))
    atomic_write(paths["json"], json.dumps(result.to_dict(), indent=2))
    atomic_write(paths["png"], figure_png(figure_fig8(result.cells)))
    return paths


class TrialsFile:
    """Per-trial rows streamed to a CSV file as the tasks finish (``pandas.read_csv(path)`` opens it).

    CSV, not Parquet: it needs no extra library, appends row groups as they come without rewriting, and
    keeps memory bounded however many trials stream through. The rows go to ``path.partial`` and are
    renamed onto ``path`` when the sweep ends, so an existing file is replaced only by a complete one.
    """

    COLUMNS = ("R", "imitation", "seed", "success", "stays", "time_to_goal", "peak_torque", "error")

    def __init__(self, path):
        self.path = Path(path)
        self._partial = self.path.with_name(self.path.name + ".partial")
        self._file = None

    def __enter__(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self._partial, "w", newline="")
        self._writer = csv.writer(self._file, lineterminator="\n")
        self._writer.writerow(self.COLUMNS)
        return self

    def write(self, outcomes) -> None:
        for o in outcomes:
            self._writer.writerow(["" if getattr(o, c) is None else getattr(o, c) for c in self.COLUMNS])
        self._file.flush()

    def __exit__(self, kind, value, traceback):
        self._file.close()
        if kind is None:
            os.replace(self._partial, self.path)
        return False  # stopped part-way: the rows so far stay in ``partial``

    @property
    def partial(self) -> Path:
        return self._partial
