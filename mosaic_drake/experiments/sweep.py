"""The Fig. 8 sweep: success rate and time to goal against R, with and without imitation (Sec. 3.3).

Two times per trial: ``time_to_goal``, the first entry into the goal region, and ``settle_time``, the
tick from which it stays inside to the end of the run (see
:func:`~mosaic_drake.experiments.swingup.goal_times`). Fig. 8(b)'s "average goal reaching time" is read
as the mean first entry of the successes (``mean_time``): the paper counts a success "when the swing-up
region is reached within 30 seconds", so the time of a success is the time it is reached. The mean
settle time of the trials that settled (``mean_settle_time``) is reported beside it, and drawn dashed.

The teacher is the first of ``teacher_candidates`` seeded swing-ups of the R = 0.001 controller from
θ1 = π/6 that succeeds and stays up; candidates that diverge or fail are skipped, and named in the
result (``teacher_skipped``, ``sweep.json``). For each R, the learner observes it with its own modules,
then runs ``trials`` noisy swing-ups from θ1 = π/12 with the same seeds with and without imitation. Trials
run in parallel worker processes, each reusing one diagram per (R, imitation) cell; a trial that raises
is recorded with its error, counted as a failure (and as not successful), and the sweep goes on.

A trial is a result only if it ran. A batch whose work is lost (its worker process killed, the Dask
scheduler gone, the batch itself raising) is run again where the engine can (see
:func:`~mosaic_drake.experiments.pool.run_tasks`); its trials that still did not run are *not run*: they
are in no cell's rates or counts, :func:`run_sweep` lists them (``SweepResult.not_run``) and raises
:class:`~mosaic_drake.core.errors.IncompleteRunError`. :class:`TrialsFile` keeps the rows of the trials
that ran, and a rerun of the same sweep on the same file runs only the missing ones (``done=``).
"""

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import pickle
import signal
import stat
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np
from tqdm import tqdm

from ..core.errors import MAX_SEED, IncompleteRunError, InvalidParameterError, check_seed
from ..storage.files import atomic_write, output_lock
from .batch import run_batch, trial_from_config
from .config import PAPER_R_VALUES, SweepConfig, config_json
from .observe import observe, observe_batched
from .priors import batch_priors, prior_spec
from .pool import check_scheduler_address, cluster, report_progress, run_tasks
from .swingup import SwingUpRunner
from .teachers import select_teacher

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
    settle_time: Optional[float] = None  # from when it stays in the goal region to the end [s]


@dataclass
class CellSummary:
    """Per (R, imitation): rates with a Wilson 95 % interval, times of the successes, peak torque.

    ``mean_time`` and ``median_time`` are over the successes' first entries into the goal region (Fig.
    8(b)'s reading); ``mean_settle_time`` and ``median_settle_time`` over the settle times of the
    trials that settled (inside the region from then to the end of the run). ``implausible`` counts the
    trials whose peak torque the plant declares physically absurd
    (:attr:`~mosaic_drake.plants.base.PlantSpec.implausible_input`).
    """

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
    mean_settle_time: Optional[float] = None
    median_settle_time: Optional[float] = None
    settled: int = 0
    implausible: int = 0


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
    not_run: list = field(default_factory=list)  # {"R", "imitation", "seed", "reason"} per trial lost
    teacher_settle_time: Optional[float] = None

    @property
    def warnings(self) -> list[str]:
        """One sentence per cell with trials whose peak torque is physically absurd for the plant."""
        spec = self.config.plant_spec()
        return [f"R = {c.R:g}, {'with' if c.imitation else 'without'} imitation: {c.implausible} of "
                f"{c.trials} trials command a peak {spec.input_name} above the {spec.implausible_input:g} "
                f"{spec.input_unit} the {spec.name} declares plausible (median peak "
                f"{c.peak_torque_median:.4g} {spec.input_unit})" for c in self.cells if c.implausible]

    @property
    def complete(self) -> bool:
        """Did every trial of the sweep run (none is in ``not_run``)?"""
        return not self.not_run

    def to_dict(self) -> dict:
        return {
            "config": self.config.to_dict(),
            "teacher": {"R": self.config.teacher().R, "seed": self.teacher_seed,
                        "symbols": self.teacher_symbols, "time_to_goal": self.teacher_time_to_goal,
                        "settle_time": self.teacher_settle_time, "skipped": list(self.teacher_skipped)},
            "recognized_symbols": {str(k): v for k, v in self.recognized_symbols.items()},
            "cells": [asdict(c) for c in self.cells],
            "failed_trials": [asdict(t) for t in self.trials if t.error is not None],
            "not_run": list(self.not_run),
            "warnings": self.warnings,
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


def summarize(R: float, imitation: bool, outcomes: list[TrialOutcome], *,
              implausible_input: float = math.inf) -> CellSummary:
    """A cell's summary over the trials that ran (``outcomes``); a trial that raised counts as a
    failure and as unsuccessful. A trial whose peak torque exceeds ``implausible_input`` counts in
    ``implausible``."""
    n = len(outcomes)
    successes = [o for o in outcomes if o.success]
    times = [o.time_to_goal for o in successes]
    settles = [o.settle_time for o in successes if o.settle_time is not None]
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
        mean_settle_time=float(np.mean(settles)) if settles else None,
        median_settle_time=float(np.median(settles)) if settles else None,
        settled=len(settles),
        implausible=sum(o.peak_torque is not None and not o.peak_torque <= implausible_input
                        for o in outcomes),
    )


