"""Choosing a teacher: which of a set of seeded candidate swing-ups another learner observes and imitates.

The sweep and the study both need a teacher: a run of torque cost R from the plant's start that swings
up and stays up. :func:`select_teacher` is the one rule, for both. It runs the candidates of the given
seeds on an engine, skips every candidate that diverges, fails, does not swing up or does not stay up
(each named, with the reason, in :attr:`TeacherChoice.skipped`), and picks by ``rule``:

* ``"first"``: the first good candidate in seed order (on the per-trial engine the later seeds are not
  run at all, so ``successful`` is 1 and ``skipped`` holds the seeds before it; batched, all run);
* ``"median"``: the good candidate of median time to goal (ties by seed), a typical swing-up rather
  than the luckiest.

The sweep runs its candidates on the per-trial engine (``engine="per-trial"``: the teacher is a full
:class:`~mosaic_drake.experiments.swingup.SwingUpResult`, torques and λ included); the study on the
batched engine (``engine="batched"``: all candidates as one system, states recorded). Only when no
candidate is good is the choice refused, with the reasons.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from ..core.errors import InvalidParameterError, MosaicError, check_seed
from ..storage.teacher import Teacher
from .batch import run_batch, trial_from_config
from .config import SwingUpConfig
from .swingup import SwingUpRunner

#: How :func:`select_teacher` picks among the good candidates.
TEACHER_RULES = ("first", "median")
#: The engines a candidate can run on.
TEACHER_ENGINES = ("per-trial", "batched")


@dataclass(frozen=True)
class TeacherChoice:
    """The chosen candidate: its ``seed``, the :class:`~mosaic_drake.storage.teacher.Teacher` made of
    it, its ``time_to_goal`` [s], ``successful`` (how many of the candidates that ran swung up and
    stayed), ``skipped`` (``{"seed", "reason"}`` per candidate passed over, in seed order) and ``result``
    (the run itself: a ``SwingUpResult`` per trial, a ``BatchResult`` batched)."""

    seed: int
    teacher: Teacher
    time_to_goal: float
    successful: int
    skipped: list = field(default_factory=list)
    result: Any = field(default=None, compare=False, repr=False)


def _per_trial(config: SwingUpConfig, seeds: Sequence[int]) -> Iterator[tuple[int, Any, Optional[str]]]:
    runner = SwingUpRunner(config)
    for seed in seeds:
        try:
            yield seed, runner.run(seed=seed), None
        except Exception as exc:  # diverged or failed: this candidate only
            yield seed, None, f"{type(exc).__name__}: {exc}"


def _batched(config: SwingUpConfig, seeds: Sequence[int], modules, loop_break: str):
    trials = [trial_from_config(config, modules, seed) for seed in seeds]
    runs = run_batch(trials, plant=config.plant, success=config.success, dt=config.dt,
                     duration=config.duration, simulator=config.simulator, loop_break=loop_break, states=True)
    for seed, run in zip(seeds, runs):
        yield seed, (None if run.error else run), run.error


def _teacher_of(run, config: SwingUpConfig, seed: int, engine: str) -> Teacher:
    if engine == "per-trial":
        return Teacher.from_result(run)
    return Teacher(t=np.arange(len(run.states)) * config.dt, x=run.states, config=config.to_dict(),
                   source=f"<teacher candidate, seed {seed}>")


def select_teacher(config: SwingUpConfig, seeds: Sequence[int], *, engine: str = "per-trial",
                   rule: str = "first", modules=None, loop_break: str = "midpoint",
                   on_skip: Optional[Callable[[dict], None]] = None, hint: str = "") -> TeacherChoice:
    """The teacher among the candidates ``config`` run with each of ``seeds`` (see the module docstring).

    Args:
        config: the candidates' swing-up (plant, R, start, noise, success region, integrator...).
        seeds: their noise seeds, in the order "first" reads them.
        engine: ``"per-trial"`` or ``"batched"``. rule: ``"first"`` or ``"median"``.
        modules: the batched engine's modules (default: the plant's for ``config.R``).
        loop_break: the batched engine's loop break (the per-trial engine has its own).
        on_skip: called with each skipped candidate's ``{"seed", "reason"}`` as it is skipped.
        hint: what the refusal suggests doing, e.g. which setting to raise.

    Raises:
        MosaicError: no candidate swung up and stayed up (the message lists why, per seed).
    """
    if engine not in TEACHER_ENGINES:
        raise InvalidParameterError("engine", f"engine must be one of {', '.join(TEACHER_ENGINES)}, got {engine!r}.")
    if rule not in TEACHER_RULES:
        raise InvalidParameterError("rule", f"rule must be one of {', '.join(TEACHER_RULES)}, got {rule!r}.")
    seeds = [check_seed("seeds", s) for s in seeds]
    if not seeds:
        raise InvalidParameterError("seeds", "at least one teacher candidate is needed.")
    if engine == "per-trial":
        candidates = _per_trial(config, seeds)
    else:
        modules = tuple(config.plant_spec().modules(config.R)) if modules is None else tuple(modules)
        candidates = _batched(config, seeds, modules, loop_break)
    good, skipped = [], []
    for seed, run, error in candidates:
        if run is not None and run.success and run.stays:
            good.append((run.time_to_goal, seed, run))
            if rule == "first" and engine == "per-trial":  # the later seeds need not run
                break
            continue
        reason = error or ("swung up but did not stay up" if run.success else "did not swing up")
        skipped.append({"seed": seed, "reason": reason})
        if on_skip is not None:
            on_skip(skipped[-1])
    if not good:
        reasons = "; ".join(f"seed {s['seed']}: {s['reason']}" for s in skipped[:5])
        more = f"; and {len(skipped) - 5} more" if len(skipped) > 5 else ""
        span = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}-{seeds[-1]}"
        raise MosaicError(
            f"None of the {len(seeds)} teacher candidates (the {config.plant}, R = {config.R:g}, {span}) "
            f"swung up and stayed up ({reasons}{more}){'; ' + hint if hint else ''}.")
    if rule == "median":
        good.sort(key=lambda g: (g[0], g[1]))
    time, seed, run = good[(len(good) - 1) // 2] if rule == "median" else good[0]
    return TeacherChoice(seed=seed, teacher=_teacher_of(run, config, seed, engine), time_to_goal=time,
                         successful=len(good), skipped=skipped, result=run)
