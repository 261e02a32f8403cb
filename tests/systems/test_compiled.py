"""The batched engine's compiled path (numba, ``kernel="compiled"``) against its numpy reference.

Between the paths a trial's numbers agree to floating-point tolerance (numpy's and the C library's
sin, cos and exp may round differently, and the compiled path takes its Runge–Kutta steps inside its
kernel where the numpy path's are Drake's integrator's), so the acrobot, which is chaotic, is compared
over its first second only; the pendulum over whole runs. The kernel's steps are compared with Drake's
RungeKutta3Integrator stepping the same compiled ticks. Within the compiled path a trial is bitwise the same alone and anywhere in a batch, and a
diverging trial fails alone, as on the numpy path (test_batched.py).
"""

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig

from mosaic_drake import plant_spec
from mosaic_drake.core.errors import InvalidParameterError
from mosaic_drake.core.modules import WRAPS, with_wrap
from mosaic_drake.core.tick import ERROR_SCALES
from mosaic_drake.experiments.batch import run_batch
from mosaic_drake.experiments.config import SuccessRegion, default_simulator
from mosaic_drake.systems import compiled
from mosaic_drake.systems.batched import BatchedMosaic, BatchTrial

ACROBOT = plant_spec("acrobot")
MODULES = {R: tuple(ACROBOT.modules(R)) for R in (0.0005, 0.002, 0.01)}
needs_numba = pytest.mark.skipif(not compiled.available(), reason="numba (the fast extra) is not installed")
# The tests that run the compiled kernel pay numba's first compile (about half a minute on a cold cache),
# so they are in the slow tier, on one worker (the cache it writes serves the others).


@pytest.fixture(scope="module")
def table():
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(300, 4)) * 30
    top = logits.max(1, keepdims=True)
    return logits - top - np.log(np.exp(logits - top).sum(1, keepdims=True))


def _trials(count, seed):
    rng = np.random.default_rng(seed)
    return [BatchTrial(
        modules=MODULES[(0.0005, 0.002, 0.01)[j % 3]],
        x0=(math.pi / 12 + rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), 0.0, 0.0),
        seed=int(rng.integers(2**31)), sigma=float(rng.choice([0.5, 1.0, 2.0])),
        epsilon=float(rng.choice([0.0, 0.02])), torque_limit=[None, 50.0][j % 2], prior=[None, 0][j % 2])
        for j in range(count)]


def _run(monkeypatch, kernel, *args, **kwargs):
    monkeypatch.setenv(compiled.KERNEL_VARIABLE, kernel)
    return run_batch(*args, **{"plant": "acrobot", **kwargs})


def _system(trials, kernel=None, tables=()):
    return BatchedMosaic(trials, list(tables), plant=ACROBOT, success=SuccessRegion(), dt=0.01, ticks=10,
                         kernel=kernel)


def test_a_bad_kernel_is_refused_naming_it(monkeypatch):
    trials = _trials(1, 0)
    for bad in ("fast", "", 3, "NUMPY"):
        with pytest.raises(InvalidParameterError) as error:
            _system(trials, bad)
        assert error.value.parameter == "kernel"
    monkeypatch.setenv(compiled.KERNEL_VARIABLE, "jax")
    with pytest.raises(InvalidParameterError) as error:
        _system(trials)
    assert error.value.parameter == compiled.KERNEL_VARIABLE and "jax" in str(error.value)


def test_the_numpy_path_is_the_default_and_can_be_forced(monkeypatch):
    monkeypatch.delenv(compiled.KERNEL_VARIABLE, raising=False)
    trials = _trials(2, 1)
    assert _system(trials).kernel == "numpy"
    assert _system(trials, "numpy").kernel == "numpy"
    monkeypatch.setenv(compiled.KERNEL_VARIABLE, "numpy")
    assert _system(trials, "auto").kernel == ("compiled" if compiled.available() else "numpy")  # the argument wins
    assert all(r.error is None for r in run_batch(trials, plant="acrobot", duration=0.5))


