"""The responsibility signal (Eqs. 1–4, 7, 8) for one set of errors: the checked entry points to the
equations of :mod:`mosaic_drake.core.tick`, which every engine runs.

Everything stays in the log domain until the last step: λ_i ∝ exp(log λ̂_i − E_i/2σ²) is a log-sum-exp
softmax, so errors of 10⁶ neither underflow to 0/0 nor give NaN, and a prior λ̂ from an observer (whose
entries underflow to exactly 0.0 in double precision once two errors differ by more than ~6,000 in Eq. 8)
can be carried as log λ̂ without turning into a hard mask. The functions here check their arguments and
compute with :func:`~mosaic_drake.core.tick.logits`, :func:`~mosaic_drake.core.tick.softmax` and
:func:`~mosaic_drake.core.tick.log_softmax` (the modules on axis 0 there, so one set of errors is one
column).
"""

from __future__ import annotations

import math

import numpy as np

from . import tick
from .errors import SIGMA_RANGE, InvalidParameterError, check_finite_array, check_positive, check_range


def check_log_prior(log_prior, name: str = "log_prior") -> np.ndarray:
    """log λ̂ as an array after checking it: no NaN, no +inf, not every entry −inf (an entry of −inf
    excludes that module, on purpose)."""
    values = np.asarray(log_prior, dtype=float)
    if np.any(np.isnan(values)) or np.any(values == np.inf) or not np.any(np.isfinite(values)):
        raise InvalidParameterError(
            name, f"{name} must be a log-probability vector: no NaN or +inf, at least one finite entry, "
            f"got {values.tolist()!r}.")
    return values


def log_softmax(logits) -> np.ndarray:
    """log of the normalized exp(logits) along the last axis: finite wherever the logits are."""
    logits = np.asarray(logits, dtype=float)
    return np.moveaxis(tick.log_softmax(np.moveaxis(logits, -1, 0)), 0, -1)


def log_responsibility(errors, sigma: float, log_prior=None) -> np.ndarray:
    """log λ of Eq. 4 (Eq. 1/8 without a prior) for errors (..., n): log λ̂ − E/2σ², log-normalized.

    Unlike log(λ), it never turns an underflowed λ_i into −inf: this is what observation hands to
    imitation as the prior (the prior lives in the log domain: see the module docstring).
    """
    E = np.asarray(errors, dtype=float)
    c = 1.0 / (2.0 * check_positive("sigma", sigma) ** 2)
    if log_prior is not None:  # modules on axis 0, as the kernel takes them
        log_prior = np.moveaxis(np.broadcast_to(np.asarray(log_prior, dtype=float), E.shape), -1, 0)
    with np.errstate(over="ignore"):  # an overflow is a weight of exactly 0
        return np.moveaxis(tick.log_softmax(tick.logits(np.moveaxis(E, -1, 0), c, log_prior)), 0, -1)


def _log_prior(prior: np.ndarray, name: str = "prior") -> np.ndarray:
    if np.any(~np.isfinite(prior)) or np.any(prior < 0.0) or not np.any(prior > 0.0):
        raise InvalidParameterError(
            name,
            f"{name} must be finite, non-negative and not all zero, got {np.asarray(prior).tolist()!r}.",
        )
    with np.errstate(divide="ignore"):
        return np.log(prior)


def responsibility(errors, sigma: float, prior=None, *, log_prior=None) -> np.ndarray:
    """λ_i = λ̂_i·exp(−E_i/2σ²) / Σ_j λ̂_j·exp(−E_j/2σ²) (Eq. 4; Eq. 1 without a prior; Eq. 8).

    Computed as a log-sum-exp softmax, so errors of 10⁶ or more neither underflow to 0/0 nor give NaN.
    A prior entry of zero gives that module zero responsibility. Give the prior either as λ̂
    (``prior``) or, as observation yields it, as log λ̂ (``log_prior``).

    Args:
        errors: the (averaged) squared prediction errors E_i, shape (n,), finite.
        sigma: the shared-range parameter σ > 0.
        prior: optional λ̂, shape (n,), non-negative and not all zero (need not sum to 1).

    Raises:
        InvalidParameterError: non-finite or wrongly shaped errors, σ <= 0, or a bad prior.
    """
    E = check_finite_array("errors", errors, (None,))
    if E.size == 0:
        raise InvalidParameterError("errors", "errors must hold at least one module's error.")
    sigma = check_range("sigma", sigma, *SIGMA_RANGE)
    if prior is not None and log_prior is not None:
        raise InvalidParameterError("prior", "give prior or log_prior, not both.")
    if log_prior is not None:
        log_prior = check_log_prior(log_prior)
        if log_prior.shape != E.shape:
            raise InvalidParameterError(
                "log_prior", f"log_prior must have shape {E.shape}, got shape {log_prior.shape}.")
    if prior is not None:
        try:
            lam_hat = np.asarray(prior, dtype=float)
        except (TypeError, ValueError):
            raise InvalidParameterError("prior", f"prior must be numeric, got {prior!r}.") from None
        if lam_hat.shape != E.shape:
            raise InvalidParameterError(
                "prior", f"prior must have shape {E.shape}, got shape {lam_hat.shape}."
            )
        log_prior = _log_prior(lam_hat)
    with np.errstate(over="ignore"):  # an overflow here is a weight of exactly 0, as it should be
        z = tick.logits(E[:, None], 1.0 / (2.0 * sigma * sigma), None if log_prior is None else log_prior[:, None])
    return tick.softmax(z)[:, 0]


def brief_average_decay(dt: float, epsilon: float) -> float:
    """The factor a of Eq. 7's exact discretization over one tick: E_k = a·E_{k−1} + (1 − a)·e_k.

    ε·Ė = −E + e with e held over the tick gives a = exp(−dt/ε); ε = 0 means no averaging (a = 0).
    """
    dt = check_positive("dt", dt)
    epsilon = check_positive("epsilon", epsilon, allow_zero=True)
    return 0.0 if epsilon == 0.0 else math.exp(-dt / epsilon)
