"""The two engines run the same equations: with the noise off, the per-trial Drake diagram
(``SwingUpRunner``) and the batched engine (``run_batch``) give the same run, for every plant and
every prior (none, the time prior, the symbolic prior).

They differ only in the order of some floating-point operations, so the states agree to the last bits
at first and the run's outcome (symbols, success, staying up, time to goal, peak torque) is the same.
Over a whole run the gap stays within 1e-4 wherever the run is not sensitive. The acrobot without a
prior is: each switch of λ between near-tied modules amplifies a last-bit difference (1e-16 at tick
20, past 1e-6 by ticks 277-538), and from some starts the two engines' runs end differently. There
the test asserts the early agreement from several starts; over whole runs the engines agree in
statistics (``test_batched.py``, slow tier).
"""

import dataclasses
import functools
import math

import numpy as np
import pytest

from mosaic_drake import ObserveConfig, SwingUpConfig, SwingUpRunner, Teacher
from mosaic_drake.core.symbolic import SymbolicBelief, symbolic_schedule
from mosaic_drake.experiments.batch import run_batch
from mosaic_drake.experiments.imitate import learner_config
from mosaic_drake.experiments.observe import observe
from mosaic_drake.plants import plant_spec
from mosaic_drake.systems.batched import BatchTrial

PLANTS = ("acrobot", "pendulum", "cartpole")
PRIORS = ("none", "time", "symbolic")
EARLY = 20  # ticks over which the engines agree to float-order differences only


@functools.lru_cache(maxsize=None)
def _observation(name):
    """The learner's observation of a noisy teacher of ``name`` (computed once per plant)."""
    learner = _learner(name)
    return observe(_teacher(name), config=ObserveConfig(plant=name, R=learner.R, dt=learner.dt))


def _teacher(name):
    for seed in range(10):  # the first noisy candidate that swings up and stays, as a sweep picks it
        run = SwingUpRunner(SwingUpConfig(plant=name)).run(seed=seed)
        if run.success and run.stays:
            return Teacher.from_result(run)
    pytest.fail(f"no {name} teacher among seeds 0-9")


def _learner(name, start=None):
    overrides = {"plant": name, "noise": False, "duration": 12.0}  # every run here is up by 8 s
    if start is not None:
        overrides["initial_state"] = start
    elif name == "cartpole":  # its imitation start is the equilibrium: without noise nothing would move
        overrides["initial_state"] = (0.0, 0.3, 0.0, 0.0)
    return learner_config(**overrides)


def _both(name, learner, prior, observation=None):
    """The same noise-free trial on the per-trial diagram and on the batched engine."""
    spec = plant_spec(name)
    belief, table, schedule = None, [], None
    if prior != "none":
        table = [observation.log_lam]
        schedule = symbolic_schedule(observation.log_lam, learner.dt, learner.min_symbol_duration)
        belief = (observation.prior_trajectory() if prior == "time" else
                  SymbolicBelief(schedule[0], schedule[1], spec.num_modules, dt=learner.dt, sigma=learner.sigma))
    single = SwingUpRunner(learner, prior=belief).run()
    trial = BatchTrial(modules=tuple(spec.modules(learner.R)), x0=tuple(learner.initial()), seed=0,
                       sigma=learner.sigma, epsilon=learner.epsilon, torque_limit=learner.torque_limit,
                       noise_std=0.0, prior=0 if prior == "time" else None,
                       schedule=tuple(tuple(v.tolist()) for v in schedule) if prior == "symbolic" else None)
    batched, = run_batch([trial], table, plant=name, success=learner.success, dt=learner.dt,
                         duration=learner.duration, states=True, symbols=True,
                         min_symbol_duration=learner.min_symbol_duration)
    assert batched.error is None, batched.error
    assert batched.states.shape == single.x.shape
    return single, batched


def _outcome(run):
    return (run.symbols, run.success, run.stays, run.time_to_goal)


CASES = [(name, prior) for name in PLANTS for prior in PRIORS if (name, prior) != ("acrobot", "none")]


@pytest.mark.parametrize(("name", "prior"), CASES)
def test_without_noise_the_engines_give_the_same_run(name, prior):
    learner = _learner(name)
    single, batched = _both(name, learner, prior, None if prior == "none" else _observation(name))
    gap = np.abs(batched.states - single.x).max(axis=1)
    assert gap[:EARLY].max() < 1e-12, gap[:EARLY]
    assert _outcome(batched) == _outcome(single)
    assert batched.peak_torque == pytest.approx(single.peak_torque, rel=1e-6)
    assert gap.max() < 1e-4, f"the states part by {gap.max():.2e} at tick {gap.argmax()}"
    assert single.success  # a run that does something


def test_the_acrobot_alone_agrees_to_the_last_bits_early_from_every_start():
    # Whole runs of the acrobot alone part: a last-bit difference passes 1e-6 between ticks 277 and
    # 538 from θ1 = π/12 … π/6, and from π/8 one engine's run stays up while the other's does not. So
    # the engines' agreement over whole runs of it is statistical (test_batched.py's slow tier).
    for theta1 in (math.pi / 6, math.pi / 8, math.pi / 10, math.pi / 12):
        learner = _learner("acrobot", (theta1, 0.0, 0.0, 0.0))
        single, batched = _both("acrobot", dataclasses.replace(learner, duration=1.0), "none")
        gap = np.abs(batched.states - single.x).max(axis=1)
        assert gap[:EARLY].max() < 1e-12, (theta1, gap[:EARLY])


def _noisy_pair(name, seed, source, duration):
    """One noisy trial of seed ``seed`` on both engines, the per-trial one drawing its noise from
    ``source`` (the batched engine draws numpy.random.default_rng(seed))."""
    spec = plant_spec(name)
    start = (0.0, 0.3, 0.0, 0.0) if name == "cartpole" else None
    learner = dataclasses.replace(_learner(name, start), noise=True, noise_source=source, duration=duration)
    single = SwingUpRunner(learner).run(seed=seed)
    trial = BatchTrial(modules=tuple(spec.modules(learner.R)), x0=tuple(learner.initial()), seed=seed,
                       sigma=learner.sigma, epsilon=learner.epsilon, torque_limit=learner.torque_limit,
                       noise_std=learner.noise_std)
    batched, = run_batch([trial], plant=name, success=learner.success, dt=learner.dt, duration=learner.duration,
                         states=True, symbols=True, min_symbol_duration=learner.min_symbol_duration)
    return single, batched, np.abs(batched.states - single.x).max(axis=1)


@pytest.mark.parametrize("name", PLANTS)
def test_with_the_batched_engines_noise_the_engines_give_the_same_noisy_run(name):
    """The per-trial diagram with noise_source="numpy" draws the batched engine's noise for the same seed:
    the noisy runs then agree as the noise-free ones do (whole runs of the pendulum and the cart-pole, the
    chaotic acrobot's first ticks); with Drake's RandomSource they part at once."""
    for seed in (0, 1):
        if name == "acrobot":
            single, batched, gap = _noisy_pair(name, seed, "numpy", 1.0)
            assert gap[:EARLY].max() < 1e-12, gap[:EARLY]
        else:
            single, batched, gap = _noisy_pair(name, seed, "numpy", 12.0)
            assert gap.max() < 1e-4, f"the states part by {gap.max():.2e} at tick {gap.argmax()}"
            assert _outcome(batched) == _outcome(single)
        _, _, other = _noisy_pair(name, seed, "drake", 1.0)
        assert other[:EARLY].max() > 1e-6  # another noise stream: another run from the first ticks