def test_what_the_compiled_path_cannot_run_is_refused_or_left_to_numpy():
    symbolic = [BatchTrial(modules=MODULES[0.002], x0=(0.3, 0.0, 0.0, 0.0), seed=0, schedule=((1, 4), (0.5, 1.0)))]
    with pytest.raises(InvalidParameterError) as error:
        _system(symbolic, "compiled")
    assert error.value.parameter == "kernel"
    assert _system(symbolic, "auto").kernel == "numpy"


@needs_numba
def test_a_success_region_with_its_own_inside_stays_on_numpy():
    class Wider(SuccessRegion):
        def inside(self, x, plant):
            return super().inside(x, plant) | True

    kwargs = dict(plant=ACROBOT, success=Wider(), dt=0.01, ticks=10)
    with pytest.raises(InvalidParameterError, match=r"its own inside\(\) runs on the numpy path") as info:
        BatchedMosaic(_trials(1, 7), [], kernel="compiled", **kwargs)
    assert info.value.parameter == "kernel"
    assert BatchedMosaic(_trials(1, 7), [], kernel="auto", **kwargs).kernel == "numpy"


@needs_numba
def test_the_compiled_path_compiles_core_ticks_own_functions():
    """No fourth copy: each compiled tick function is core.tick's code object, and the engine's kernel
    calls those compiled forms."""
    from mosaic_drake.core import tick

    ours = compiled.tick_functions()
    for name in ("residuals", "module_torques", "squared_errors", "brief_average", "logits", "softmax",
                 "mixed_torque", "clip_torque"):
        assert ours[name].py_func.__code__ is getattr(tick, name).__code__, name
        assert compiled.kernels()[name] is ours[name]


@needs_numba
def test_auto_compiles_where_numba_imports():
    assert _system(_trials(1, 2), "auto").kernel == "compiled"


@pytest.mark.slow
@pytest.mark.xdist_group("compiled")
@needs_numba
@pytest.mark.parametrize("loop_break", ["midpoint", "exact"])
def test_the_paths_agree_on_the_acrobot_over_its_first_second(monkeypatch, table, loop_break):
    trials = _trials(24, 3)  # noise on, priors, brief averages, torque limits
    kwargs = dict(duration=1.0, states=True, symbols=True, loop_break=loop_break)
    reference = _run(monkeypatch, "numpy", trials, [table], **kwargs)
    ours = _run(monkeypatch, "compiled", trials, [table], **kwargs)
    for a, b in zip(reference, ours):
        assert np.abs(a.states - b.states).max() < 1e-9
        assert b.peak_torque == pytest.approx(a.peak_torque, rel=1e-9)
        assert np.allclose(b.excursion, a.excursion, rtol=1e-9, atol=1e-12)
        assert (a.success, a.time_to_goal, a.symbols, a.error) == (b.success, b.time_to_goal, b.symbols, b.error)


@pytest.mark.slow
@pytest.mark.xdist_group("compiled")
@needs_numba
@pytest.mark.parametrize("error_scale", ERROR_SCALES)
@pytest.mark.parametrize("wrap", WRAPS)
def test_the_paths_agree_on_every_error_scale_and_wrap(monkeypatch, table, error_scale, wrap):
    trials = [replace(t, modules=with_wrap(t.modules, wrap), error_scale=error_scale) for t in _trials(12, 5)]
    kwargs = dict(duration=1.0, states=True, symbols=True)
    reference = _run(monkeypatch, "numpy", trials, [table], **kwargs)
    ours = _run(monkeypatch, "compiled", trials, [table], **kwargs)
    for a, b in zip(reference, ours):
        assert np.abs(a.states - b.states).max() < 1e-9
        assert (a.success, a.time_to_goal, a.symbols, a.error) == (b.success, b.time_to_goal, b.symbols, b.error)


