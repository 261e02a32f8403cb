"""The timing benchmark of imitation by symbols: no imitation, the time-indexed
prior (the paper's) and the symbolic prior, against teachers whose clock differs from the learner's.

The teachers (:func:`teachers`), all from the paper's teacher (R = 0.001 from θ1 = π/6, seed 0, 30 s
sampled every 0.01 s, in the swing-up region from 1.93 s on) unless named otherwise:

* ``paper``: the paper's teacher as it is;
* ``slower1.5``, ``slower2.5``: its ``t`` multiplied by 1.5 / 2.5 (its states, velocities included,
  unchanged: the same movement on a slower clock); ``faster1.5``, ``faster2.5``: ``t`` divided by
  1.5 / 2.5. ``observe`` resamples each to the 0.01 s tick (×2.5 is 2.5× coarser than the tick, and its
  :class:`~mosaic_drake.storage.teacher.TeacherResolutionWarning` is silenced here);
* ``later1s``, ``later3s``: the prior starts late. The record is prepended with 1 s / 3 s of its first
  state (θ1 = π/6 at rest) held, on the same 0.01 s grid, so what the teacher does at t the shifted
  teacher does at t + 1 s / t + 3 s;
* ``earlier1s``, ``earlier3s``: the prior starts early. The record's first 1 s / 3 s are dropped and
  the rest is re-timed to start at 0, so what the teacher does at t the shifted teacher does at
  t − 1 s / t − 3 s (``earlier3s`` begins after the teacher has already reached the top at 1.93 s);
* ``trajopt``: Drake's ``DirectCollocation`` swing-up from θ1 = π/12
  (``benchmarks/make_trajopt_teacher.py``, 40 knots, |u| ≤ 50 N·m, 4–8 s), written to a temporary CSV
  and read back.

Every learner observes each teacher with its OWN modules (its R; σ_obs = 2, ε = 0.02, the paper's
observation), then runs 30 s from (θ1, 0, 0, 0) with noise N(0, dt) per tick, σ = 1, seeds 0..trials−1:

* ``none``: no prior (it does not depend on the teacher: run once per start and R);
* ``time``: log λ_obs(t) fed back at the same t (after the record ends, its last row is held);
* ``symbolic``: the belief over the recognized sequence (README, "Imitation by symbols"), its
  schedule from :func:`~mosaic_drake.core.symbolic.symbolic_schedule` of the same log λ_obs.

All trials run on the batched engine (:func:`~mosaic_drake.experiments.batch.run_batch`), one batch per
R holding every teacher, start, condition and seed (a trial's outcome depends only on its own config and
seed, not on what else is in its batch). Per cell: successes (in the swing-up region at some tick
within 30 s), the Wilson 95 % interval, the mean time to goal over the successes, and the median peak
|u| over all the cell's trials.

Usage: ``python benchmarks/bench_symbolic.py [--trials 50] [--out table.md]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import statistics
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from mosaic_drake import ObserveConfig, SwingUpConfig, SwingUpRunner, Teacher, observe, plant_spec
from mosaic_drake.core.symbolic import symbolic_schedule
from mosaic_drake.experiments.batch import run_batch
from mosaic_drake.experiments.sweep import wilson_interval
from mosaic_drake.storage.teacher import TeacherResolutionWarning
from mosaic_drake.systems.batched import BatchTrial

DT = 0.01
TEACHER_NAMES = ("paper", "slower1.5", "slower2.5", "faster1.5", "faster2.5",
                 "later1s", "later3s", "earlier1s", "earlier3s", "trajopt")
DESCRIPTIONS = {
    "paper": "the paper's teacher (R = 0.001 from π/6)",
    "slower1.5": "t × 1.5", "slower2.5": "t × 2.5",
    "faster1.5": "t / 1.5", "faster2.5": "t / 2.5",
    "later1s": "1 s of its first state prepended (the prior starts 1 s late)",
    "later3s": "3 s of its first state prepended (the prior starts 3 s late)",
    "earlier1s": "its first 1 s dropped (the prior starts 1 s early)",
    "earlier3s": "its first 3 s dropped (the prior starts 3 s early)",
    "trajopt": "DirectCollocation swing-up from π/12 (benchmarks/make_trajopt_teacher.py)",
}
STARTS = (0.05, math.pi / 12, math.pi / 4)
R_VALUES = (0.0001, 0.001, 0.005, 0.01)
CONDITIONS = ("none", "time", "symbolic")
NO_TEACHER = "—"  # the teacher column of the no-imitation rows


@dataclass(frozen=True)
class Row:
    """One cell: a teacher (``—`` for no imitation), a start θ1, an R and a condition."""

    teacher: str
    theta1: float
    R: float
    condition: str
    successes: int
    trials: int
    interval: tuple
    mean_time_to_goal: Optional[float]
    median_peak_torque: float

    @property
    def rate(self) -> float:
        return self.successes / self.trials if self.trials else float("nan")


def paper_teacher() -> Teacher:
    """The paper's teacher: R = 0.001 from θ1 = π/6, seed 0."""
    return Teacher.from_result(SwingUpRunner(SwingUpConfig(R=0.001)).run(seed=0))


