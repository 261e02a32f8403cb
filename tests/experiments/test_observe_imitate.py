"""Observation (Eqs. 5–8) and imitation (Eq. 4 with λ̂ = λ_obs) against the paper's claims."""

import math

import numpy as np

import pytest

from mosaic_drake.plants.acrobot import acrobot_modules
from mosaic_drake.experiments.imitate import imitate, learner_config
from mosaic_drake.core.responsibility import brief_average_decay
from mosaic_drake.experiments.observe import ObserveConfig, observe, observe_batched
from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner
from mosaic_drake.storage.teacher import Teacher

from ..paper_equations import wrap_state as _wrap_state


@pytest.fixture(scope="module")
def default_teacher():
    """The sweep's default teacher: the R = 0.001 controller from θ1 = π/6, seed 0."""
    run = SwingUpRunner(SwingUpConfig(R=0.001)).run(seed=0)
    assert run.success and run.stays
    return Teacher.from_result(run), run


def test_observing_the_teacher_recovers_its_symbols(default_teacher):
    teacher, run = default_teacher
    observation = observe(teacher, config=ObserveConfig(R=0.001))
    assert observation.symbols == run.symbols
    assert observation.agreement >= 0.95, observation.agreement
    np.testing.assert_allclose(observation.lam.sum(axis=1), 1.0, rtol=1e-12)
    assert len(observation.dominant) == len(teacher.t)


@pytest.mark.parametrize("observer", [observe, observe_batched])
def test_observation_is_eqs_5_to_8_on_the_replayed_states(default_teacher, observer):
    teacher, _ = default_teacher
    modules = acrobot_modules(0.002)
    config = ObserveConfig(R=0.002, sigma=2.0, epsilon=0.02)
    observation = observer(teacher, config=config)
    x, dt = teacher.x, config.dt
    a = brief_average_decay(dt, config.epsilon)
    E = np.zeros(4)
    for k in range(400):
        x_prev = x[k - 1] if k else 2 * x[0] - x[1]  # extrapolated before the first sample
        measured = (x[k] - x_prev) / dt
        midpoint = 0.5 * (x[k] + x_prev)
        own_torque = [-(m.K[0] @ _wrap_state(x_prev - m.x)) for m in modules]  # Eq. 5
        e = np.array([  # Eq. 6 against the observed derivative, squared
            np.sum((m.A @ _wrap_state(midpoint - m.x) + m.B[:, 0] * u - measured) ** 2)
            for m, u in zip(modules, own_torque)
        ])
        E = a * E + (1 - a) * e  # Eq. 7, exactly discretized
        w = np.exp(-(E - E.min()) / (2 * config.sigma**2))  # Eq. 8
        np.testing.assert_allclose(observation.lam[k], w / w.sum(), rtol=1e-7, atol=1e-12, err_msg=f"tick {k}")


def test_a_bare_trajectory_can_be_observed():
    run = SwingUpRunner(SwingUpConfig(R=0.001, duration=4.0)).run()
    teacher = Teacher(t=run.t, x=run.x)
    observation = observe(teacher, config=ObserveConfig(R=0.001))
    assert observation.agreement is None
    assert observation.symbols.startswith("1")


def test_the_prior_holds_its_last_value_after_the_record(default_teacher):
    teacher, _ = default_teacher
    observation = observe(teacher)
    prior = observation.prior_trajectory()
    end = observation.t[-1] - observation.t[0]
    np.testing.assert_array_equal(prior.value(end + 7.0)[:, 0], observation.log_lam[-1])
    np.testing.assert_array_equal(prior.value(0.0)[:, 0], observation.log_lam[0])


def test_imitation_swings_the_learner_up_from_pi_over_12(default_teacher):
    teacher, _ = default_teacher
    seeds = range(4)
    plain_runner = SwingUpRunner(learner_config(seed=0))
    plain = {s: plain_runner.run(seed=s) for s in seeds}
    imitated = {s: imitate(teacher, config=learner_config(seed=s)).swingup for s in seeds}
    report = {s: ((plain[s].success, plain[s].time_to_goal), (imitated[s].success, imitated[s].time_to_goal))
              for s in seeds}
    print("seed: ((plain success, time), (imitation success, time))", report)
    assert all(imitated[s].success and imitated[s].stays for s in seeds), report
    assert sum(r.success for r in imitated.values()) >= sum(r.success for r in plain.values())