# --- what a worker does ------------------------------------------------------------------------

_RUNNERS: dict = {}  # per process: one diagram per (learner config, prior), reused across trials


def _runner_key(config: SweepConfig, R: float, prior) -> tuple:
    """prior: None (alone) or (the prior's name, its payload: see :class:`~.priors.PriorSpec`)."""
    digest = None
    if prior is not None:
        digest = prior[0] + hashlib.sha256(pickle.dumps(prior[1])).hexdigest()
    return (config_json(config.learner(R)), digest)


def run_trial(runner: SwingUpRunner, seed: int) -> dict:
    """The default trial: one swing-up with noise ``seed``; returns the outcome's fields."""
    result = runner.run(seed=seed)
    return {"success": result.success, "stays": result.stays, "time_to_goal": result.time_to_goal,
            "settle_time": result.settle_time, "peak_torque": result.peak_torque, "symbols": result.symbols}


def _run_task(task) -> list[TrialOutcome]:
    config, R, imitation, prior, seeds, trial = task
    outcomes = []
    key = _runner_key(config, R, prior)
    try:
        if key not in _RUNNERS:
            learner = config.learner(R)
            belief = None
            if prior is not None:
                belief = prior_spec(prior[0]).per_trial(prior[1], dt=learner.dt, sigma=learner.sigma,
                                                        num_modules=config.plant_spec().num_modules)
            _RUNNERS[key] = SwingUpRunner(learner, prior=belief)
        runner = _RUNNERS[key]
    except Exception as exc:  # the cell cannot even be built: every trial fails with the reason
        message = f"{type(exc).__name__}: {exc}"
        return [TrialOutcome(R=R, imitation=imitation, seed=s, error=message) for s in seeds]
    for k, seed in enumerate(seeds):
        try:
            outcomes.append(TrialOutcome(R=R, imitation=imitation, seed=seed, **trial(runner, seed)))
        except Exception as exc:
            outcomes.append(TrialOutcome(
                R=R, imitation=imitation, seed=seed, error=f"{type(exc).__name__}: {exc}"))
        report_progress((k + 1) / len(seeds))
    return outcomes


# --- the sweep ---------------------------------------------------------------------------------

def search_teacher(config: SweepConfig, *, on_skip: Optional[Callable[[dict], None]] = None):
    """The sweep's teacher: :func:`~mosaic_drake.experiments.teachers.select_teacher`'s first good
    candidate of :meth:`SweepConfig.teacher`, seeds 0 to ``teacher_candidates`` − 1, on the per-trial
    engine (a :class:`~mosaic_drake.experiments.teachers.TeacherChoice`). A candidate that diverges or
    fails is skipped like one that does not swing up; ``on_skip`` is called with each.

    Raises:
        MosaicError: no candidate swung up and stayed up (the message lists why, per seed).
    """
    return select_teacher(config.teacher(), range(config.teacher_candidates), engine="per-trial",
                          rule="first", on_skip=on_skip, hint="raise teacher_candidates or change teacher_R")


def _say_skipped(candidate: dict) -> None:
    print(f"sweep: teacher candidate seed {candidate['seed']} skipped: {candidate['reason']}",
          file=sys.stderr, flush=True)


