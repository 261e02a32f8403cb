"""The study's readings of what the paper leaves open change what they say they change (tiny cases)."""

import math

import numpy as np
import pytest

from mosaic_drake.core.errors import InvalidParameterError
from mosaic_drake.experiments.claims import REGISTRY, Cell, Claim
from mosaic_drake.core.modules import WRAPS, with_wrap
from mosaic_drake.experiments import study
from mosaic_drake.experiments.batch import run_batch, trial_from_config
from mosaic_drake.experiments.config import ObserveConfig, SwingUpConfig
from mosaic_drake.experiments.observe import observe, observe_batched
from mosaic_drake.experiments.study import Reading, StudySettings, swingup_config, _trial, run_reading
from mosaic_drake.experiments.swingup import simulate_swingup
from mosaic_drake.plants import plant_spec
from mosaic_drake.storage.teacher import Teacher
from mosaic_drake.systems.module import MakeMosaicModule
from mosaic_drake.systems.noise import velocity_normals

ACROBOT = plant_spec("acrobot")
SETTINGS = StudySettings(trials=3, duration=2.0)
FREE, FIXED = Cell(R=0.002), Cell(R=0.002, start=(0.1, 0.0, 0.0, 0.0))


def _spread(evidence, cell):
    """How many different final states the cell's trials (seeds 0, 1, 2) ended in."""
    return len({r.final_state for r in evidence.results(cell)})


PROBE = Claim("probe", "records what the cells ran", (FREE, FIXED),
              lambda evidence: {"holds": True, "spread": _spread(evidence, FREE)})


def test_learner_start_moves_the_cells_that_name_no_start_and_only_them():
    literal = run_reading(Reading(), SETTINGS, claims=[PROBE])
    moved = run_reading(Reading(learner_start=math.pi / 6), SETTINGS, claims=[PROBE])
    assert set(literal["cells"]) == {f"R=0.002 from {math.pi / 12:.4g}", "R=0.002 from 0.1"}
    assert set(moved["cells"]) == {f"R=0.002 from {math.pi / 6:.4g}", "R=0.002 from 0.1"}
    assert moved["cells"]["R=0.002 from 0.1"] == literal["cells"]["R=0.002 from 0.1"]


def test_teacher_start_moves_the_teachers_start():
    assert swingup_config(Reading(), SETTINGS, 0.001).initial()[0] == pytest.approx(math.pi / 6)
    moved = swingup_config(Reading(teacher_start=math.pi / 12), SETTINGS, 0.001).initial()
    assert list(moved) == [math.pi / 12, 0.0, 0.0, 0.0]


@pytest.mark.parametrize("noise, std", [("sqrt_dt", 0.1), ("dt", 0.01), ("unit", 1.0), ("white", 10.0), ("none", 0.0)])
def test_noise_sets_the_torque_noise_of_learners_and_teachers(noise, std):
    reading = Reading(noise=noise)
    assert _trial((), (0.0,) * 4, 0, reading).noise_std == pytest.approx(std, rel=1e-15)
    teacher = swingup_config(reading, SETTINGS, 0.001)
    assert (teacher.noise_std if teacher.noise else 0.0) == pytest.approx(std, rel=1e-15)


def test_without_noise_every_seed_runs_the_same_trial_and_with_it_they_differ():
    quiet = run_reading(Reading(noise="none"), SETTINGS, claims=[PROBE])
    noisy = run_reading(Reading(), SETTINGS, claims=[PROBE])
    assert quiet["claims"][0]["spread"] == 1 and noisy["claims"][0]["spread"] == 3


@pytest.mark.parametrize("fields, parameter", [
    (dict(learner_start=float("nan")), "learner_start"),
    (dict(teacher_start="pi"), "teacher_start"),
    (dict(noise="pink"), "noise"),
    (dict(error_scale="increments"), "error_scale"),
    (dict(wrap="theta1"), "wrap"),
])
def test_a_bad_reading_is_refused_by_name(fields, parameter):
    with pytest.raises(InvalidParameterError) as info:
        Reading(**fields)
    assert info.value.parameter == parameter


def test_the_probe_is_not_registered():
    assert "probe" not in REGISTRY


# --- The error scale: what the prediction errors measure --------------------------------------------


@pytest.fixture(scope="module")
def teacher():
    run = simulate_swingup(config=SwingUpConfig(R=0.001, duration=3.0, noise=False))
    return Teacher(t=run.t, x=run.x)


def _errors(teacher, error_scale):
    return observe_batched(teacher, config=ObserveConfig(R=0.002, epsilon=0.0, error_scale=error_scale)).errors


def test_delta_x_errors_are_the_derivative_errors_times_dt_squared(teacher):
    np.testing.assert_allclose(_errors(teacher, "delta_x"), _errors(teacher, "derivative") * 0.01**2, rtol=1e-12)


