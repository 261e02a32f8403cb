"""core.tick's generated function against the equations written out as loops, and the numpy softmax."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mosaic_drake.core.errors import InvalidParameterError
from mosaic_drake.core.responsibility import responsibility
from mosaic_drake.core.tick import scalar_tick, tick_source


def loops(v, E, a, c, limit, p, n, nx, nu):
    """Eqs. 2, 7, 4 and 18 as loops over modules, summing left to right (the order the tick promises)."""
    w = nx + nu
    e = []
    for i in range(n):
        s = v[i * w] * v[i * w]
        for j in range(1, nx):
            s = s + v[i * w + j] * v[i * w + j]
        e.append(a * E[i] + (1.0 - a) * s if a != 0.0 else s)
    if p is None:
        z = [(min(e) - x) * c for x in e]
    else:
        best = min(x for x, q in zip(e, p) if q != -math.inf)
        z = [q - (x - best) * c for x, q in zip(e, p)]
        z = [x - max(z) for x in z]
    weights = [math.exp(x) for x in z]
    total = weights[0]
    for x in weights[1:]:
        total = total + x
    lam = [x / total for x in weights]
    u = []
    for k in range(nu):
        s = lam[0] * v[nx + k]
        for i in range(1, n):
            s = s + lam[i] * v[i * w + nx + k]
        u.append(min(max(s, -limit), limit))
    return u, lam, e


finite = st.floats(-50.0, 50.0, allow_nan=False)


@st.composite
def ticks(draw):
    n, nx, nu = draw(st.integers(1, 5)), draw(st.integers(1, 4)), draw(st.integers(1, 2))
    v = draw(st.lists(finite, min_size=n * (nx + nu), max_size=n * (nx + nu)))
    E = draw(st.lists(st.floats(0.0, 1e4), min_size=n, max_size=n))
    a = draw(st.sampled_from([0.0, math.exp(-0.01 / 0.02), 0.9]))
    sigma = draw(st.floats(0.05, 10.0))
    limit = draw(st.sampled_from([math.inf, 5.0, 300.0]))
    p = draw(st.one_of(st.none(), st.lists(st.one_of(st.floats(-30.0, 0.0), st.just(-math.inf)),
                                           min_size=n, max_size=n).filter(lambda q: max(q) > -math.inf)))
    return n, nx, nu, v, E, a, 1.0 / (2.0 * sigma**2), limit, p


@settings(max_examples=300, deadline=None)
@given(ticks())
def test_the_generated_tick_computes_the_looped_equations_bit_for_bit(case):
    n, nx, nu, v, E, a, c, limit, p = case
    tick = scalar_tick(n, nx, nu, with_prior=p is not None)
    args = (v, E, a, c, limit) if p is None else (v, E, a, c, limit, p)
    u, lam, e, ok = tick(*args)
    assert ok
    assert (u, lam, e) == loops(v, E, a, c, limit, p, n, nx, nu)
    assert math.isclose(sum(lam), 1.0, rel_tol=1e-12) and all(0.0 <= x <= 1.0 for x in lam)
    sigma = math.sqrt(1.0 / (2.0 * c))
    with np.errstate(divide="ignore"):
        reference = responsibility(e, sigma, log_prior=p)
    np.testing.assert_allclose(lam, reference, rtol=1e-9, atol=1e-300)
    if p is not None:
        assert all(x == 0.0 for x, q in zip(lam, p) if q == -math.inf)


def test_a_non_finite_error_is_reported_unclipped():
    tick = scalar_tick(2, 1, 1)
    u, lam, e, ok = tick([math.inf, 1.0, 0.0, 2.0], None, 0.0, 0.5, 1.0)
    assert not ok and e[0] == math.inf


def test_sizes_are_checked():
    with pytest.raises(InvalidParameterError, match="integer >= 1") as info:
        tick_source(2, 0)
    assert info.value.parameter == "num_states"


# --- The array functions (modules on axis 0, trials last) against the scalar tick --------------------

import ast
import inspect

from mosaic_drake.core import tick as kernel
from mosaic_drake.core.symbolic import PRIOR_FLOOR, SymbolicBelief

# The array functions and the scalar tick do the same operations in the same order, so they agree bit
# for bit wherever numpy's exp is the C library's (math.exp). numpy's own AVX-512 exp (used only on CPUs
# that have AVX-512) may round differently in the last bit; there, λ and u are compared to 1e-13.
_probe = -np.geomspace(1e-6, 700.0, 20000)
EXP_IS_LIBM = bool(np.array_equal(np.exp(_probe), [math.exp(v) for v in _probe]))


def _same(ours, theirs, scale=1.0):
    if EXP_IS_LIBM:
        assert np.array_equal(ours, theirs), (ours, theirs)
    else:
        np.testing.assert_allclose(ours, theirs, rtol=1e-13, atol=1e-13 * scale)


@st.composite
def trial(draw, n, nx, nu, with_prior):
    """One trial's inputs: residuals whose squares span 1e-3…1e6, E, a, σ, the torques, a limit, log λ̂."""
    magnitude = st.floats(-1.5, 3.0)  # |r| = 10^x: r² in 1e-3…1e6
    r = [draw(st.sampled_from([-1.0, 1.0])) * 10.0 ** draw(magnitude) for _ in range(n * nx)]
    u = [draw(st.floats(-300.0, 300.0)) for _ in range(n * nu)]
    v = []
    for i in range(n):
        v += r[i * nx:(i + 1) * nx] + u[i * nu:(i + 1) * nu]
    E = [draw(st.floats(0.0, 1e6)) for _ in range(n)]
    a = draw(st.sampled_from([0.0, math.exp(-0.01 / 0.02), math.exp(-0.01 / 0.5), 0.9]))
    sigma = draw(st.sampled_from([1e-3, 0.05, 0.7, 1.0, 2.0]) | st.floats(0.01, 100.0))
    limit = draw(st.sampled_from([math.inf, 1.0, 50.0, 1e3]))
    p = None
    if with_prior:
        p = [draw(st.floats(-50.0, 0.0) | st.just(-math.inf)) for _ in range(n)]
        if max(p) == -math.inf:
            p[draw(st.integers(0, n - 1))] = draw(st.floats(-50.0, 0.0))
    return dict(v=v, E=E, a=a, c=1.0 / (2.0 * sigma**2), limit=limit, p=p)