def warped(teacher: Teacher, factor: float, name: str) -> Teacher:
    """``teacher`` on a clock ``factor`` times slower (its ``t`` times ``factor``, states unchanged)."""
    return Teacher(t=teacher.t * factor, x=teacher.x, source=name)


def shifted(teacher: Teacher, seconds: float, name: str) -> Teacher:
    """``teacher`` ``seconds`` later (> 0: its first state held that long first) or earlier (< 0: its
    first ``-seconds`` dropped), on its own sample spacing, starting at t = 0."""
    h = float(np.median(np.diff(teacher.t)))
    k = int(round(abs(seconds) / h))
    if seconds >= 0:
        x = np.concatenate([np.repeat(teacher.x[:1], k, axis=0), teacher.x])
    else:
        x = teacher.x[k:]
    return Teacher(t=h * np.arange(len(x)), x=x, source=name)


def trajopt_teacher() -> Teacher:
    """Drake's DirectCollocation swing-up (``make_trajopt_teacher.py`` next to this file)."""
    path = Path(__file__).resolve().parent / "make_trajopt_teacher.py"
    spec = importlib.util.spec_from_file_location("make_trajopt_teacher", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    with tempfile.TemporaryDirectory() as tmp:
        return module.make_trajopt_teacher(Path(tmp) / "trajopt_teacher.csv")


def teachers(names: Sequence[str] = TEACHER_NAMES) -> dict:
    """The benchmark's teachers by name (see the module docstring), in the order of ``names``."""
    unknown = [n for n in names if n not in TEACHER_NAMES]
    if unknown:
        raise ValueError(f"unknown teacher(s) {unknown}; known: {', '.join(TEACHER_NAMES)}")
    paper = paper_teacher()
    make = {
        "paper": lambda: paper,
        "slower1.5": lambda: warped(paper, 1.5, "slower1.5"),
        "slower2.5": lambda: warped(paper, 2.5, "slower2.5"),
        "faster1.5": lambda: warped(paper, 1 / 1.5, "faster1.5"),
        "faster2.5": lambda: warped(paper, 1 / 2.5, "faster2.5"),
        "later1s": lambda: shifted(paper, 1.0, "later1s"),
        "later3s": lambda: shifted(paper, 3.0, "later3s"),
        "earlier1s": lambda: shifted(paper, -1.0, "earlier1s"),
        "earlier3s": lambda: shifted(paper, -3.0, "earlier3s"),
        "trajopt": trajopt_teacher,
    }
    return {name: make[name]() for name in names}


def _summarize(teacher, theta1, R, condition, results) -> Row:
    wins = [r for r in results if r.success]
    times = [r.time_to_goal for r in wins]
    return Row(teacher=teacher, theta1=theta1, R=R, condition=condition, successes=len(wins),
               trials=len(results), interval=wilson_interval(len(wins), len(results)),
               mean_time_to_goal=statistics.fmean(times) if times else None,
               median_peak_torque=float(np.median([r.peak_torque for r in results])))


def run_cells(teachers: dict, starts: Sequence[float] = STARTS, R_values: Sequence[float] = R_VALUES,
              trials: int = 50, conditions: Sequence[str] = CONDITIONS) -> list[Row]:
    """Every cell (teacher × start × R × condition, ``trials`` seeds 0..trials−1 each) on the batched
    engine, one batch per R. The ``none`` cells, which need no teacher, appear once per (start, R) with
    teacher ``—``. Returns the rows: first the no-imitation ones, then by teacher, start, R, condition."""
    acrobot = plant_spec("acrobot")
    cells = {}  # (teacher, θ1, R, condition) → results
    for R in R_values:
        modules = tuple(acrobot.modules(R))  # built once per R; the batch caches by identity
        tables, batch, keys = [], [], []
        if "none" in conditions:
            for theta1 in starts:
                keys.append((NO_TEACHER, theta1, R, "none"))
                batch += [BatchTrial(modules=modules, x0=(theta1, 0.0, 0.0, 0.0), seed=s) for s in range(trials)]
        for name, teacher in teachers.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", TeacherResolutionWarning)
                log_lam = observe(teacher, config=ObserveConfig(R=R, dt=DT), modules=modules).log_lam
            tables.append(log_lam)
            schedule = tuple(tuple(v.tolist()) for v in symbolic_schedule(log_lam, DT))
            for theta1 in starts:
                x0 = (theta1, 0.0, 0.0, 0.0)
                if "time" in conditions:
                    keys.append((name, theta1, R, "time"))
                    batch += [BatchTrial(modules=modules, x0=x0, seed=s, prior=len(tables) - 1)
                              for s in range(trials)]
                if "symbolic" in conditions:
                    keys.append((name, theta1, R, "symbolic"))
                    batch += [BatchTrial(modules=modules, x0=x0, seed=s, schedule=schedule)
                              for s in range(trials)]
        if not batch:
            continue
        results = run_batch(batch, tables, plant="acrobot", dt=DT)
        for i, key in enumerate(keys):
            cells[key] = results[i * trials:(i + 1) * trials]
    order = {c: i for i, c in enumerate(CONDITIONS)}
    names = [NO_TEACHER] + list(teachers)
    keys = sorted(cells, key=lambda k: (names.index(k[0]), starts.index(k[1]), R_values.index(k[2]),
                                        order[k[3]]))
    return [_summarize(*key, cells[key]) for key in keys]


def theta_label(theta1: float) -> str:
    for label, value in (("π/12", math.pi / 12), ("π/4", math.pi / 4), ("π/6", math.pi / 6)):
        if abs(theta1 - value) < 1e-12:
            return label
    return f"{theta1:g}"


def _cell(row: Optional[Row]) -> str:
    if row is None:
        return ""
    lo, hi = row.interval
    t = "—" if row.mean_time_to_goal is None else f"{row.mean_time_to_goal:.1f} s"
    return f"{row.successes}/{row.trials} [{lo:.2f}, {hi:.2f}] · {t} · {row.median_peak_torque:,.0f}"


def markdown_table(rows: Sequence[Row]) -> str:
    """One line per (teacher, θ1, R); per condition: successes/trials [Wilson 95 %] · mean time to goal
    of the successes · median peak |u| [N·m]. The no-imitation column repeats the teacher-free cell."""
    by = {(r.teacher, r.theta1, r.R, r.condition): r for r in rows}
    lines = ["| teacher | θ1 | R | no imitation | time-indexed prior | symbolic prior |",
             "|---|---|---|---|---|---|"]
    seen = []
    for r in rows:
        key = (r.teacher, r.theta1, r.R)
        if r.teacher == NO_TEACHER or key in seen:
            continue
        seen.append(key)
    if not seen:  # only no-imitation rows
        seen = [(NO_TEACHER, r.theta1, r.R) for r in rows]
    for teacher, theta1, R in seen:
        lines.append(f"| {teacher} | {theta_label(theta1)} | {R:g} | "
                     f"{_cell(by.get((NO_TEACHER, theta1, R, 'none')))} | "
                     f"{_cell(by.get((teacher, theta1, R, 'time')))} | "
                     f"{_cell(by.get((teacher, theta1, R, 'symbolic')))} |")
    return "\n".join(lines)


def pooled(rows: Sequence[Row], teacher: str, condition: str) -> tuple:
    """A teacher's cells of one condition pooled over starts and R: (successes, trials, Wilson 95 %,
    mean time to goal over all the successes or None)."""
    cells = [r for r in rows if r.teacher == teacher and r.condition == condition]
    wins, n = sum(r.successes for r in cells), sum(r.trials for r in cells)
    timed = [(r.mean_time_to_goal, r.successes) for r in cells if r.mean_time_to_goal is not None]
    mean = sum(t * k for t, k in timed) / wins if wins else None
    return wins, n, wilson_interval(wins, n), mean


def figure(rows: Sequence[Row]):
    """Per teacher, pooled over the starts and R: the success rate with its Wilson 95 % interval (left)
    and the mean time to goal of the successes (right), for the time-indexed and symbolic priors; the
    no-imitation level as a dashed line. A matplotlib ``Figure`` (no pyplot)."""
    from matplotlib.figure import Figure

    names = list(dict.fromkeys(r.teacher for r in rows if r.teacher != NO_TEACHER))
    fig = Figure(figsize=(max(7.0, 1.1 * len(names) + 3), 4.2), layout="constrained")
    rate_ax, time_ax = fig.subplots(1, 2)
    x = np.arange(len(names))
    width = 0.38
    for offset, condition, label in ((-width / 2, "time", "time-indexed prior"),
                                     (width / 2, "symbolic", "symbolic prior")):
        stats = [pooled(rows, name, condition) for name in names]
        rate = np.array([k / n if n else np.nan for k, n, _, _ in stats])
        lo = np.array([ci[0] for _, _, ci, _ in stats])
        hi = np.array([ci[1] for _, _, ci, _ in stats])
        rate_ax.bar(x + offset, rate, width, yerr=[rate - lo, hi - rate], capsize=3, label=label)
        mean = np.array([np.nan if m is None else m for _, _, _, m in stats])
        time_ax.bar(x + offset, mean, width, label=label)
    wins, n, _, mean = pooled(rows, NO_TEACHER, "none")
    if n:
        rate_ax.axhline(wins / n, color="k", ls="--", lw=1, label="no imitation")
        if mean is not None:
            time_ax.axhline(mean, color="k", ls="--", lw=1, label="no imitation")
    for ax in (rate_ax, time_ax):
        ax.set_xticks(x, names, rotation=45, ha="right")
    rate_ax.set_ylim(0, 1.05)
    rate_ax.set_ylabel("success rate (Wilson 95 %)")
    time_ax.set_ylabel("mean time to goal of the successes [s]")
    rate_ax.legend(loc="lower left", fontsize=8)
    starts = sorted({r.theta1 for r in rows})
    Rs = sorted({r.R for r in rows})
    fig.suptitle(f"pooled over θ1 ∈ {{{', '.join(theta_label(t) for t in starts)}}}, "
                 f"R ∈ {{{', '.join(f'{R:g}' for R in Rs)}}}", fontsize=10)
    return fig


def summary_table(rows: Sequence[Row]) -> str:
    """Per teacher, each condition pooled over the starts and R (see :func:`pooled`), and the median
    over the R = 0.0001 cells of their median peak torques."""
    names = list(dict.fromkeys(r.teacher for r in rows if r.teacher != "—"))
    out = ["| teacher | no imitation | time-indexed prior | symbolic prior | peak |u| at R = 0.0001, time / symbolic [N·m] |",
           "|---|---|---|---|---|"]
    for name in names:
        cells = []
        for teacher, condition in (("—", "none"), (name, "time"), (name, "symbolic")):
            wins, n, (low, high), mean = pooled(rows, teacher, condition)
            cells.append(f"{wins}/{n} [{low:.2f}, {high:.2f}]" + (f" · {mean:.1f} s" if mean else ""))
        peaks = {c: np.median([r.median_peak_torque for r in rows if r.teacher == name and r.condition == c
                               and r.R == 0.0001]) for c in ("time", "symbolic")}
        out.append(f"| {name} | " + " | ".join(cells) + f" | {peaks['time']:,.0f} / {peaks['symbolic']:,.0f} |")
    return "\n".join(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=50, help="seeds 0..trials-1 per cell (default 50)")
    parser.add_argument("--out", type=Path, default=None, help="also write the markdown table here")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    made = teachers()
    built = time.perf_counter() - start
    rows = run_cells(made, STARTS, R_VALUES, args.trials)
    wall = time.perf_counter() - start
    cells = len(rows)
    text = (f"{summary_table(rows)}\n\nPooled over the {len(STARTS)} starts and {len(R_VALUES)} R (successes/trials "
            f"[Wilson 95 %] · mean time to goal of the successes).\n\n{markdown_table(rows)}\n\nEach cell: successes/trials [Wilson 95 %] · mean time to goal of the "
            f"successes · median peak |u| [N·m].\n{cells} cells × {args.trials} trials on the batched engine, "
            f"wall time {wall:.1f} s (teachers {built:.1f} s).\n")
    print(text, end="")
    if args.out is not None:
        args.out.write_text(text)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