def test_normalized_errors_sum_to_n_per_state_component_over_the_modules(teacher):
    # Each component j some module errs in gives Σ_i r_ij²/m_j = n (m_j the modules' mean): 4 modules,
    # 4 components, whatever the components' units; the derivative errors are far from that.
    derivative, normalized = _errors(teacher, "derivative"), _errors(teacher, "normalized")
    np.testing.assert_allclose(normalized.sum(axis=1), 16.0, rtol=1e-12)
    assert np.median(derivative.sum(axis=1)) > 100.0


def test_delta_x_runs_as_the_derivative_errors_at_sigma_over_dt():
    # softmax(−dt²·E/2σ²) = softmax(−E/2(σ/dt)²): the per-trial swing-up, the same run to rounding.
    base = dict(R=0.002, duration=0.5, noise=False)
    increments = simulate_swingup(config=SwingUpConfig(sigma=1.0, error_scale="delta_x", **base))
    derivative = simulate_swingup(config=SwingUpConfig(sigma=100.0, **base))
    np.testing.assert_allclose(increments.lam, derivative.lam, rtol=0, atol=1e-9)
    assert not np.allclose(simulate_swingup(config=SwingUpConfig(sigma=1.0, **base)).lam, increments.lam, atol=1e-3)


def test_the_error_scale_and_wrap_reach_the_learners_the_teachers_and_the_observer(monkeypatch, teacher):
    reading = Reading(error_scale="normalized", wrap="last")
    assert _trial((), (0.0,) * 4, 0, reading).error_scale == "normalized"
    candidate = swingup_config(reading, SETTINGS, 0.001)
    assert (candidate.error_scale, candidate.wrap) == ("normalized", "last")
    # (No R = 0.001 teacher stays up under this reading: the study is handed one, to see what it observes with.)
    monkeypatch.setattr(study, "_teacher", lambda reading, settings, modules, R: (teacher, {"R": R}))
    seen = []
    observe = study.observe_batched
    monkeypatch.setattr(study, "observe_batched",
                        lambda *a, **k: seen.append((k["config"], k["modules"])) or observe(*a, **k))
    imitating = Claim("imitating-probe", "runs one imitation cell", (Cell(R=0.002, teacher_R=0.001),),
                      lambda evidence: {"holds": True})
    run_reading(reading, StudySettings(trials=1, duration=2.0), claims=[imitating])
    [(config, modules)] = seen
    assert (config.error_scale, config.wrap) == ("normalized", "last")
    assert {m.angle_indices for m in modules} == {(1,)}


# --- The wrap convention: which angles the modules wrap ---------------------------------------------


def _rest(wrap, theta1):
    config = SwingUpConfig(R=0.002, duration=1.0, noise=False, wrap=wrap, initial_state=[theta1, 0.0, 0.0, 0.0])
    return run_batch([trial_from_config(config, ACROBOT.modules(0.002), 0)], [], plant="acrobot", duration=1.0)[0]


def test_wrapping_every_angle_makes_one_turn_of_link_1_the_hanging_rest_and_wrapping_theta2_alone_does_not():
    # Hanging at rest, θ1 = 0 or one turn on, 2π, is one posture: wrapped, module 1 (operating point
    # θ1 = 0) sees no deviation and pushes nothing; with θ2 alone wrapped it sees θ1 − 0 = 2π and kicks.
    assert _rest("all", 0.0).peak_torque < 1e-6 and _rest("all", 2 * math.pi).peak_torque < 1e-6
    assert _rest("last", 0.0).peak_torque < 1e-6
    assert _rest("last", 2 * math.pi).peak_torque > 1.0


def test_wrap_last_keeps_the_plants_last_angle_only_and_leaves_the_gains():
    modules = with_wrap(ACROBOT.modules(0.002), "last")
    assert {m.angle_indices for m in modules} == {(1,)}
    assert all(np.array_equal(a.K, b.K) for a, b in zip(modules, ACROBOT.modules(0.002)))
    pendulum = plant_spec("pendulum").modules(plant_spec("pendulum").default_R)
    assert with_wrap(pendulum, "last")[0].angle_indices == pendulum[0].angle_indices


@pytest.mark.parametrize("cls, field", [(SwingUpConfig, "error_scale"), (SwingUpConfig, "wrap"),
                                        (ObserveConfig, "error_scale"), (ObserveConfig, "wrap")])
@pytest.mark.parametrize("value", ["bogus", 1, None])
def test_a_config_refuses_an_unknown_error_scale_or_wrap_by_name(cls, field, value):
    with pytest.raises(InvalidParameterError) as info:
        cls(**{field: value})
    assert info.value.parameter == field