@st.composite
def batches(draw, trials):
    n, nx, nu = draw(st.integers(1, 6)), draw(st.integers(1, 4)), draw(st.integers(1, 2))
    with_prior = draw(st.booleans())
    return n, nx, nu, [draw(trial(n, nx, nu, with_prior)) for _ in range(trials)]


def _kernel(n, nx, nu, cases, limits_as_array, scale=(1.0, False)):
    """The array functions on the trials side by side (N = len(cases)), as an engine calls them, the
    errors on ``scale`` (:func:`~mosaic_drake.core.tick.error_scale`'s (weight, normalized))."""
    w = nx + nu
    v = np.array([c["v"] for c in cases]).T  # (n·w, N)
    residuals = np.stack([v[i * w:i * w + nx] for i in range(n)])  # (n, nx, N)
    torques = np.stack([v[i * w + nx:(i + 1) * w] for i in range(n)])  # (n, nu, N)
    a = np.array([c["a"] for c in cases])
    c = np.array([x["c"] for x in cases])
    e = kernel.squared_errors(residuals, *scale)
    if np.any(a != 0.0):
        e = kernel.brief_average(np.array([x["E"] for x in cases]).T, e, a)
    log_prior = None if cases[0]["p"] is None else np.array([x["p"] for x in cases]).T
    lam = kernel.softmax(kernel.logits(e, c, log_prior))
    limit = np.array([x["limit"] for x in cases])
    if not limits_as_array:
        limit = None if limit[0] == math.inf else float(limit[0])
    return lam, e, kernel.mixed_torque(lam, torques, limit), torques


def _check_against_scalar_tick(n, nx, nu, cases, limits_as_array, scale=(1.0, False)):
    lam, e, u, torques = _kernel(n, nx, nu, cases, limits_as_array, scale)
    tick = scalar_tick(n, nx, nu, with_prior=cases[0]["p"] is not None, weight=scale[0], normalized=scale[1])
    for j, case in enumerate(cases):
        args = [case["v"], case["E"], case["a"], case["c"], case["limit"]] + ([case["p"]] if case["p"] else [])
        u_s, lam_s, e_s, ok = tick(*args)
        assert ok
        assert e[:, j].tolist() == e_s  # no exp on the way: exact everywhere
        _same(lam[:, j], lam_s)
        _same(u[:, j], u_s, scale=float(np.max(np.abs(torques[..., j]))))