@pytest.mark.slow
@pytest.mark.xdist_group("compiled")
@needs_numba
@pytest.mark.parametrize("scheme", ["runge_kutta3", "runge_kutta2"])  # the kernel's own step; Drake's
def test_the_paths_agree_with_velocity_noise_and_a_trial_is_the_same_alone(monkeypatch, table, scheme):
    trials = [replace(t, noise_input=("velocity", "torque")[j % 2]) for j, t in enumerate(_trials(8, 6))]
    kwargs = dict(duration=1.0, states=True, symbols=True, simulator=default_simulator(scheme=scheme))
    reference = _run(monkeypatch, "numpy", trials, [table], **kwargs)
    ours = _run(monkeypatch, "compiled", trials, [table], **kwargs)
    alone = _run(monkeypatch, "compiled", trials[:1], [table], **kwargs)[0]
    for a, b in zip(reference, ours):
        assert np.abs(a.states - b.states).max() < 1e-9
        assert (a.success, a.time_to_goal, a.symbols, a.error) == (b.success, b.time_to_goal, b.symbols, b.error)
    assert np.array_equal(alone.states, ours[0].states)


@pytest.mark.slow
@pytest.mark.xdist_group("compiled")
@needs_numba
@pytest.mark.parametrize("name", ["pendulum", "cartpole"])
def test_the_paths_agree_on_whole_runs_of_the_other_plants(monkeypatch, name):
    spec = plant_spec(name)
    trials = [BatchTrial(modules=tuple(spec.modules(spec.default_R)), x0=spec.default_initial_state, seed=s)
              for s in range(4)]
    duration = 20.0 if name == "pendulum" else 4.0  # the cart-pole's 30 s swing-up: its first 4 s
    reference = _run(monkeypatch, "numpy", trials, plant=name, duration=duration)
    ours = _run(monkeypatch, "compiled", trials, plant=name, duration=duration)
    for a, b in zip(reference, ours):
        assert (a.success, a.stays, a.time_to_goal, a.settle_time, a.error) == (
            b.success, b.stays, b.time_to_goal, b.settle_time, b.error)
        np.testing.assert_allclose(b.final_state, a.final_state, rtol=1e-7, atol=1e-9)
        assert b.peak_torque == pytest.approx(a.peak_torque, rel=1e-7)
    if name == "pendulum":
        assert sum(r.success and r.stays for r in ours) >= 3  # runs that swing up


@pytest.mark.slow
@pytest.mark.xdist_group("compiled")
@needs_numba
def test_on_the_compiled_path_a_trial_is_bitwise_the_same_alone_and_anywhere_in_a_batch(monkeypatch, table):
    trials = _trials(30, 4)
    full = _run(monkeypatch, "compiled", trials, [table], duration=4.0)
    for j in (0, 7, 18, 29):
        assert _run(monkeypatch, "compiled", [trials[j]], [table], duration=4.0)[0] == full[j]
    order = np.random.default_rng(5).permutation(30)[:11]
    part = _run(monkeypatch, "compiled", [trials[j] for j in order], [table], duration=4.0)
    assert all(part[q] == full[p] for q, p in enumerate(order))
    assert len({r.final_state for r in full}) == 30


@pytest.mark.slow
@pytest.mark.xdist_group("compiled")
@needs_numba
def test_on_the_compiled_path_a_diverging_trial_fails_alone(monkeypatch, table):
    trials = _trials(12, 6)
    blowing = BatchTrial(modules=MODULES[0.002], x0=(0.1, 0.0, 999.0, -999.0), seed=3)
    poisoned_table = np.vstack([table[:5], np.full((5, 4), -np.inf)])  # every module excluded from tick 5
    poisoned = BatchTrial(modules=MODULES[0.002], x0=(0.3, 0.0, 0.0, 0.0), seed=4, prior=1)
    with_bad = _run(monkeypatch, "compiled", trials[:6] + [blowing, poisoned] + trials[6:],
                    [table, poisoned_table], duration=3.0)
    clean = _run(monkeypatch, "compiled", trials, [table, poisoned_table], duration=3.0)
    assert with_bad[:6] + with_bad[8:] == clean
    assert with_bad[6].error and "state" in with_bad[6].error and not with_bad[6].success
    assert with_bad[7].error and "torque" in with_bad[7].error and "t = 0.05 s" in with_bad[7].error
    assert all(np.isfinite(with_bad[k].final_state).all() for k in (6, 7))
    reference = _run(monkeypatch, "numpy", [blowing, poisoned], [table, poisoned_table], duration=3.0)
    assert [r.error for r in reference] == [with_bad[6].error, with_bad[7].error]


