"""The paper's qualitative result (Sec. 3.2, Fig. 5): MOSAIC swings the acrobot up and balances it."""

import numpy as np
import pytest

from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner
from mosaic_drake.core.symbols import symbol_sequence

from ..paper_equations import wrap


@pytest.fixture(scope="module")
def default_runs():
    runner = SwingUpRunner(SwingUpConfig())
    return {seed: runner.run(seed=seed) for seed in range(5)}


@pytest.mark.slow  # a statistical claim over seeds
def test_default_swingup_succeeds_and_stays_for_most_seeds(default_runs):
    report = {s: (r.success, r.stays, r.time_to_goal, r.symbols) for s, r in default_runs.items()}
    print("seed: (success, stays, time_to_goal, symbols)", report)
    good = [s for s, r in default_runs.items() if r.success and r.stays]
    assert len(good) >= 4, f"only seeds {good} of 0-4 swung up and stayed: {report}"


def test_successful_symbol_sequences_go_from_hanging_to_upright(default_runs):
    for seed, r in default_runs.items():
        if r.success:
            assert r.symbols.startswith("1-") and r.symbols.endswith("-4"), (seed, r.symbols)


def test_time_to_goal_is_the_first_tick_in_the_region(default_runs):
    for r in default_runs.values():
        if not r.success:
            continue
        dx = np.array(r.x)
        inside = (
            (np.abs(wrap(dx[:, 0] - np.pi)) < 0.3)
            & (np.abs(wrap(dx[:, 1])) < 0.3)
            & (np.abs(dx[:, 2]) < 1.5)
            & (np.abs(dx[:, 3]) < 1.5)
        )
        assert r.time_to_goal == pytest.approx(r.t[np.argmax(inside)])
        assert np.abs(wrap(r.final_state[0] - np.pi)) < 0.3


def test_result_symbols_are_the_symbol_sequence_of_its_lambda(default_runs):
    r = default_runs[0]
    assert r.symbols == symbol_sequence(r.lam, r.config.dt, 0.1)
    assert r.peak_torque == pytest.approx(np.max(np.abs(r.u)))


def test_same_seed_same_run_and_another_seed_another_run():
    runner = SwingUpRunner(SwingUpConfig(duration=5.0))
    a, b, c = runner.run(seed=7), runner.run(seed=7), runner.run(seed=8)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.lam, b.lam)
    assert not np.array_equal(a.x, c.x)
    fresh = SwingUpRunner(SwingUpConfig(duration=5.0, seed=7)).run()
    np.testing.assert_array_equal(a.x, fresh.x)


def test_without_noise_the_run_is_deterministic_and_ignores_the_seed():
    runner = SwingUpRunner(SwingUpConfig(duration=3.0, noise=False))
    np.testing.assert_array_equal(runner.run(seed=1).x, runner.run(seed=2).x)


def test_applied_torque_is_the_command_plus_noise_of_variance_dt(default_runs):
    noise = default_runs[0].u_applied - default_runs[0].u
    assert abs(np.mean(noise)) < 0.01
    assert 0.095 < np.std(noise) < 0.105  # N(0, dt): σ = 0.1 N·m; 3000 draws put σ̂ within ±5 %


@pytest.mark.parametrize("duration", [0.7, 2.3])
def test_every_tick_of_an_odd_duration_is_there(duration):
    runner = SwingUpRunner(SwingUpConfig(duration=duration))
    result = runner.run()
    assert len(result.t) == round(duration / 0.01)
    plant = runner.plant.GetMyContextFromRoot(runner.simulator.get_context())
    assert runner.simulator.get_context().get_time() == pytest.approx(duration)
    np.testing.assert_array_equal(result.final_state, plant.get_continuous_state_vector().CopyToVector())