@pytest.mark.parametrize("wrap", WRAPS)
def test_each_modules_torque_is_its_gain_on_the_deviation_its_wrap_gives(wrap):
    # The per-trial module system (Drake's primitives) against −K_i·d written out: d = x − x_i with the
    # wrapped angles into (−π, π], and under "saturated" held within ±π/2.
    x = np.array([2.5, -2.9, 0.3, -0.2])
    for module in with_wrap(ACROBOT.modules(0.002), wrap):
        d = x - module.x
        for j in (0, 1) if wrap != "last" else (1,):
            d[j] = (d[j] + math.pi) % (2 * math.pi) - math.pi
            if wrap == "saturated":
                d[j] = min(max(d[j], -math.pi / 2), math.pi / 2)
        system = MakeMosaicModule(module, dt=0.01)
        context = system.CreateDefaultContext()
        system.get_input_port().FixValue(context, np.concatenate([x, x, [0.0]]))
        torque = system.get_output_port().Eval(context)[-1]
        assert torque == pytest.approx(-(module.K @ d)[0], rel=1e-12, abs=1e-9)


@pytest.mark.parametrize("wrap", WRAPS)
def test_the_observer_diagram_and_the_batched_observation_agree_under_each_wrap(teacher, wrap):
    config = ObserveConfig(R=0.002, wrap=wrap)
    diagram, batched = observe(teacher, config=config), observe_batched(teacher, config=config)
    np.testing.assert_allclose(batched.lam, diagram.lam, rtol=0, atol=1e-9)


def test_saturated_holds_every_angles_deviation_within_a_quarter_turn():
    module = with_wrap(ACROBOT.modules(0.002), "saturated")[3]  # upright: x_4 = (π, 0, 0, 0)
    d = module.error(np.array([[0.5, 3.0, 5.0, -7.0], [3.0, 0.1, 0.0, 0.0]]))
    assert d[0].tolist() == [-math.pi / 2, math.pi / 2, 5.0, -7.0]  # the velocities are not angles
    assert d[1, :2] == pytest.approx([3.0 - math.pi, 0.1], rel=1e-12)


# --- Velocity increments: the noise enters the velocities, not the torque --------------------------


def _at_rest(noise_input, std, **kw):
    config = SwingUpConfig(R=0.002, duration=0.5, noise_std=std, noise_input=noise_input,
                           initial_state=[0.0, 0.0, 0.0, 0.0])
    return run_batch([trial_from_config(config, ACROBOT.modules(0.002), 7)], [], plant="acrobot",
                     duration=0.5, states=True, **kw)[0]


def test_velocity_noise_kicks_each_velocity_by_its_increment_after_the_tick():
    # Hanging at rest, module 1 pushes nothing: one tick on, the velocities differ from a quiet run's
    # by tick 0's increments √dt·ξ_0 (to first order: the tick's motion adds ~1e-4), and no torque acts.
    quiet, kicked = _at_rest("torque", 1e-12), _at_rest("velocity", 0.1)
    increments = 0.1 * velocity_normals(7, 50, 2)[0]
    np.testing.assert_allclose(kicked.states[1, 2:] - quiet.states[1, 2:], increments, atol=2e-3)
    assert np.all(kicked.states[0] == quiet.states[0])  # measured before the kick
    torque_noise = _at_rest("torque", 0.1)
    assert not np.allclose(torque_noise.states[1, 2:], kicked.states[1, 2:], atol=1e-3)


def test_a_single_runs_diagram_refuses_velocity_noise_naming_it():
    with pytest.raises(InvalidParameterError) as info:
        simulate_swingup(config=SwingUpConfig(duration=0.1, noise_input="velocity"))
    assert info.value.parameter == "noise_input"
    simulate_swingup(config=SwingUpConfig(duration=0.1, noise_input="velocity", noise=False))  # no noise: runs


def test_the_velocity_reading_reaches_the_learners_and_teachers():
    reading = Reading(noise="velocity")
    trial = _trial((), (0.0,) * 4, 0, reading)
    assert (trial.noise_input, trial.noise_std) == ("velocity", pytest.approx(0.1, rel=1e-15))
    assert swingup_config(reading, SETTINGS, 0.001).noise_input == "velocity"
    assert _trial((), (0.0,) * 4, 0, Reading()).noise_input == "torque"


# --- ε in control: Eq. 7's brief average of the learner's errors -------------------------------------


def test_epsilon_averages_the_learners_errors_from_the_first_tick():
    # Tick 0 starts from E = 0 and both runs see the same first error e_0 (same start, no torque yet):
    # under ε, E_0 = (1 − exp(−dt/ε))·e_0, Eq. 7 exactly discretized.
    reading = Reading(epsilon=0.05)
    assert _trial((), (0.0,) * 4, 0, reading).epsilon == 0.05
    assert swingup_config(reading, SETTINGS, 0.001).epsilon == 0.05
    plain = simulate_swingup(config=SwingUpConfig(duration=0.05, noise=False))
    averaged = simulate_swingup(config=SwingUpConfig(duration=0.05, noise=False, epsilon=0.05))
    np.testing.assert_allclose(averaged.errors[0], (1 - math.exp(-0.01 / 0.05)) * plain.errors[0], rtol=1e-12)