@settings(max_examples=150, deadline=None, derandomize=True)
@given(batches(1))
def test_the_array_functions_for_one_trial_are_the_scalar_tick(batch):
    n, nx, nu, cases = batch
    _check_against_scalar_tick(n, nx, nu, cases, limits_as_array=False)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(batches(5))
def test_the_array_functions_give_each_of_five_trials_its_scalar_tick(batch):
    n, nx, nu, cases = batch
    _check_against_scalar_tick(n, nx, nu, cases, limits_as_array=True)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(batches(3), st.sampled_from(kernel.ERROR_SCALES))
def test_the_array_functions_are_the_scalar_tick_on_every_error_scale(batch, name):
    n, nx, nu, cases = batch
    _check_against_scalar_tick(n, nx, nu, cases, limits_as_array=True, scale=kernel.error_scale(name, 0.01))


def test_the_error_scales_give_the_hand_computed_errors():
    # Two modules, two components: r_1 = (3, 0), r_2 = (1, 0).
    r = np.array([[3.0, 0.0], [1.0, 0.0]])[:, :, None]
    assert kernel.error_scale("derivative", 0.01) == (1.0, False)
    assert kernel.squared_errors(r, *kernel.error_scale("derivative", 0.01))[:, 0].tolist() == [9.0, 1.0]
    # The error of the increment dt·ẋ: dt²·e.
    np.testing.assert_allclose(kernel.squared_errors(r, *kernel.error_scale("delta_x", 0.01))[:, 0],
                               [9e-4, 1e-4], rtol=1e-15)
    # Component 1's modules' mean r² is (9 + 1)/2 = 5; no module errs in component 2, which adds 0.
    np.testing.assert_allclose(kernel.squared_errors(r, *kernel.error_scale("normalized", 0.01))[:, 0],
                               [1.8, 0.2], rtol=1e-15)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(st.integers(1, 6), st.integers(1, 4), st.integers(0, 2**32 - 1))
def test_normalized_errors_have_no_unit_and_sum_to_n_per_component_some_module_errs_in(n, nx, seed):
    rng = np.random.default_rng(seed)
    r = rng.normal(size=(n, nx, 3)) * 10.0 ** rng.integers(-4, 5, size=(1, nx, 1))
    r[:, rng.integers(0, nx)] = 0.0  # a component no module errs in
    e = kernel.squared_errors(r, 1.0, True)
    erring = np.sum(np.any(r != 0.0, axis=0), axis=0)  # per trial
    np.testing.assert_allclose(e.sum(axis=0), n * erring, rtol=1e-12)
    units = 2.0 ** rng.integers(-20, 21, size=(1, nx, 1))  # a change of unit per component (exact)
    assert np.array_equal(kernel.squared_errors(r * units, 1.0, True), e)


def test_a_non_finite_residual_gives_a_non_finite_error_on_every_scale():
    for bad in (np.inf, np.nan):
        r = np.array([[bad, 1.0], [2.0, 1.0]])[:, :, None]
        for name in kernel.ERROR_SCALES:
            with np.errstate(invalid="ignore"):  # inf·0 (the callers silence it)
                e = kernel.squared_errors(r, *kernel.error_scale(name, 0.01))
            assert not np.isfinite(e[0, 0]), (bad, name)
            u, lam, E, finite = scalar_tick(2, 2, 1, normalized=name == "normalized")(
                [bad, 1.0, 0.0, 2.0, 1.0, 0.0], None, 0.0, 0.5, math.inf)
            assert not finite, (bad, name)


def test_a_bad_error_scale_or_weight_is_refused_by_name():
    with pytest.raises(InvalidParameterError) as info:
        kernel.error_scale("increments", 0.01)
    assert info.value.parameter == "error_scale"
    for weight in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(InvalidParameterError) as info:
            tick_source(2, 2, weight=weight)
        assert info.value.parameter == "weight"


