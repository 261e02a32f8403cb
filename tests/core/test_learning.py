"""Learning the modules, on any plant."""

import json
import subprocess
import sys
import tempfile

import numpy as np
import pytest
from pydrake.examples import PendulumPlant

from mosaic_drake.plants.acrobot import ACROBOT_EQUILIBRIA, acrobot_context, acrobot_modules, acrobot_reward_model
from mosaic_drake.core.errors import InvalidParameterError
from mosaic_drake.experiments.learn import LearnConfig, run_learning
from mosaic_drake.core.learning import (
    LinearModel,
    ResponsibilityWeightedRLS,
    model_errors,
    perturb_modules,
    resynthesize,
)
from mosaic_drake.core.modules import build_modules
from mosaic_drake.plants.pendulum import pendulum_modules
from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner


@pytest.fixture(scope="module")
def balance_run():
    """The analytic modules balancing the acrobot, excited by 1 N·m torque noise, for 120 s."""
    config = SwingUpConfig(duration=120.0, noise_std=1.0, initial_state=[np.pi - 0.05, 0.03, 0.0, 0.0])
    return SwingUpRunner(config).run()


def test_learning_from_closed_loop_data_converges_for_the_module_in_charge(balance_run):
    truth = acrobot_modules(0.002)
    start = perturb_modules(truth, 0.3, seed=0)
    estimator = ResponsibilityWeightedRLS(start, forgetting=0.999)
    estimator.fit_run(balance_run.x, balance_run.u_applied, balance_run.lam, 0.01)
    errors = model_errors(estimator.models(), truth)
    print("start", model_errors(start, truth), "learned", errors, "samples", estimator.samples)
    assert errors[3] <= 0.05, errors
    assert errors[3] < model_errors(start, truth)[3]
    B_error = np.linalg.norm(estimator.models()[3].B - truth[3].B) / np.linalg.norm(truth[3].B)
    assert B_error <= 0.05, B_error


def test_a_module_that_never_held_responsibility_does_not_move(balance_run):
    start = perturb_modules(acrobot_modules(0.002), 0.3, seed=1)
    estimator = ResponsibilityWeightedRLS(start)
    before = estimator.theta.copy()
    lam = balance_run.lam.copy()
    lam[:, 0] = 0.0  # module 1 never holds responsibility here
    estimator.fit_run(balance_run.x, balance_run.u_applied, lam, 0.01)
    assert estimator.samples[0] == 0.0
    np.testing.assert_array_equal(estimator.theta[0], before[0])
    assert not np.array_equal(estimator.theta[3], before[3])


