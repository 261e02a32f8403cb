"""The search for the reading that reproduces the paper's claims: Optuna's TPE sampler over the readings
(:data:`SPACE`), each scored by the claims it reproduces with a continuous tie-break.

A reading's objective is its score (the scored claims that hold) plus half the mean *margin* of the
scored claims that do not (how close each came, in [0, 1); see :class:`~.claims.Claim`), so a reading
never outranks one that reproduces one claim more. Readings are run through :func:`~.study.run_study`,
on the local pool or a Dask cluster, a batch of as many as there are workers at a time, and stored in
the study folder's ``readings/`` as a study stores them: a reading the sampler proposes again is read
back, never scored twice. Optuna's record of the search is an SQLite database in the folder
(``search.db``), so a search stopped by Ctrl-C or a crash resumes where it stopped. Every proposal is
drawn by a sampler seeded with ``seed`` and the number of readings completed before it, from the
completed readings only, so an interrupted search resumed gives the very readings an uninterrupted one
gives.

After the search, the ``top`` best distinct readings are run again with ``confirm_trials`` trials per
cell; :func:`search_report` lists them with every claim's numbers and intervals, the best margin each
claim reached anywhere in the search, and the claims no reading reproduces.

Optuna is an optional dependency (``pip install 'mosaic_drake[search]'``).
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, replace
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..core.errors import InvalidParameterError, MosaicError, check_int
from ..core.modules import WRAPS
from ..core.tick import ERROR_SCALES
from .claims import claim_ids, claim_text
from .paper_claims import PLANT
from .study import LITERAL, ONE_HOT, Reading, StudySettings, run_study

#: The readings' space: each field of :class:`~.study.Reading` and the values the search draws from.
SPACE = {
    "torque_limit": (None, 200.0, 100.0, 50.0, 40.0),
    "epsilon": (0.0, 0.01, 0.02, 0.05),
    "sigma": (0.5, 1.0, 2.0, 10.0, 30.0),
    "loop_break": ("midpoint", "exact"),
    "integrator": ("runge_kutta3", "runge_kutta5"),
    "success": ("default", "tight"),
    "teacher": ("first", "median"),
    "learner_start": (None, math.pi / 6),  # None: the plant's imitation start (the acrobot's π/12)
    "teacher_start": (None, math.pi / 12),  # None: the plant's default start (the acrobot's π/6)
    "noise": ("sqrt_dt", "dt", "unit", "white", "velocity"),
    "error_scale": ERROR_SCALES,
    "wrap": WRAPS,
}

STORAGE_NAME = "search.db"


def _optuna():
    try:
        import optuna
    except ImportError:
        raise MosaicError("the reading search needs Optuna: pip install 'mosaic_drake[search]'") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def objective(result: dict) -> float:
    """A reading's score plus half the mean margin of its scored claims that do not hold."""
    missed = [c.get("margin", 0.0) for c in result["claims"] if c.get("scored", True) and not c["holds"]]
    return result["score"] + (0.5 * sum(missed) / len(missed) if missed else 0.0)


def _reading(trial) -> Reading:
    return Reading(**{name: trial.suggest_categorical(name, values) for name, values in SPACE.items()})


def run_search(
    n: int,
    settings: StudySettings,
    out_dir,
    *,
    seed: int = 0,
    top: int = 3,
    confirm_trials: int = 200,
    workers: int = 0,
    scheduler: Optional[str] = None,
    progress: Optional[Callable[[int, int], None]] = None,
    notice: Optional[Callable[[str], None]] = None,
) -> dict:
    """Searches ``n`` readings (counting those a stopped search already completed in ``out_dir``), then
    runs the ``top`` best again at ``confirm_trials`` trials per cell; returns the search as a dict
    (``readings`` in the order searched, each with its ``objective``; ``top``, the confirmed ones,
    ranked by their objective at ``confirm_trials``).

    Raises:
        InvalidParameterError: a bad argument. MosaicError: Optuna is not installed.
        IncompleteRunError: readings were lost (as :func:`~.study.run_study`; a rerun resumes).
    """
    n = check_int("n", n, minimum=1, maximum=100_000)
    top = check_int("top", top, minimum=1, maximum=100)
    confirm_trials = check_int("confirm_trials", confirm_trials, minimum=1, maximum=100_000)
    seed = check_int("seed", seed, minimum=0, maximum=2**31 - 1)
    if not isinstance(settings, StudySettings):
        raise InvalidParameterError("settings", f"settings must be StudySettings, got {type(settings).__name__}.")
    optuna = _optuna()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    storage = optuna.storages.RDBStorage(f"sqlite:///{(out / STORAGE_NAME).resolve()}")
    study = optuna.create_study(study_name="readings", storage=storage, direction="maximize",
                                load_if_exists=True)
    fixed = asdict(settings)
    if study.user_attrs.get("settings", fixed) != fixed:
        raise InvalidParameterError("out_dir", f"{out} holds a search with other settings "
                                               f"({study.user_attrs['settings']}); use another --out.")
    study.set_user_attr("settings", fixed)
    for stale in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(stale.number, state=optuna.trial.TrialState.FAIL)  # asked, never told: stopped there
    complete = lambda: study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    batch = workers or os.cpu_count() or 1  # as many readings at a time as run_study has workers
    while len(complete()) < n:
        done = len(complete())
        asked = []
        for k in range(min(batch, n - done)):
            study.sampler = optuna.samplers.TPESampler(seed=seed + done + k, n_startup_trials=10)
            asked.append(study.ask())
        readings = [_reading(trial) for trial in asked]
        found = run_study(list(dict.fromkeys(readings)), settings, out, workers=workers, scheduler=scheduler,
                          notice=notice)
        results = {Reading(**r["params"]): r for r in found["readings"]}
        for trial, reading in zip(asked, readings):
            study.tell(trial, objective(results[reading]))
        if progress is not None:
            progress(len(complete()), n)
    searched = sorted(complete(), key=lambda t: t.number)[:n]
    order = list(dict.fromkeys(Reading(**t.params) for t in searched))
    found = run_study(order, settings, out, workers=workers, scheduler=scheduler, notice=notice)
    readings = [dict(r, objective=objective(r)) for r in found["readings"]]
    # Sorts are stable: ties keep the search's order.
    best = sorted(readings, key=lambda r: -r["objective"])[:top]
    confirmed = run_study([Reading(**r["params"]) for r in best], replace(settings, trials=confirm_trials),
                          out, workers=workers, scheduler=scheduler, notice=notice)
    ranked = sorted((dict(r, objective=objective(r)) for r in confirmed["readings"]), key=lambda r: -r["objective"])
    return {"settings": asdict(settings), "searched": len(searched), "readings": readings,
            "confirm_trials": confirm_trials, "top": ranked}


