"""The paper's prior (Sec. 3.3): λ_obs(t) at the same t, log λ̂(t) = log λ_obs(t) (Eq. 4)."""

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from . import PriorSpec


def _payload(observation, *, dt, min_symbol_duration):
    return observation.prior_samples()  # (breaks, values): log λ_obs as a zero-order hold


def _per_trial(payload, *, dt, sigma, num_modules):
    return PiecewisePolynomial.ZeroOrderHold(*payload)


def _batch(payload):
    breaks, values = payload
    return ("table", np.ascontiguousarray(values[:, :-1].T))  # one row per tick, without the held last


PRIOR = PriorSpec(name="time", help="λ_obs(t) at the same t (the paper's)", payload=_payload,
                  per_trial=_per_trial, batch=_batch)