def _run_batch_task(task) -> list[TrialOutcome]:
    """A batch of (R, imitation, seed) trials on the batched engine, in one system."""
    config, cells, modules, forms = task
    learner = config.learner(config.R_values[0])
    tables, fields = batch_priors({R: forms[R] for R in config.R_values})
    trials = [trial_from_config(learner, modules[R], seed, **(fields[R] if imitation else {}))
              for R, imitation, seed in cells]
    results = run_batch(trials, tables, plant=config.plant,
                        success=learner.success, dt=learner.dt, duration=config.duration,
                        simulator=learner.simulator, progress=report_progress)
    return [TrialOutcome(R=R, imitation=imitation, seed=seed, success=r.success, stays=r.stays,
                         time_to_goal=r.time_to_goal, settle_time=r.settle_time, peak_torque=r.peak_torque,
                         error=r.error)
            for (R, imitation, seed), r in zip(cells, results)]


#: The most trials one batch holds (its noise table is ticks × trials doubles: 24 MB at 1000 × 3000).
MAX_BATCH = 1000


def _cells(config: SweepConfig) -> list:
    """Every trial of the sweep as (R, imitation, seed), in the sweep's order."""
    return [(R, imitation, config.seed + j) for R in config.R_values for imitation in (False, True)
            for j in range(config.trials)]


def _batched_tasks(config: SweepConfig, forms: dict, workers: int, cells: Optional[list] = None) -> list:
    """The batches of ``cells``; ``forms``: per R, what its prior gives the batched engine
    (:attr:`~.priors.PriorSpec.batch`)."""
    spec = config.plant_spec()
    modules = {R: tuple(spec.modules(R)) for R in config.R_values}
    cells = _cells(config) if cells is None else cells
    if not cells:
        return []
    if config.batch_size:
        size = config.batch_size
    else:
        size = math.ceil(len(cells) / max(workers, math.ceil(len(cells) / MAX_BATCH)))
    return [(config, cells[i:i + size], modules, forms) for i in range(0, len(cells), size)]