def _numbers(claim: dict) -> dict:
    """A claim's own numbers in a reading's result: all it recorded but its id, verdict and margin."""
    return {k: v for k, v in claim.items() if k not in ("id", "holds", "scored", "margin")}


def search_report(search: dict, figures=None) -> str:
    """The search in words: the top readings re-run, every claim's numbers and intervals there, the best
    margin each claim reached anywhere, and the claims no reading reproduces.

    ``figures``: the top readings' mechanism figures, in rank order, as
    :func:`~mosaic_drake.experiments.mechanisms.write_mechanism_figures` returns them; each is linked
    under its reading by its file name (the report is written beside them). [] for a search of another
    plant than the acrobot, which the report says has none; None (the default): no word of them.
    """
    ids, reported = claim_ids(search["readings"]), claim_ids(search["readings"], scored=False)
    if figures is not None:
        figures = [Path(f).name for f in figures]
        if figures and len(figures) != len(search["top"]):
            raise InvalidParameterError("figures", f"figures must be one per top reading ({len(search['top'])}), "
                                                   f"got {len(figures)}.")

    def name(params) -> str:
        return ", ".join(f"{k}={v}" for k, v in params.items() if v != getattr(LITERAL, k)) or "literal"

    lines = ["# Reading search", "",
             f"{search['searched']} readings searched ({len(search['readings'])} distinct) at "
             f"{search['settings']['trials']} trials per cell; the best {len(search['top'])} re-run at "
             f"{search['confirm_trials']} trials per cell.", ""]
    plant = search["settings"].get("plant", PLANT)
    if figures == [] and plant != PLANT:
        lines += [f"No mechanism figure: the runs of the paper's Figs. 6 and 7 are the {PLANT}'s, and this "
                  f"search is of the {plant}.", ""]
    for rank, r in enumerate(search["top"], 1):
        lines += [f"## {rank}. {name(r['params'])}: {r['score']} of {len(ids)} claims", ""]
        if figures:
            lines += [f"![The mechanism under reading {rank}: θ1, θ2 and λ against t of Fig. 6's and "
                      f"Fig. 7's runs]({figures[rank - 1]})", ""]
        if r.get("error"):
            lines += [f"No claim could be scored: {r['error']}", ""]
            continue
        for c in r["claims"]:
            if c["id"] not in ids:
                continue
            numbers = _numbers(c)
            lines.append(f"- `{c['id']}` {'holds' if c['holds'] else 'does not hold'} (margin {c['margin']:.2f}): "
                         f"{numbers}")
        lines += ["", "Reported, not scored:", ""]
        for c in r["claims"]:
            if c["id"] in reported:
                numbers = _numbers(c)
                lines.append(f"- `{c['id']}` {'holds' if c['holds'] else 'does not hold'}: {numbers}")
        if r.get("one_hot"):
            lines.append(f"- λ_obs one-hot (largest entry > {ONE_HOT:g}) in this share of the observer's ticks, "
                         f"by teacher R and observer R: {r['one_hot']}")
        lines.append("")
    lines += ["## Each claim's best anywhere in the search", ""]
    never = []
    for i in ids:
        cells = [(c, r) for r in search["readings"] for c in r["claims"] if c["id"] == i]
        c, r = max(cells, key=lambda cr: cr[0]["margin"])
        holds = sum(c["holds"] for c, _ in cells)
        if not holds:
            never.append(i)
        numbers = _numbers(c)
        lines.append(f"- `{i}`: holds in {holds} of {len(cells)} readings; best margin {c['margin']:.2f} "
                     f"under {name(r['params'])} (at {search['settings']['trials']} trials per cell: {numbers})")
    lines += ["", "No reading searched reproduces: " + (", ".join(f"`{i}`" for i in never) or "(none)") + "."]
    lines += ["", "## Reported, not scored, across the search", "",
              "The mechanisms the study measured (`mechanism-…`), the looser variants and the other "
              "learners, with the share of one-hot λ_obs ticks:", ""]
    for i in reported:
        cells = [c for r in search["readings"] for c in r["claims"] if c["id"] == i]
        lines.append(f"- `{i}` ({claim_text(i)}): holds in {sum(c['holds'] for c in cells)} of {len(cells)} readings.")
    shares = [v for r in search["readings"] for v in (r.get("one_hot") or {}).values()]
    if shares:
        lines.append(f"- λ_obs is one-hot (largest entry > {ONE_HOT:g}) in a median {np.median(shares):.1%} of the "
                     f"observer's ticks over the searched readings (from {min(shares):.1%} to {max(shares):.1%}).")
    return "\n".join(lines) + "\n"
