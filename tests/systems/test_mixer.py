"""The responsibility signal (Eqs. 1, 4, 7) as a function and as a Drake system."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mosaic_drake.core.errors import InvalidParameterError, SimulationFailedError
from mosaic_drake.core.responsibility import brief_average_decay, log_responsibility, responsibility
from mosaic_drake.systems.mixer import ResponsibilityMixer

finite_errors = arrays(
    np.float64,
    st.integers(1, 12),
    elements=st.floats(0.0, 1e12, allow_nan=False, allow_infinity=False),
)


@settings(max_examples=300, deadline=None)
@given(errors=finite_errors, sigma=st.floats(1e-3, 1e3), data=st.data())
def test_lambda_is_a_probability_vector(errors, sigma, data):
    prior = data.draw(
        st.none()
        | arrays(np.float64, errors.shape, elements=st.sampled_from([0.0, 1e-300, 0.1, 1.0, 7.0])).filter(
            lambda p: p.sum() > 0
        )
    )
    lam = responsibility(errors, sigma, prior)
    assert lam.shape == errors.shape
    assert np.all(np.isfinite(lam)) and np.all(lam >= 0)
    assert math.isclose(lam.sum(), 1.0, rel_tol=1e-12)
    if prior is not None:
        assert np.all(lam[prior == 0] == 0)


@given(offset=st.floats(1e6, 1e9))
def test_huge_errors_keep_their_relative_weights(offset):
    # Eq. 1 depends only on differences of errors: exp(-(E + c)/2σ²) ∝ exp(-E/2σ²).
    base = np.array([0.0, 1.0, 2.0, 5.0])
    np.testing.assert_allclose(responsibility(base + offset, 1.0), responsibility(base, 1.0), atol=1e-6)


def test_matches_eq_4_written_out():
    E = np.array([0.3, 1.2, 4.0, 0.1])
    prior = np.array([0.1, 0.2, 0.3, 0.4])
    sigma = 2.0
    w = prior * np.exp(-E / (2 * sigma**2))
    np.testing.assert_allclose(responsibility(E, sigma, prior), w / w.sum(), rtol=1e-14)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_errors_raise(bad):
    with pytest.raises(InvalidParameterError, match="errors must be finite") as info:
        responsibility([0.0, bad, 1.0], 1.0)
    assert info.value.parameter == "errors"


def test_no_errors_at_all_raise():
    with pytest.raises(InvalidParameterError, match="errors must hold at least one module's error") as info:
        responsibility([], 1.0)
    assert info.value.parameter == "errors"


@pytest.mark.parametrize("sigma", [0.0, -1.0, np.nan])
def test_non_positive_sigma_raises(sigma):
    with pytest.raises(InvalidParameterError, match="sigma must be finite and > 0") as info:
        responsibility([0.0, 1.0], sigma)
    assert info.value.parameter == "sigma"


@pytest.mark.parametrize("prior, says", [
    ([0.0, 0.0], "be finite, non-negative and not all zero"), ([-0.1, 1.0], "be finite, non-negative and not all zero"),
    ([np.nan, 1.0], "be finite, non-negative and not all zero"), ([1.0, 1.0, 1.0], r"have shape \(2,\)")])
def test_bad_prior_raises(prior, says):
    with pytest.raises(InvalidParameterError, match="prior must " + says) as info:
        responsibility([0.0, 1.0], 1.0, prior)
    assert info.value.parameter == "prior"


def test_brief_average_is_the_exact_solution_of_eq_7():
    # ε·Ė = −E + e with e constant: E(t) = e + (E0 − e)·exp(−t/ε).
    dt, eps, E0, e = 0.01, 0.02, 3.0, 1.0
    a = brief_average_decay(dt, eps)
    assert math.isclose(a * E0 + (1 - a) * e, e + (E0 - e) * math.exp(-dt / eps), rel_tol=1e-14)
    assert brief_average_decay(dt, 0.0) == 0.0


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(sigma=0.0), "sigma"),
        (dict(dt=-0.01), "dt"),
        (dict(epsilon=-1.0), "epsilon"),
        (dict(torque_limit=0.0), "torque_limit"),
    ],
)
def test_mixer_refuses_bad_parameters(kwargs, name):
    with pytest.raises(InvalidParameterError, match=f"{name} must be finite") as info:
        ResponsibilityMixer(4, 4, 1, **kwargs)
    assert info.value.parameter == name


def test_non_finite_input_stops_the_mixer_with_a_clear_message():
    mixer = ResponsibilityMixer(2, 2, 1)
    context = mixer.CreateDefaultContext()
    # [r_1; u_1; r_2; u_2]
    mixer.GetInputPort("module_predictions").FixValue(context, [0.0, np.nan, 1.0, 0.0, 0.0, 2.0])
    with pytest.raises(SimulationFailedError, match="the prediction errors or torque are not finite"):
        mixer.EvalUniquePeriodicDiscreteUpdate(context)


def test_mixer_update_matches_eqs_4_and_18_with_a_prior():
    rng = np.random.default_rng(3)
    n, nx = 4, 4
    mixer = ResponsibilityMixer(n, nx, 1, sigma=1.5, use_prior=True, torque_limit=50.0)
    context = mixer.CreateDefaultContext()
    predicted = rng.normal(size=n * nx) * 3
    measured = rng.normal(size=nx)
    torques = rng.normal(size=n) * 40
    prior = np.array([0.0, 0.5, 0.2, 0.3])
    residuals = (predicted - np.tile(measured, n)).reshape(n, nx)
    mixer.GetInputPort("module_predictions").FixValue(context, np.hstack([residuals, torques[:, None]]).ravel())
    with np.errstate(divide="ignore"):
        mixer.GetInputPort("log_prior").FixValue(context, np.log(prior))  # log 0 = −inf: on purpose
    state = mixer.EvalUniquePeriodicDiscreteUpdate(context)
    E = ((predicted.reshape(n, nx) - measured) ** 2).sum(axis=1)
    w = prior * np.exp(-E / (2 * 1.5**2))
    lam = w / w.sum()
    u = np.clip(lam @ torques, -50.0, 50.0)
    np.testing.assert_allclose(state.get_vector(1).value(), lam, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(state.get_vector(0).value(), [u], rtol=1e-12)
    np.testing.assert_allclose(state.get_vector(2).value(), E, rtol=1e-12)


def test_mixer_has_no_direct_feedthrough():
    mixer = ResponsibilityMixer(4, 4, 1, use_prior=True)
    assert not mixer.HasAnyDirectFeedthrough()


@given(st.lists(st.floats(0.0, 1e6), min_size=2, max_size=6), st.sampled_from([0.5, 1.0, 2.0]))
def test_a_log_prior_from_observation_never_holds_an_underflowed_zero(errors, sigma):
    # Eq. 8 in the log domain: log λ_obs is finite for every error, however far apart, where
    # softmax(−E/2σ²) itself underflows to exactly 0; fed back as the prior (Eq. 4) it then leaves λ
    # positive wherever the learner's own logits are within double range.
    log_lam = log_responsibility(np.array(errors), sigma)
    assert np.all(np.isfinite(log_lam))
    np.testing.assert_allclose(np.exp(log_lam).sum(), 1.0, rtol=1e-12)
    lam = responsibility(np.zeros(len(errors)), 1.0, log_prior=log_lam)
    assert np.all(lam > 0.0) or np.any(log_lam < -700)  # only a prior beyond exp's range may vanish