@settings(max_examples=150, deadline=None, derandomize=True)
@given(batches(5))
def test_lambda_is_a_probability_vector_with_excluded_modules_at_zero(batch):
    n, nx, nu, cases = batch
    lam, _, _, _ = _kernel(n, nx, nu, cases, limits_as_array=True)
    assert np.all(lam >= 0.0) and np.all(lam <= 1.0)
    total = lam[0].copy()
    for i in range(1, n):
        total += lam[i]
    np.testing.assert_allclose(total, 1.0, rtol=0, atol=n * 2.3e-16)
    if cases[0]["p"] is not None:
        excluded = np.array([c["p"] for c in cases]).T == -math.inf
        assert np.all(lam[excluded] == 0.0)
        assert np.all(np.max(lam, axis=0) > 0.0)


def test_a_trial_is_the_same_alone_and_among_others():
    rng = np.random.default_rng(3)
    E = rng.uniform(0.0, 1e3, size=(4, 7))
    c = rng.uniform(0.1, 3.0, size=7)
    log_prior = np.log(rng.dirichlet(np.ones(4), size=7).T)
    log_prior[1, 2] = -np.inf
    lam = kernel.softmax(kernel.logits(E, c, log_prior))
    for j in range(7):
        alone = kernel.softmax(kernel.logits(E[:, j:j + 1], c[j], log_prior[:, j:j + 1]))
        assert np.array_equal(alone[:, 0], lam[:, j])


def test_the_symbolic_step_of_stacked_beliefs_is_each_beliefs_own_and_symbolic_beliefs():
    # Three beliefs of 1, 3 and 5 positions side by side (padded to 5), each against its own column
    # alone and against SymbolicBelief (fewer than 8 positions and modules: the same sums, bit for bit).
    rng = np.random.default_rng(4)
    beliefs = [SymbolicBelief((2,), (1.0,), 4), SymbolicBelief((1, 3, 4), (0.05, 0.03, 1.0), 4),
               SymbolicBelief((1, 2, 1, 3, 4), (0.02, 0.02, 0.05, 0.03, 1.0), 4, sigma=0.7)]
    tables = kernel.stack_symbolic_tables([b.tables for b in beliefs])
    assert tables.module.shape == (5, 3) and tables.last.tolist() == [0, 2, 4]
    c = np.array([b._inv_two_sigma_sq for b in beliefs])
    states = [b.initial_state() for b in beliefs]
    ell = np.full((5, 3), -np.inf)
    ell[0] = 0.0
    position, ticks = np.zeros(3, dtype=int), np.zeros(3)
    moved = set()
    for k in range(300):
        E = rng.uniform(0.0, 5.0, size=(4, 3))
        predicted = kernel.symbolic_predict(ell, tables)
        log_prior = kernel.symbolic_log_prior(predicted, tables, 4, PRIOR_FLOOR)
        ell, position, ticks = kernel.symbolic_update(predicted, E, c, tables, position, ticks)
        for j, b in enumerate(beliefs):
            m = b.num_positions
            prior_j, states[j] = b.step(states[j], E[:, j])
            assert np.array_equal(prior_j, log_prior[:, j]), (k, j)
            assert np.array_equal(states[j].log_belief, ell[:m, j]) and np.all(ell[m:, j] == -np.inf)
            assert (states[j].position, states[j].ticks) == (position[j], ticks[j])
            moved.add((j, int(position[j])))
    assert {(2, p) for p in range(1, 5)} <= moved  # the five-position belief went through its sequence


def test_a_beliefs_tables_are_a_copy_in_the_kernels_layout():
    b = SymbolicBelief((1, 3, 4), (0.3, 0.2, 1.0), 4, dt=0.01)
    t = b.tables
    assert t.module[:, 0].tolist() == [0, 2, 3] and t.last.tolist() == [2]
    assert t.log_move[-1, 0] == -np.inf and t.limit[-1, 0] == np.inf
    np.testing.assert_allclose(np.exp(t.log_move[:2, 0]), [0.01 / 0.3, 0.01 / 0.2])
    np.testing.assert_allclose(t.limit[:2, 0], [4 * 30, 4 * 20], rtol=1e-8)
    t.log_stay[:] = 5.0
    assert np.all(b.tables.log_stay <= 0.0)


# --- One source: both engines take their tick from core.tick -------------------------------------------


def _imports_from_core_tick(module) -> set:
    tree = ast.parse(inspect.getsource(module))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 2 and node.module == "core.tick":
            names |= {alias.name for alias in node.names}
    return names