def test_imitation_feeds_lambda_obs_into_eq_4(default_teacher):
    teacher, teacher_run = default_teacher
    result = imitate(teacher, config=learner_config(duration=3.0))
    run, log_prior = result.swingup, result.observation.log_lam
    for k in range(0, 300, 7):
        logits = log_prior[k] - run.errors[k] / 2.0  # Eq. 4 in logs, σ = 1
        w = np.exp(logits - logits.max())
        np.testing.assert_allclose(run.lam[k], w / w.sum(), rtol=1e-9, atol=1e-12, err_msg=f"tick {k}")
    assert result.teacher_symbols == teacher_run.symbols  # what the teacher's own run reported
    assert result.observation.symbols.startswith("1") and result.observation.symbols.endswith("4")
    assert math.isclose(run.config.initial_state[0], math.pi / 12)


def test_the_log_prior_has_no_zero_from_underflow_where_lambda_obs_has(default_teacher):
    teacher, _ = default_teacher
    observation = observe(teacher, config=ObserveConfig(R=0.0001))
    assert np.mean(observation.lam == 0.0) > 0.5  # Eq. 8 underflows in double precision ...
    assert np.all(np.isfinite(observation.log_lam))  # ... its logarithm, computed as such, does not
    np.testing.assert_allclose(np.exp(observation.log_lam), observation.lam, rtol=1e-9, atol=1e-300)


@pytest.mark.slow  # a statistical claim over trials
def test_fig8_at_R_0_0001_imitation_succeeds_at_least_as_often_as_alone(default_teacher):
    # The paper: imitation raises the success rate at every R (Fig. 8). With the prior carried as
    # log λ_obs, the stiff R = 0.0001 learners no longer replay a hard-masked module timetable.
    teacher, _ = default_teacher
    seeds = range(4)
    alone_runner = SwingUpRunner(learner_config(R=0.0001))
    alone = [alone_runner.run(seed=s).success for s in seeds]
    imitating = [imitate(teacher, config=learner_config(R=0.0001, seed=s)).swingup.success for s in seeds]
    print("R = 0.0001, alone:", alone, "imitating:", imitating)
    assert sum(imitating) >= sum(alone) and sum(imitating) >= 3


@pytest.mark.parametrize("plant, R, epsilon", [("acrobot", 0.0001, 0.02), ("acrobot", 0.01, 0.0),
                                               ("pendulum", None, 0.02), ("cartpole", None, 0.02)])
def test_the_batched_observation_is_the_observer_diagrams_to_rounding(plant, R, epsilon):
    """observe_batched (core.tick's array functions, every tick at once) against the observer diagram's
    simulation (Drake's affine systems and the mixer): the same λ_obs, errors and log λ_obs to rounding,
    the same dominant modules and symbols."""
    from mosaic_drake import plant_spec

    spec = plant_spec(plant)
    run = SwingUpRunner(SwingUpConfig(plant=plant, R=spec.default_R, duration=8.0)).run(seed=1)
    config = ObserveConfig(plant=plant, R=R or spec.default_R, epsilon=epsilon)
    diagram, batched = observe(Teacher.from_result(run), config=config), observe_batched(Teacher.from_result(run),
                                                                                         config=config)
    np.testing.assert_allclose(batched.lam, diagram.lam, rtol=0, atol=1e-12)
    np.testing.assert_allclose(batched.errors, diagram.errors, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(batched.log_lam, diagram.log_lam, rtol=1e-12, atol=1e-12)
    assert (batched.symbols, batched.dominant.tolist(), batched.t.tolist()) == (
        diagram.symbols, diagram.dominant.tolist(), diagram.t.tolist())
    assert batched.agreement == diagram.agreement


def test_the_batched_observation_refuses_a_non_finite_error_naming_the_tick(default_teacher):
    import dataclasses

    from mosaic_drake.core.errors import SimulationFailedError

    teacher, _ = default_teacher
    modules = acrobot_modules(0.002)
    K = np.zeros_like(modules[0].K)
    K[0, 0] = 1.7e308  # module 1's own torque overflows once θ1 leaves 0
    huge = [dataclasses.replace(m, K=K) if m.index == 1 else m for m in modules]
    with pytest.raises(SimulationFailedError, match=r"t = 0\.\d\d s: the prediction errors are not finite"):
        observe_batched(teacher, config=ObserveConfig(R=0.002), modules=huge)


def test_imitating_a_failed_run_is_refused():
    from mosaic_drake.storage.teacher import TeacherFileError

    failed = SwingUpRunner(SwingUpConfig(duration=1.0, noise=False)).run()
    assert not failed.success
    with pytest.raises(TeacherFileError, match="never reaches the swing-up region; a teacher must be a successful run"):
        imitate(Teacher.from_result(failed))