@pytest.mark.slow
@pytest.mark.xdist_group("compiled")
@needs_numba
@pytest.mark.parametrize("limit", [None, 100.0])
def test_on_the_compiled_path_an_infinite_torque_fails_the_trial_at_once(monkeypatch, limit):
    import dataclasses

    K = np.zeros_like(MODULES[0.002][0].K)
    K[0, 0] = 1.7e308  # module 1's torque overflows to -inf at θ1 = 1.2 (test_batched.py)
    huge = tuple(dataclasses.replace(m, K=K) if m.index == 1 else m for m in MODULES[0.002])
    trial = BatchTrial(modules=huge, x0=(1.2, 0.0, 0.0, 0.0), seed=0, torque_limit=limit)
    result, = _run(monkeypatch, "compiled", [trial], duration=1.0)
    assert result.error and "torque became non-finite at t = 0.00 s" in result.error, result


def _simulate(system, ticks, scheme="runge_kutta3"):
    simulator = Simulator(system)
    ApplySimulatorConfig(default_simulator(system.dt, scheme), simulator)
    simulator.get_mutable_integrator().set_fixed_step_mode(True)
    system.SetInitialState(simulator.get_mutable_context())
    simulator.Initialize()
    simulator.AdvanceTo(ticks * system.dt)
    return system.results(simulator.get_context())


def test_a_scheme_that_is_not_a_name_is_refused_naming_it():
    for bad in (3, ("runge_kutta3",), b"runge_kutta3"):
        with pytest.raises(InvalidParameterError) as error:
            BatchedMosaic(_trials(1, 0), [], plant=ACROBOT, success=SuccessRegion(), dt=0.01, ticks=10, scheme=bad)
        assert error.value.parameter == "scheme"


@needs_numba
def test_the_kernel_takes_the_steps_only_for_a_scheme_it_has():
    def stepping(kernel, scheme):
        return BatchedMosaic(_trials(1, 0), [], plant=ACROBOT, success=SuccessRegion(), dt=0.01, ticks=10,
                             kernel=kernel, scheme=scheme).stepping

    assert stepping("compiled", "runge_kutta3") == stepping("compiled", "runge_kutta5") == "kernel"
    assert stepping("compiled", "runge_kutta2") == stepping("compiled", None) == "simulator"
    assert stepping("numpy", "runge_kutta3") == "simulator"  # the reference keeps Drake's integrator


@pytest.mark.slow
@pytest.mark.xdist_group("compiled")
@needs_numba
@pytest.mark.parametrize("scheme", ["runge_kutta3", "runge_kutta5"])
@pytest.mark.parametrize("name", ["acrobot", "pendulum", "cartpole"])
def test_the_kernels_steps_are_drakes_integrators(table, name, scheme):
    """The same compiled ticks, stepped once by Drake's fixed-step integrator on continuous state and once
    inside the kernel: the same states to rounding over a second (the acrobot's chaos has not yet grown;
    on the machine that wrote this, to the bit)."""
    spec = plant_spec(name)
    if name == "acrobot":
        trials, tables = _trials(12, 8), [table]
    else:
        trials, tables = [BatchTrial(modules=tuple(spec.modules(spec.default_R)), x0=spec.default_initial_state,
                                     seed=s) for s in range(3)], []
    results = {}
    for stepped_by in (scheme, None):
        system = BatchedMosaic(trials, tables, plant=spec, success=SuccessRegion(), dt=0.01, ticks=100,
                               kernel="compiled", scheme=stepped_by, record_states=True)
        results[system.stepping] = _simulate(system, 100, scheme)
    ours, drakes = results["kernel"], results["simulator"]
    scale = np.abs(drakes["states"]).max()
    assert np.abs(ours["states"] - drakes["states"]).max() <= 1e-10 * scale
    np.testing.assert_allclose(ours["final_state"], drakes["final_state"], rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(ours["first_tick"], drakes["first_tick"])


@pytest.mark.slow
@pytest.mark.xdist_group("compiled")
@needs_numba
def test_run_batch_leaves_other_schemes_and_steps_to_drakes_integrator(monkeypatch):
    trials = _trials(3, 9)
    for config in (SimulatorConfig(integration_scheme="runge_kutta2", max_step_size=0.01, use_error_control=False),
                   SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=0.005, use_error_control=False)):
        ours = _run(monkeypatch, "compiled", trials, duration=1.0, simulator=config, states=True)
        reference = _run(monkeypatch, "numpy", trials, duration=1.0, simulator=config, states=True)
        for a, b in zip(reference, ours):
            assert np.abs(a.states - b.states).max() < 1e-9