def test_online_learning_is_the_offline_estimator():
    modules = perturb_modules(pendulum_modules(), 0.3, seed=0)
    make = lambda: ResponsibilityWeightedRLS(modules, receptive_field=[0.5, 3.0])  # noqa: E731
    runner = SwingUpRunner(SwingUpConfig(plant="pendulum", R=0.01, duration=3.0), modules, learner=make())
    run = runner.run(seed=4)
    online = runner.learned_estimator()
    offline = make().fit_run(run.x, run.u_applied, run.lam, 0.01)
    np.testing.assert_allclose(online.theta, offline.theta, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(online.samples, offline.samples)


def test_resynthesis_from_exact_models_gives_back_the_analytic_gains():
    truth = acrobot_modules(0.002)
    again = resynthesize(truth, [LinearModel(A=m.A, B=m.B, c=m.c) for m in truth])
    for a, b in zip(truth, again):
        np.testing.assert_allclose(a.K, b.K, rtol=1e-9)
        assert a.flipped_joints == b.flipped_joints


def test_perturbation_is_seeded_and_keeps_the_structure():
    truth = acrobot_modules(0.002)
    a, b = perturb_modules(truth, 0.3, seed=3), perturb_modules(truth, 0.3, seed=3)
    for m, p, q in zip(truth, a, b):
        np.testing.assert_array_equal(p.A, q.A)
        np.testing.assert_array_equal(p.A[:2], m.A[:2])  # kinematics exact
        assert np.all((p.A == 0) == (m.A == 0))
        assert np.all(np.abs(p.A - m.A) <= 0.3 * np.abs(m.A) + 1e-15)


def test_a_short_learning_run_lowers_the_model_errors_and_swings_up():
    result = run_learning(LearnConfig(plant="pendulum", episodes=3, duration=10.0, seed=0))
    start = np.mean(result.initial_model_error)
    final = result.episodes[-1]
    print("pendulum learning:", result.initial_model_error, [(e.model_error, e.success) for e in result.episodes])
    assert np.all(np.array(final.model_error) <= np.array(result.initial_model_error) + 1e-12)
    assert np.mean(final.model_error) < 0.6 * start
    assert final.success and final.stays


SEEDS = range(8)  # perturbation seeds: each starts from other 30 %-wrong models
#: The pinned control runs half the seeds: pinned, no episode stayed in 80 (README), so 40 show it
#: as well, for half the cost.
PINNED_SEEDS = range(4)


def _learn(job):
    seed, pinned = job
    # A starting covariance of ~0 pins the models: the same episodes without learning.
    return run_learning(LearnConfig(seed=seed, **({"initial_covariance": 1e-12} if pinned else {})))


def _episodes_that_stay(runs) -> int:
    return sum(e.success and e.stays for run in runs for e in run.episodes)


def _learning_makes_it_stay(runs) -> bool:
    """The claim, over the runs' 10 episodes each: at least 15 in 80 (3 in 16) swing up and stay.

    One trajectory is chaotic (a last-bit difference in a BLAS kernel turns episode 9 of seed 0 into
    another run), so the claim is a rate over seeds. Measured on machines of this kind: 27 to 32 of
    80 with learning (README), 0 of 80 pinned; 15 in 80 leaves room on both sides.
    """
    episodes = sum(len(run.episodes) for run in runs)
    return 16 * _episodes_that_stay(runs) >= 3 * episodes


@pytest.mark.slow
def test_from_30_percent_wrong_models_learning_makes_the_acrobot_swing_up_and_stay_over_seeds():
    """The default learning experiment (10 episodes of 30 s) from eight perturbations, against the same
    episodes with the models pinned: the staying is the learning's doing."""
    from mosaic_drake.experiments.pool import worker_pool

    jobs = [(s, False) for s in SEEDS] + [(s, True) for s in PINNED_SEEDS]
    with worker_pool(2) as pool:
        runs = dict(zip(jobs, pool.map(_learn, jobs)))
    learned = [runs[(s, False)] for s in SEEDS]
    pinned = [runs[(s, True)] for s in PINNED_SEEDS]
    print("stays per seed, learning:", [_episodes_that_stay([r]) for r in learned],
          "pinned:", [_episodes_that_stay([r]) for r in pinned])
    assert _learning_makes_it_stay(learned), _episodes_that_stay(learned)
    assert not _learning_makes_it_stay(pinned), _episodes_that_stay(pinned)
    for run in learned:
        start = np.array(run.initial_model_error)
        final = np.array(run.episodes[-1].model_error)
        assert np.all(final <= 1.05 * start), (start, final)  # no module ends much worse
    for run, still in zip(learned, pinned):  # the same seed: the same perturbed start
        start = np.array(run.initial_model_error)
        assert np.allclose([e.model_error for e in still.episodes], start, rtol=1e-6)  # pinned: unmoved
    # The balancing module, the one that decides "stays", learns: on average over the seeds its error
    # ends well below its start (pinned, it ends exactly there; a seed whose learner never holds the top
    # inside the module's field leaves it where it was). Measured: 0.67 here.
    ratios = [r.episodes[-1].model_error[3] / r.initial_model_error[3] for r in learned]
    assert np.mean(ratios) < 0.85, ratios


def test_a_sample_outside_the_receptive_field_teaches_nothing():
    truth = acrobot_modules(0.002)
    make = lambda: ResponsibilityWeightedRLS(truth[3:], receptive_field=[0.5, 0.5, 2.0, 2.0],  # noqa: E731
                                             torque_field=[10.0])
    x4 = truth[3].x
    lam = [1.0]
    for x, u in [(x4 + [0.51, 0.0, 0.0, 0.0], [0.0]),   # r = 1.02 in the angle
                 (x4 + [0.3, 0.0, 1.2, 1.2], [0.0]),    # r² = 0.36 + 0.36 + 0.36 > 1
                 (x4, [10.5])]:                          # the torque alone out of the field
        estimator = make()
        before = estimator.theta.copy()
        estimator.update(x, np.array(u), np.ones(4), lam)
        np.testing.assert_array_equal(estimator.theta, before)
        assert estimator.samples[0] == 0.0
    inside = make()
    inside.update(x4 + [0.2, 0.0, 0.0, 0.0], np.array([3.0]), np.ones(4), lam)
    assert inside.samples[0] == pytest.approx(0.75, rel=1e-12)  # weighted by 1 − r², r² = 0.16 + 0.09
    torque_only = ResponsibilityWeightedRLS(truth[3:], torque_field=[10.0])  # no field in the state
    torque_only.update(x4 + [2.0, 0.0, 0.0, 0.0], np.array([5.0]), np.ones(4), lam)
    assert torque_only.samples[0] == pytest.approx(0.75, rel=1e-12)  # r² = 0.25 from the torque alone


def test_the_online_learner_stops_the_run_on_a_non_finite_sample():
    from mosaic_drake.core.errors import SimulationFailedError
    from mosaic_drake.systems.learner import ModuleLearner

    learner = ModuleLearner(ResponsibilityWeightedRLS(pendulum_modules()), dt=0.01)
    context = learner.CreateDefaultContext()
    context.SetTime(0.01)
    learner.GetInputPort("state").FixValue(context, [np.nan, 0.0])
    learner.GetInputPort("previous_state").FixValue(context, [0.0, 0.0])
    learner.GetInputPort("applied_torque").FixValue(context, [0.0])
    learner.GetInputPort("responsibility").FixValue(context, [0.5, 0.5])
    with pytest.raises(SimulationFailedError, match="not finite"):
        learner.EvalUniquePeriodicDiscreteUpdate(context)


def test_a_diverged_episode_keeps_what_it_learned(monkeypatch):
    """The run stops (here: its result is refused) after the learner has taken in a whole episode."""
    from mosaic_drake.core.errors import SimulationFailedError

    def fail(self, context, x0, seed, stopped=None):
        raise SimulationFailedError(f"The swing-up (seed {seed}) produced a non-finite state.")

    monkeypatch.setattr(SwingUpRunner, "_result", fail)
    result = run_learning(LearnConfig(plant="pendulum", episodes=2, duration=5.0))
    for e in result.episodes:
        assert e.error.startswith("SimulationFailedError") and not e.success and e.time_to_goal is None
    assert result.episodes[1].samples[1] > result.episodes[0].samples[1] > 0.0
    assert result.episodes[1].model_error[1] < result.initial_model_error[1]


def test_an_unusable_learned_model_keeps_the_last_models_and_the_run_outcome(monkeypatch):
    import mosaic_drake.experiments.learn as experiment
    from mosaic_drake.core.modules import ControllerSynthesisError

    def refuse(modules, learned):
        raise ControllerSynthesisError("LQR found no gain for module 1 (learned).")

    monkeypatch.setattr(experiment, "resynthesize", refuse)
    result = run_learning(LearnConfig(plant="pendulum", episodes=2, duration=5.0))
    for e in result.episodes:
        assert e.model_error == result.initial_model_error and e.samples == [0.0, 0.0]
        assert e.error.startswith("ControllerSynthesisError")
        assert e.symbols is not None  # the run's own outcome is reported
    assert result.episodes[0].success and result.episodes[0].time_to_goal is not None


@pytest.mark.parametrize(
    "call, name, says",  # says: what the message says after the parameter's name
    [(lambda m: ResponsibilityWeightedRLS(m).update(m[0].x, [0.0], np.zeros(4), [np.nan, 0, 0, 0]), "lam",
      "must be finite"),
     (lambda m: ResponsibilityWeightedRLS(m).update(m[0].x, [0.0], np.zeros(4), [10.0, 0, 0, 0]), "lam",
      r"\(the responsibilities\) must lie in \[0, 1\]"),
     (lambda m: ResponsibilityWeightedRLS(m).update(m[0].x, [0.0], np.zeros(4), [1.0, 0, 0]), "lam",
      r"must have shape \(4\)"),
     (lambda m: ResponsibilityWeightedRLS(m).update(m[0].x, [0.0, 1.0], np.zeros(4), [1, 0, 0, 0]), "u",
      r"must have shape \(1\)"),
     (lambda m: ResponsibilityWeightedRLS(m).fit(np.zeros((3, 4)), np.zeros(2), np.zeros((3, 4)),
                                                 np.full((3, 4), 0.25)), "u", r"must have shape \(3, 1\)"),
     (lambda m: ResponsibilityWeightedRLS(m).fit_run(np.zeros((3, 4)), ["a", "b", "c"], np.full((3, 4), 0.25),
                                                     0.01), "u_applied", "must be numeric"),
     (lambda m: ResponsibilityWeightedRLS(m).unpack(np.zeros(5)), "vector", r"must have shape \(244\)"),
     (lambda m: ResponsibilityWeightedRLS(None), "modules", "must be a list of Module records"),
     (lambda m: ResponsibilityWeightedRLS([1, 2]), "modules", "must be a non-empty list of Module records"),
     (lambda m: ResponsibilityWeightedRLS(m, min_weight=1.5), "min_weight", "must be < 1"),
     (lambda m: ResponsibilityWeightedRLS(m, learn_kinematics="no"), "learn_kinematics", "must be True or False"),
     (lambda m: ResponsibilityWeightedRLS(m, forgetting=True), "forgetting", r"must lie in \(0, 1\]"),
     (lambda m: perturb_modules(m, 0.3, seed=-1), "seed", "must be an integer >= 0"),
     (lambda m: perturb_modules(m, 0.3, seed=None), "seed", "must be an integer >= 0"),
     (lambda m: perturb_modules(m, 1.5, seed=0), "perturb", "must be < 1"),
     (lambda m: run_learning("acrobot"), "config", "must be a LearnConfig"),
     (lambda m: run_learning(LearnConfig(episodes=1, duration=0.1), progress=1), "progress", "must be callable")],
)
def test_learning_misuse_is_refused_by_name(call, name, says):
    with pytest.raises(InvalidParameterError, match=f"^{name} {says}") as info:
        call(acrobot_modules(0.002))
    assert info.value.parameter == name


def test_the_learning_config_normalizes_for_json():
    config = LearnConfig(episodes=2.0, seed=np.int64(1), torque_field=np.array([5.0]))
    assert type(config.episodes) is int and type(config.seed) is int and config.torque_field == [5.0]
    result = run_learning(LearnConfig(plant="pendulum", episodes=1, duration=1.0))
    assert json.loads(json.dumps(result.summary()))["config"]["R"] == 0.01  # the R it ran with


@pytest.mark.parametrize("forgetting", [0.0, -0.5, 1.5, float("nan")])
def test_forgetting_outside_0_1_is_refused(forgetting):
    with pytest.raises(InvalidParameterError, match=r"forgetting must lie in \(0, 1\]") as info:
        ResponsibilityWeightedRLS(acrobot_modules(0.002), forgetting=forgetting)
    assert info.value.parameter == "forgetting"


@pytest.mark.parametrize(
    "kwargs, name, says",
    [(dict(episodes=0), "episodes", "must be an integer >= 1"), (dict(perturb=-0.1), "perturb", "must be finite"),
     (dict(plant="unicycle"), "plant", "must be one of acrobot"),
     (dict(receptive_field=[1.0]), "receptive_field", r"must have shape \(4\)"),
     (dict(forgetting=2.0), "forgetting", r"must lie in \(0, 1\]"),
     (dict(torque_field=[0.0]), "torque_field", "widths must be > 0"),
     (dict(torque_field=[1.0, 2.0]), "torque_field", r"must have shape \(1\)"),
     (dict(torque_limit=-1.0), "torque_limit", "must be finite and > 0"),
     (dict(perturb=1.0), "perturb", "must be < 1")],
)
def test_bad_learning_config_is_refused(kwargs, name, says):
    with pytest.raises(InvalidParameterError, match=f"^{name} {says}") as info:
        LearnConfig(**kwargs)
    assert info.value.parameter == name


def test_operating_points_need_not_be_equilibria():
    plant, context = acrobot_context()
    x = np.array([0.4, -0.3, 0.5, 1.0])
    (m,) = build_modules(plant, [x], [acrobot_reward_model(ACROBOT_EQUILIBRIA[3])], 0.002,
                         plant_context=context, angle_indices=(0, 1))
    context.SetContinuousState(x)
    plant.get_input_port().FixValue(context, [0.0])
    f0 = plant.EvalTimeDerivatives(context).CopyToVector()
    np.testing.assert_allclose(m.c, f0, rtol=1e-12)  # the affine term is kept


def test_the_pendulum_swings_up_and_balances_with_two_modules():
    runner = SwingUpRunner(SwingUpConfig(plant="pendulum", R=0.01))
    assert len(runner.modules) == 2 and [m.flipped_joints for m in runner.modules] == [(1,), ()]
    for seed in range(3):
        run = runner.run(seed=seed)
        assert run.success and run.stays, (seed, run.symbols)
        assert run.symbols.startswith("1") and run.symbols.endswith("2"), run.symbols


def test_pendulum_cli_json_has_the_swingup_keys():
    with tempfile.TemporaryDirectory() as cwd:
        proc = subprocess.run([sys.executable, "-m", "mosaic_drake", "swingup", "--plant", "pendulum",
                               "--json", "--duration", "5"], capture_output=True, text=True, cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out) == {"success", "stays", "time_to_goal", "settle_time", "symbols", "peak_torque", "final_state",
                        "config"}
    assert out["config"]["plant"] == "pendulum" and len(out["final_state"]) == 2


def test_learn_cli_json():
    with tempfile.TemporaryDirectory() as cwd:
        proc = subprocess.run([sys.executable, "-m", "mosaic_drake", "learn", "--plant", "pendulum",
                               "--episodes", "2", "--duration", "4", "--json"],
                              capture_output=True, text=True, cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    episodes = json.loads(proc.stdout)["episodes"]
    assert len(episodes) == 2
    for e in episodes:
        assert len(e["model_error"]) == 2 and isinstance(e["success"], bool)
        assert e["time_to_goal"] is None or e["time_to_goal"] >= 0


def test_build_modules_refuses_a_plant_without_input(tmp_path):
    from pydrake.systems.primitives import LinearSystem

    no_input = LinearSystem(A=[[0.0]], B=np.zeros((1, 0)), C=[[1.0]], D=np.zeros((1, 0)))
    assert no_input.num_continuous_states() == 1 and no_input.num_input_ports() == 0
    with pytest.raises(InvalidParameterError, match=r"must have a vector input port \(index 0\)") as info:
        build_modules(no_input, [[0.0]], [[[1.0]]], 1.0)
    assert info.value.parameter == "plant"
    with pytest.raises(InvalidParameterError, match=r"operating_points must have shape \(n, 2\)") as info:
        build_modules(PendulumPlant(), [[0.0, 0.0, 0.0]], [np.eye(2)], 1.0)
    assert info.value.parameter == "operating_points"