def test_both_engines_take_their_tick_from_core_tick():
    from mosaic_drake.systems import batched, mixer

    assert "scalar_tick" in _imports_from_core_tick(mixer) and mixer.scalar_tick is kernel.scalar_tick
    used = _imports_from_core_tick(batched)
    assert {"residuals", "module_torques", "squared_errors", "brief_average", "logits", "softmax", "mixed_torque",
            "symbolic_predict", "symbolic_log_prior", "symbolic_update"} <= used
    assert all(getattr(batched, name) is getattr(kernel, name) for name in used)


def test_the_batched_engine_has_no_softmax_or_belief_internals_of_its_own():
    from mosaic_drake.systems import batched

    tree = ast.parse(inspect.getsource(batched))
    calls = {node.func.attr for node in ast.walk(tree)
             if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)}
    assert not calls & {"exp", "log", "logaddexp", "log1p"}, calls & {"exp", "log", "logaddexp", "log1p"}
    private = {node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)
               and node.attr in {"_log_stay", "_log_move", "_limit", "_index", "_inv_two_sigma_sq", "_tables"}}
    assert not private, private


def test_core_imports_nothing_from_systems_or_experiments():
    from pathlib import Path

    import mosaic_drake.core

    outside = ("mosaic_drake.systems", "mosaic_drake.experiments")
    for path in Path(mosaic_drake.core.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                target = node.module or ""
                if node.level == 2:
                    target = "mosaic_drake." + target
                assert node.level <= 2 and not target.startswith(outside), (path.name, target)
            elif isinstance(node, ast.Import):
                assert not any(alias.name.startswith(outside) for alias in node.names), path.name


def _module_numbers(seed, n=4, nx=4, N=6):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, nx, nx, N))
    A[:, 0, 1] = 0.0  # a term that is zero in every module and trial: skipped
    B, c, K = (rng.normal(size=(n, nx, N)) for _ in range(3))
    c[:, 2] = 0.0
    K[:, 3] = 0.0
    return rng, A, B, c, K


@pytest.mark.parametrize("seed", range(5))
def test_the_residuals_and_torques_are_the_modules_affine_maps(seed):
    """residuals and module_torques against each trial's r_i = c_i + A_i·d_i + B_i·u − ẋ and u_i = −K_i·d_i
    by numpy's matrix product (another summation order, hence the tolerance)."""
    rng, A, B, c, K = _module_numbers(seed)
    n, nx, _, N = A.shape
    d, xdot, u = rng.normal(size=(n, nx, N)), rng.normal(size=(nx, N)), rng.normal(size=N)
    arrays = kernel.module_arrays(A, B, c, K)
    r, torques = kernel.residuals(d, xdot, u, arrays), kernel.module_torques(d, arrays)
    for t in range(N):
        for i in range(n):
            expected = c[i, :, t] + A[i, :, :, t] @ d[i, :, t] + B[i, :, t] * u[t] - xdot[:, t]
            np.testing.assert_allclose(r[i, :, t], expected, rtol=1e-12, atol=1e-12)
            assert torques[i, t] == pytest.approx(-K[i, :, t] @ d[i, :, t], rel=1e-12, abs=1e-12)
    assert not arrays.A_used[0, 1] and not arrays.c_used[2] and not arrays.K_used[3] and arrays.A_used.sum() == 15


def test_a_trials_residuals_and_torques_are_the_same_alone_and_among_others():
    rng, A, B, c, K = _module_numbers(7, N=9)
    n, nx, _, N = A.shape
    d, xdot, u = rng.normal(size=(n, nx, N)), rng.normal(size=(nx, N)), rng.normal(size=N)
    arrays = kernel.module_arrays(A, B, c, K)
    r, torques = kernel.residuals(d, xdot, u, arrays), kernel.module_torques(d, arrays)
    for t in (0, 4, 8):
        one = kernel.module_arrays(A[..., t:t + 1], B[..., t:t + 1], c[..., t:t + 1], K[..., t:t + 1])
        one = one._replace(A_used=arrays.A_used, B_used=arrays.B_used, c_used=arrays.c_used, K_used=arrays.K_used)
        alone = kernel.residuals(d[..., t:t + 1], xdot[:, t:t + 1], u[t:t + 1], one)
        assert alone[..., 0].tobytes() == r[..., t].copy().tobytes()
        assert kernel.module_torques(d[..., t:t + 1], one)[:, 0].tobytes() == torques[:, t].copy().tobytes()