def sweep_key(config: SweepConfig, trial: Callable = run_trial) -> str:
    """What a sweep's trials depend on, as a short digest: its config but the workers and the batch
    size (which never change a trial's numbers), and the trial function of the per-trial engine. Two
    sweeps of one key give every trial the same outcome, so one may complete the other's rows."""
    fields = {k: v for k, v in config.to_dict().items() if k not in ("workers", "batch_size")}
    if config.engine == "per-trial":
        fields["trial"] = f"{getattr(trial, '__module__', '?')}.{getattr(trial, '__qualname__', repr(trial))}"
    return hashlib.sha256(json.dumps(fields, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _check_ranges(config: SweepConfig) -> None:
    """The derived ranges, before any work: the last trial's seed ``seed + trials - 1``."""
    last = config.seed + config.trials - 1
    if last > MAX_SEED:
        raise InvalidParameterError(
            "seed", f"seed + trials - 1 must be <= {MAX_SEED} (trial j uses noise seed seed + j), got "
            f"{config.seed} + {config.trials} - 1 = {last}; lower seed or trials.")
    check_seed("seed", config.seed)


def _check_done(config: SweepConfig, done) -> list:
    cells = set(_cells(config))
    kept, seen = [], set()
    for o in done:
        if not isinstance(o, TrialOutcome):
            raise InvalidParameterError("done", f"done must hold TrialOutcome rows, got {type(o).__name__}.")
        cell = (o.R, o.imitation, o.seed)
        if cell not in cells:
            raise InvalidParameterError(
                "done", f"done holds a trial that is not of this sweep: R = {o.R!r}, imitation = "
                f"{o.imitation!r}, seed = {o.seed!r}.")
        if cell in seen:
            raise InvalidParameterError(
                "done", f"done holds the trial R = {o.R!r}, imitation = {o.imitation!r}, seed = {o.seed!r} twice.")
        seen.add(cell)
        kept.append(o)
    return kept


def run_sweep(
    config: Optional[SweepConfig] = None,
    *,
    progress: bool = True,
    trial: Callable[[SwingUpRunner, int], dict] = run_trial,
    chunk: int = 5,
    scheduler: Optional[str] = None,
    on_trials: Optional[Callable[[list], None]] = None,
    done=(),
) -> SweepResult:
    """Runs the Fig. 8 sweep.

    Args:
        config: the sweep; ``config.engine`` picks the batched engine (default) or the per-trial one.
        progress: show a progress bar (trials/s and the time left), and a line on stderr per teacher
            candidate skipped (they are in the result's ``teacher_skipped`` either way).
        trial: with the per-trial engine, a picklable function of (runner, seed) that runs one trial.
        chunk: with the per-trial engine, trials per task.
        scheduler: the address of a running ``dask.distributed`` scheduler (e.g. ``tcp://host:8786``):
            the batches run there as tasks; None: local worker processes. It is checked and connected to
            before any work (see :func:`~mosaic_drake.experiments.pool.cluster`: refused in one
            sentence when it does not answer as a scheduler, or has no worker, within
            ``MOSAIC_DRAKE_CLUSTER_TIMEOUT`` seconds, default 30).
        on_trials: called with each finished task's :class:`TrialOutcome` list, as it finishes.
        done: trials of this sweep that already ran (:class:`TrialOutcome` rows, e.g. a
            :class:`TrialsFile`'s ``done``, kept from an earlier run of the same :func:`sweep_key`):
            they are not run again, and are part of the result.

    Raises:
        IncompleteRunError: some trials were lost and could not be run again; ``exc.result`` is the
            :class:`SweepResult` of the trials that ran (the lost ones in its ``not_run``, in no cell).
        InvalidParameterError: a bad config or argument, before any work (a task's refusal too).
    """
    config = SweepConfig() if config is None else config
    if trial is not run_trial and config.engine != "per-trial":
        raise InvalidParameterError("trial", "a custom trial function needs engine='per-trial'.")
    _check_ranges(config)
    done = _check_done(config, done)
    if scheduler is not None:
        scheduler = check_scheduler_address(scheduler)
    start = time.perf_counter()
    with (cluster(scheduler) if scheduler is not None else _no_cluster()) as client:
        return _run_sweep(config, progress, trial, chunk, client, on_trials, done, start)


@contextlib.contextmanager
def _no_cluster():
    yield None


def _run_sweep(config, progress, trial, chunk, client, on_trials, done, start) -> SweepResult:
    choice = search_teacher(config, on_skip=_say_skipped if progress else None)
    teacher_seed, teacher_run, skipped, teacher = choice.seed, choice.result, choice.skipped, choice.teacher

    spec, priors, recognized = prior_spec(config.prior), {}, {}
    observer = observe if config.engine == "per-trial" else observe_batched  # each engine's own arithmetic
    for R in config.R_values:
        observation = observer(teacher, config=config.observer(R))
        learner = config.learner(R)
        priors[R] = (spec.name, spec.payload(observation, dt=learner.dt,
                                             min_symbol_duration=learner.min_symbol_duration))
        recognized[R] = observation.symbols

    workers = config.workers or os.cpu_count() or 1
    ran = {(o.R, o.imitation, o.seed) for o in done}
    missing = [cell for cell in _cells(config) if cell not in ran]
    if config.engine == "per-trial":
        tasks = []
        for R in config.R_values:
            for imitation in (False, True):
                seeds = [s for R_, i_, s in missing if R_ == R and i_ == imitation]
                tasks += [(config, R, imitation, priors[R] if imitation else None, seeds[i:i + chunk], trial)
                          for i in range(0, len(seeds), chunk)]
        function, cells_of = _run_task, lambda task: [(task[1], task[2], s) for s in task[4]]
    else:
        tasks = _batched_tasks(config, {R: spec.batch(payload) for R, (_, payload) in priors.items()}, workers,
                               missing)
        function, cells_of = _run_batch_task, lambda task: task[1]
    outcomes: list[TrialOutcome] = list(done)
    not_run: list[dict] = []
    bar = _progress(config.trials * len(config.R_values) * 2, progress, initial=len(done))
    # The bar moves by trials: a running batch reports the fraction of its ticks done, counted as that
    # fraction of its trials (whole ones), and the rest when it finishes.
    shown: dict = {}  # id(task) -> trials of it on the bar

    def moved(task, fraction):
        count = min(len(cells_of(task)) - 1, int(fraction * len(cells_of(task))))
        if count > shown.get(id(task), 0):
            bar.update(count - shown.get(id(task), 0))
            shown[id(task)] = count

    def finished(task, result):
        outcomes.extend(result)
        if on_trials is not None:
            on_trials(result)
        bar.update(len(result) - shown.pop(id(task), 0))

    def lost(task, reason):
        not_run.extend({"R": R, "imitation": imitation, "seed": seed, "reason": reason}
                       for R, imitation, seed in cells_of(task))
        bar.update(-shown.pop(id(task), 0))  # none of its trials ran

    try:
        run_tasks(tasks, function, workers=workers, client=client, on_done=finished, on_lost=lost,
                  on_progress=moved if progress else None)
    finally:
        bar.close()
    order = {R: k for k, R in enumerate(config.R_values)}
    outcomes.sort(key=lambda o: (order[o.R], o.imitation, o.seed))
    not_run.sort(key=lambda t: (order[t["R"]], t["imitation"], t["seed"]))
    limit = config.plant_spec().implausible_input
    cells = [
        summarize(R, imitation, [o for o in outcomes if o.R == R and o.imitation == imitation],
                  implausible_input=limit)
        for R in config.R_values for imitation in (False, True)
    ]
    result = SweepResult(
        config=config, teacher_seed=teacher_seed, teacher_symbols=teacher_run.symbols,
        teacher_time_to_goal=teacher_run.time_to_goal, recognized_symbols=recognized,
        cells=cells, trials=outcomes, elapsed=time.perf_counter() - start, teacher_skipped=skipped,
        not_run=not_run, teacher_settle_time=teacher_run.settle_time,
    )
    if not_run:
        raise IncompleteRunError("trials", len(not_run), len(outcomes) + len(not_run),
                                 [t["reason"] for t in not_run], result=result)
    return result


def _progress(total: int, enabled: bool, initial: int = 0):
    tqdm.monitor_interval = 0  # no monitor thread: the worker pool forks after this
    return tqdm(total=total, initial=initial, desc="sweep trials", unit="trial", disable=not enabled,
                leave=False, smoothing=0.1)  # the bar shows trials/s and the time left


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
    from ..viz.plots import figure_fig8, figure_png  # Matplotlib only when a figure is drawn

    atomic_write(paths["png"], figure_png(figure_fig8(result.cells)))
    return paths


class TrialsFile:
    """Per-trial rows streamed to a CSV file as the tasks finish (``pandas.read_csv(path)`` opens it).

    CSV, not Parquet: it needs no extra library, appends row groups as they come without rewriting, and
    keeps memory bounded however many trials stream through. The rows go to ``path.partial`` and are
    renamed onto ``path`` when the block ends without an error, so an existing file is replaced only by
    a complete one. Only trials that ran have a row.

    While the block runs, the folder is locked (:func:`~mosaic_drake.storage.files.output_lock`): a second
    run on it is refused, naming this one's PID. ``path.partial`` is made under a temporary name and
    renamed into place, so it is never written through a link; an existing one that is a link, or not a
    regular file, is refused.

    Resuming: ``key`` (the sweep's :func:`sweep_key`) is kept beside the partial file, in
    ``path.partial.json``. Opened on a partial file of the same key (a sweep that was interrupted, or
    ended with trials not run), the block reads its complete rows back as ``done`` (pass them to
    :func:`run_sweep`'s ``done``) and keeps them in the new partial file; a partial file of another key,
    or of none, is refused, never overwritten. A block that ends on an error before any row leaves no
    partial file.
    """

    COLUMNS = ("R", "imitation", "seed", "success", "stays", "time_to_goal", "peak_torque", "error", "symbols",
               "settle_time")
    #: The columns of a file written before ``settle_time`` (read back with no settle time).
    OLD_COLUMNS = COLUMNS[:-1]

    def __init__(self, path, key: Optional[str] = None, *, name: str = "path"):
        self.path = Path(path)
        self.key = key
        self.name = name
        self._partial = self.path.with_name(self.path.name + ".partial")
        self._meta = self.path.with_name(self.path.name + ".partial.json")
        self._fd = None
        self._lock = None
        self.done: list[TrialOutcome] = []
        self.written = 0

    def __enter__(self):
        self._lock = output_lock(self.path.parent, self.name)
        self._lock.__enter__()
        try:
            self.done = self._read_back()
            self._start()
        except BaseException:
            self._lock.__exit__(*sys.exc_info())
            raise
        return self

    def _refuse(self, why: str):
        raise InvalidParameterError(self.name, f"{self.name} {self.path.parent}: {why}")

    def _read_back(self) -> list:
        """The complete rows of an existing partial file of this key (none when there is no file)."""
        try:
            mode = os.lstat(self._partial).st_mode
        except FileNotFoundError:
            return []
        if stat.S_ISLNK(mode):
            self._refuse(f"{self._partial} is a symbolic link; rows are never written through a link "
                         "(remove it).")
        if not stat.S_ISREG(mode):
            self._refuse(f"{self._partial} is not a regular file (remove it).")
        key = None
        try:
            if stat.S_ISREG(os.lstat(self._meta).st_mode):
                key = json.loads(self._meta.read_text()).get("key")
        except (OSError, ValueError, AttributeError):
            key = None
        if self.key is None or key != self.key:
            self._refuse(f"{self._partial} holds the rows of another sweep (interrupted or incomplete, with "
                         "other settings); rerun that sweep to complete it, or move the file away.")
        fd = os.open(self._partial, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
        with os.fdopen(fd, "rb") as f:
            text = f.read().decode("utf-8", errors="replace")
        text = text[:text.rfind("\n") + 1]  # a row cut short by a kill has no newline yet: dropped
        rows = csv.reader(io.StringIO(text))
        if next(rows, None) not in (list(self.COLUMNS), list(self.OLD_COLUMNS)):
            self._refuse(f"{self._partial} is not a trials file of this version (remove it or move it away).")
        done, seen = [], set()
        for row in rows:
            outcome = _row_outcome(row)
            if outcome is not None and (outcome.R, outcome.imitation, outcome.seed) not in seen:
                seen.add((outcome.R, outcome.imitation, outcome.seed))
                done.append(outcome)
        return done

    def _start(self) -> None:
        folder = self.path.parent
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{self._partial.name}.", suffix=".tmp")
        try:
            umask = os.umask(0)
            os.umask(umask)
            os.fchmod(fd, 0o666 & ~umask)
            self._fd = fd
            self._append([self.COLUMNS])
            self._append(_row(o) for o in self.done)
            if self.key is not None:
                atomic_write(self._meta, json.dumps({"key": self.key}))  # before the rows are in place
            os.replace(tmp, self._partial)
        except BaseException:
            self._fd = None
            os.close(fd)
            Path(tmp).unlink(missing_ok=True)
            raise

    def _append(self, rows) -> None:
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerows(rows)
        data = buffer.getvalue().encode()
        while data:  # whole rows in one write: an interruption cuts no row in two
            data = data[os.write(self._fd, data):]

    def write(self, outcomes) -> None:
        outcomes = list(outcomes)
        rows = [_row(o) for o in outcomes]
        # Ctrl-C and SIGTERM wait until the rows are in the file and counted: a signal between the two
        # would leave rows on disk that the count (and so the stop's message and the file's keeping) missed.
        blocked = threading.current_thread() is threading.main_thread()
        if blocked:
            previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            self._append(rows)
            self.written += len(outcomes)
        finally:
            if blocked:
                signal.pthread_sigmask(signal.SIG_SETMASK, previous)

    def __exit__(self, kind, value, traceback):
        try:
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None
                if kind is None:
                    os.replace(self._partial, self.path)
                    self._meta.unlink(missing_ok=True)
                elif not self.written and not self.done:  # stopped before any row: nothing to keep
                    self._partial.unlink(missing_ok=True)
                    self._meta.unlink(missing_ok=True)
        finally:
            self._lock.__exit__(kind, value, traceback)
        return False  # stopped part-way: the rows so far stay in ``partial``

    @property
    def partial(self) -> Path:
        return self._partial


def _row(o: TrialOutcome) -> list:
    values = []
    for column in TrialsFile.COLUMNS:
        value = getattr(o, column)
        values.append("" if value is None else " ".join(str(value).split()) if isinstance(value, str) else value)
    return values


def _row_outcome(row: list) -> Optional[TrialOutcome]:
    """A row of a trials file as the trial's outcome; None for a row that is not well formed."""
    flags = {"True": True, "False": False}
    if len(row) == len(TrialsFile.OLD_COLUMNS):
        row = row + [""]
    if len(row) != len(TrialsFile.COLUMNS):
        return None
    R, imitation, seed, success, stays, time_to_goal, peak_torque, error, symbols, settle_time = row
    try:
        outcome = TrialOutcome(
            R=float(R), imitation=flags[imitation], seed=int(seed), success=flags[success],
            stays=flags[stays], time_to_goal=float(time_to_goal) if time_to_goal else None,
            peak_torque=float(peak_torque) if peak_torque else None, symbols=symbols or None,
            error=error or None, settle_time=float(settle_time) if settle_time else None)
    except (KeyError, ValueError):
        return None
    times = (outcome.time_to_goal, outcome.settle_time)
    if not math.isfinite(outcome.R) or any(v is not None and not math.isfinite(v) for v in times):
        return None
    return outcome
