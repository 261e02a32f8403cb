"""Running a batch of trials on the batched engine (:class:`~mosaic_drake.systems.batched.BatchedMosaic`).

:func:`run_batch` builds the one system for all trials of a batch, makes it the root of a Drake
``Simulator`` with the runs' fixed-step integrator (error control off: a NaN makes error-controlled RK3
loop forever, and one stiff trial would shrink every trial's step), simulates whole ticks and returns
one small record per trial. No trajectories are kept unless symbols are asked for (then only each
trial's dominant module per tick, one byte each).
"""

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from ..core.errors import DT_RANGE, InvalidParameterError, check_positive, check_range, check_ticks
from ..core.modules import with_wrap
from ..core.symbols import symbols_from_dominant
from ..plants import plant_spec
from ..systems.batched import FAILURES, BatchedMosaic, BatchTrial
from .config import SuccessRegion, check_region, default_simulator


@dataclass(frozen=True)
class BatchResult:
    """One trial's outcome on the batched engine (what a sweep keeps of it).

    ``time_to_goal`` is the first entry into the goal region and ``settle_time`` the tick from which it
    stays inside to the end of the run [s], as a single run's
    (:func:`~mosaic_drake.experiments.swingup.goal_times`); None when there is none, or the trial failed.
    """

    success: bool
    stays: bool
    time_to_goal: Optional[float]
    peak_torque: float
    final_state: tuple
    symbols: Optional[str] = None
    error: Optional[str] = None
    excursion: tuple = ()
    states: Optional[np.ndarray] = field(default=None, compare=False, repr=False)
    settle_time: Optional[float] = None


def run_batch(
    trials: Sequence[BatchTrial],
    prior_tables: Sequence[np.ndarray] = (),
    *,
    plant,
    success: SuccessRegion = SuccessRegion(),
    dt: float = 0.01,
    duration: float = 30.0,
    simulator=None,
    symbols: bool = False,
    min_symbol_duration: float = 0.1,
    states: bool = False,
    loop_break: str = "midpoint",
    progress=None,
) -> list[BatchResult]:
    """Simulates ``trials`` in one :class:`~mosaic_drake.systems.batched.BatchedMosaic` and returns
    one :class:`BatchResult` per trial, in order.

    Args:
        trials: the trials. prior_tables: the log-prior tables (T, n) they index.
        plant: the plant (a name or a :class:`~mosaic_drake.plants.base.PlantSpec`; its ``derivative``
            steps the trials). Required: the trials' modules do not say which plant they linearize.
        success: the success region; a trial *stays* when inside at every tick of its last
            ``success.stay`` seconds. dt, duration: the tick and the run's length [s] (whole ticks).
        simulator: Drake's ``SimulatorConfig`` (default: fixed-step RK3, one step per tick).
        symbols: also report each trial's symbol sequence. states: also keep each trial's states per
            tick (``BatchResult.states``, ticks × nx). loop_break: see
            :class:`~mosaic_drake.systems.batched.BatchedMosaic`.
        progress: called with the fraction of the batch's ticks done, about a hundred times a run
            (e.g. :func:`~mosaic_drake.experiments.pool.report_progress`); it changes no number.
    """
    spec = plant_spec(plant)
    success = check_region(success)  # None or another type: refused naming success
    dt = check_range("dt", dt, *DT_RANGE, unit=" s")
    ticks = check_ticks("duration", check_positive("duration", duration), dt)
    if progress is not None and not callable(progress):
        raise InvalidParameterError("progress", f"progress must be callable, got {type(progress).__name__}.")
    config = default_simulator(dt) if simulator is None else simulator
    one_step = math.isclose(config.max_step_size, dt, rel_tol=1e-12)  # the integrator's step is the tick
    system = BatchedMosaic(trials, prior_tables, plant=spec, success=success, dt=dt, ticks=ticks,
                           record_dominant=symbols, record_states=states, loop_break=loop_break,
                           progress=None if progress is None else (lambda k, total: progress(k / total)),
                           scheme=config.integration_scheme if one_step else None)
    try:
        sim = Simulator(system)
        ApplySimulatorConfig(config, sim)
        sim.get_mutable_integrator().set_fixed_step_mode(True)
        context = sim.get_mutable_context()
        system.SetInitialState(context)
        sim.Initialize()
        sim.AdvanceTo(ticks * dt)
        out = system.results(context)
    finally:
        system.release()  # pydrake keeps the system itself: without this, each batch's arrays too
    stay = max(1, int(round(success.stay / dt)))
    results = []
    for j in range(len(trials)):
        code = int(out["failure"][j])
        first = int(out["first_tick"][j])
        settle = int(out["settle_tick"][j])
        error = None
        if code:
            error = f"SimulationFailedError: {FAILURES[code]} at t = {out['failure_tick'][j] * dt:.2f} s"
        results.append(BatchResult(
            success=first >= 0 and not code,
            stays=bool(out["run_at_end"][j] >= stay) and not code,
            time_to_goal=round(first * dt, 9) if first >= 0 and not code else None,
            settle_time=round(settle * dt, 9) if settle >= 0 and not code else None,
            peak_torque=float(out["peak_torque"][j]),
            final_state=tuple(float(v) for v in out["final_state"][j]),
            symbols=None if not symbols else symbols_from_dominant(out["dominant"][j], dt, min_symbol_duration),
            error=error,
            excursion=tuple(float(v) for v in out["excursion"][j]),
            states=None if not states else out["states"][j],
        ))
    return results


def trial_from_config(config, modules, seed: int, **prior) -> BatchTrial:
    """The batched engine's trial of a single run's config (a
    :class:`~mosaic_drake.experiments.config.SwingUpConfig`): its start, σ, ε, torque limit, noise,
    error scale and wrap, with ``modules`` and noise seed ``seed``; ``prior``: its prior's fields (``prior=`` a table's index
    or ``schedule=``), none for a learner alone."""
    return BatchTrial(modules=with_wrap(modules, config.wrap), x0=tuple(config.initial()), seed=seed,
                      sigma=config.sigma, epsilon=config.epsilon, torque_limit=config.torque_limit,
                      noise_std=config.noise_std if config.noise else 0.0, error_scale=config.error_scale,
                      noise_input=config.noise_input, **prior)