@pytest.mark.slow
@pytest.mark.xdist_group("compiled")
@needs_numba
@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6)
       | st.integers(-200, 200).map(lambda m: m * 2 * math.pi))
def test_the_kernels_wrap_is_numpys_to_the_bit(w):
    """The kernel's wrap (its mod by exact subtractions) against numpy's π − mod(π − w, 2π), which the numpy
    path computes, on random angles, wound ones and multiples of 2π."""
    ours = compiled.kernels()["_wrap"](w)
    theirs = np.pi - np.mod(np.pi - np.float64(w), 2 * np.pi)
    assert np.float64(ours).tobytes() == theirs.tobytes()


def _with_specials(rng, shape):
    a = rng.normal(size=shape) * 10.0 ** rng.integers(-3, 4, size=shape)
    flat = a.reshape(-1)
    picks = rng.choice(flat.size, size=max(1, flat.size // 5), replace=False)
    flat[picks] = rng.choice([0.0, -0.0, np.inf, -np.inf, np.nan, 1.0], size=picks.size)
    return a


@pytest.mark.slow
@pytest.mark.xdist_group("compiled")
@needs_numba
@pytest.mark.parametrize("seed", range(20))
def test_the_primitives_the_compiled_path_swaps_give_core_ticks_bits(seed):
    """_min0, _max0, _ordered_sum, _add_product, _exp and _min_allowed, as loops in the compiled path,
    against core.tick's numpy forms on random (n, N) arrays with ±0, ±inf and NaN among the entries."""
    from mosaic_drake.core import tick

    ours = compiled.tick_functions()
    rng = np.random.default_rng(seed)
    n, N = int(rng.integers(1, 6)), int(rng.integers(1, 40))
    a, b = _with_specials(rng, (n, N)), _with_specials(rng, (n, N))
    bits = lambda x: np.asarray(x).tobytes()  # noqa: E731
    with np.errstate(all="ignore"):
        for name in ("_min0", "_max0", "_ordered_sum"):
            assert bits(ours[name](a)) == bits(getattr(tick, name)(a)), name
        z = np.where(rng.random((n, N)) < 0.3, -rng.uniform(700.0, 2000.0, (n, N)), a)  # around −750 too
        z[0, 0] = -750.0
        # The loop's shortcuts give what any exp gives there; elsewhere it is the C library's exp (numpy's
        # own SIMD exp may round differently on some CPUs, as the module docstring says).
        shortcut = (z == 0.0) | (z <= -750.0)
        assert bits(tick._exp(z)[shortcut]) == bits(np.where(z[shortcut] == 0.0, 1.0, 0.0))
        libm = np.array([[math.exp(v) if v == v else v for v in row] for row in z.clip(max=700.0)])
        assert bits(ours["_exp"](z.clip(max=700.0))) == bits(np.where(shortcut, np.where(z == 0.0, 1.0, 0.0), libm))
        assert bits(ours["_min_allowed"](a, b)) == bits(tick._min_allowed(a, b))
        for other in (b, b[0]):  # (n, N), and (N,) broadcast over the modules
            theirs, mine = a.copy(), a.copy()
            tick._add_product(theirs, b, other)
            ours["_add_product"](mine, b, other)
            assert bits(mine) == bits(theirs)
