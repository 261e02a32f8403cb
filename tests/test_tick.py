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
    with pytest.raises(InvalidParameterError, match="num_states"):
        tick_source(2, 0)
