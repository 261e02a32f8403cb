"""The responsibility signal and the mixed torque (Eqs. 1–4, 7, 8, 18).

:func:`responsibility` is the numpy form of Eq. 4; :class:`ResponsibilityMixer` is the Drake system
that applies it every tick inside a diagram.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from .errors import (
    InvalidParameterError,
    SimulationFailedError,
    check_finite_array,
    check_int,
    check_positive,
)


def _softmax(logits: np.ndarray) -> np.ndarray:
    """Normalized exp(logits) by log-sum-exp; entries of −inf get weight 0 (at least one is finite)."""
    shifted = logits - np.max(logits)
    weights = np.exp(shifted)
    return weights / weights.sum()


def _logits(E: np.ndarray, inv_two_sigma_sq: float, log_prior=None) -> np.ndarray:
    """log λ̂_i − E_i/2σ² up to a constant, shifted so that the best allowed module's entry is finite.

    E is shifted by its minimum over the modules the prior allows before scaling, so neither huge
    errors nor a tiny σ overflow into −inf for every module.
    """
    with np.errstate(over="ignore"):  # an overflow here is a weight of exactly 0, as it should be
        if log_prior is None:
            return -(E - E.min()) * inv_two_sigma_sq
        allowed = np.isfinite(log_prior)
        return log_prior - (E - E[allowed].min()) * inv_two_sigma_sq


def _log_prior(prior: np.ndarray, name: str = "prior") -> np.ndarray:
    if np.any(~np.isfinite(prior)) or np.any(prior < 0.0) or not np.any(prior > 0.0):
        raise InvalidParameterError(
            name,
            f"{name} must be finite, non-negative and not all zero, got {np.asarray(prior).tolist()!r}.",
        )
    with np.errstate(divide="ignore"):
        return np.log(prior)


def responsibility(errors, sigma: float, prior=None) -> np.ndarray:
    """λ_i = λ̂_i·exp(−E_i/2σ²) / Σ_j λ̂_j·exp(−E_j/2σ²) (Eq. 4; Eq. 1 without a prior; Eq. 8).

    Computed as a log-sum-exp softmax, so errors of 10⁶ or more neither underflow to 0/0 nor give NaN.
    A prior entry of zero gives that module zero responsibility.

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
    sigma = check_positive("sigma", sigma)
    log_prior = None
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
    return _softmax(_logits(E, 1.0 / (2.0 * sigma * sigma), log_prior))


def brief_average_decay(dt: float, epsilon: float) -> float:
    """The factor a of Eq. 7's exact discretization over one tick: E_k = a·E_{k−1} + (1 − a)·e_k.

    ε·Ė = −E + e with e held over the tick gives a = exp(−dt/ε); ε = 0 means no averaging (a = 0).
    """
    dt = check_positive("dt", dt)
    epsilon = check_positive("epsilon", epsilon, allow_zero=True)
    return 0.0 if epsilon == 0.0 else math.exp(-dt / epsilon)


class ResponsibilityMixer(LeafSystem):
    """MOSAIC's responsibility signal and mixed torque, updated once per tick of ``dt``.

    .. pydrake_system::

        name: ResponsibilityMixer
        input_ports:
        - prediction_residuals
        - module_torques
        - prior (optional)
        output_ports:
        - responsibility
        - torque
        - prediction_errors

    Inputs: ``prediction_residuals`` the n forward models' ẋ̂_i − ẋ stacked (n·nx, see
    :func:`~mosaic_drake.module_systems.AddForwardModels`); ``module_torques`` the n controllers' u_i
    stacked (n·nu); ``prior`` λ̂ (n), declared only when ``use_prior`` is true (Eq. 4).

    Outputs (each a discrete state, held between ticks, so none feeds through an input): ``responsibility``
    λ (n), ``torque`` u = clip(Σ λ_i u_i) (nu, Eq. 18), ``prediction_errors`` E (n).

    At each tick k, e_i = ‖ẋ̂_i − ẋ‖² (Eq. 2, on derivatives as in Eq. 7); E_i follows Eq. 7's brief average (exactly discretized, E = 0
    before the first tick; ε = 0 means E = e); λ = Eq. 4 as a log-sum-exp softmax with width σ; the
    torque is Eq. 18, clipped to ±``torque_limit`` when one is given. In the swing-up diagram the forward
    models are fed the torque this system held over the last tick, which breaks the λ ↔ u loop.
    Non-finite errors or torque, or a bad prior, stop the simulation with a
    :class:`~mosaic_drake.errors.SimulationFailedError` that says what and when.
    """

    def __init__(
        self,
        num_modules: int,
        num_states: int,
        num_inputs: int = 1,
        *,
        dt: float = 0.01,
        sigma: float = 1.0,
        epsilon: float = 0.0,
        use_prior: bool = False,
        torque_limit: float | None = None,
    ):
        super().__init__()
        self.n = check_int("num_modules", num_modules, minimum=1)
        self.nx = check_int("num_states", num_states, minimum=1)
        self.nu = check_int("num_inputs", num_inputs, minimum=1)
        self.dt = check_positive("dt", dt)
        self.sigma = check_positive("sigma", sigma)
        self.epsilon = check_positive("epsilon", epsilon, allow_zero=True)
        self.torque_limit = None if torque_limit is None else check_positive("torque_limit", torque_limit)
        self.use_prior = bool(use_prior)
        self._decay = brief_average_decay(self.dt, self.epsilon)
        self._inv_two_sigma_sq = 1.0 / (2.0 * self.sigma**2)

        self._residuals = self.DeclareVectorInputPort("prediction_residuals", self.n * self.nx)
        self._torques = self.DeclareVectorInputPort("module_torques", self.n * self.nu)
        self._prior = self.DeclareVectorInputPort("prior", self.n) if self.use_prior else None

        uniform = np.full(self.n, 1.0 / self.n)
        self._u_state = self.DeclareDiscreteState(self.nu)
        self._lam_state = self.DeclareDiscreteState(BasicVector(uniform))
        self._err_state = self.DeclareDiscreteState(self.n)
        self.DeclareStateOutputPort("responsibility", self._lam_state)
        self.DeclareStateOutputPort("torque", self._u_state)
        self.DeclareStateOutputPort("prediction_errors", self._err_state)
        self.DeclarePeriodicDiscreteUpdateEvent(self.dt, 0.0, self._update)

    def _fail(self, context, problem: str):
        # Raised, not returned as EventStatus.Failed: pydrake 1.51 crashes formatting a failed status of
        # a Python system while AdvanceTo runs without the GIL. The simulator re-raises this error.
        raise SimulationFailedError(
            f"ResponsibilityMixer at t = {context.get_time():.2f} s: {problem}"
        )

    def _update(self, context, discrete_state):
        # Runs once per tick of every simulation. With a handful of modules, plain Python floats are
        # about three times faster than numpy calls on 4-element arrays (benchmarks/bench_swingup.py).
        n, nx, nu = self.n, self.nx, self.nu
        r = self._residuals.Eval(context).tolist()
        e = [sum([v * v for v in r[i * nx:(i + 1) * nx]]) for i in range(n)]
        if self._decay:
            a = self._decay
            previous = context.get_discrete_state(self._err_state).value().tolist()
            e = [a * E + (1.0 - a) * x for E, x in zip(previous, e)]
        c = self._inv_two_sigma_sq
        if self._prior is None:
            best = min(e)
            logits = [(best - x) * c for x in e]
        else:
            prior = self._prior.Eval(context)
            try:
                log_prior = _log_prior(prior).tolist()
            except InvalidParameterError as exc:
                self._fail(context, str(exc))
            # Shift E by its minimum over the allowed modules first, as in _logits.
            best_e = min(x for x, lp in zip(e, log_prior) if lp != -math.inf)
            logits = [lp - (x - best_e) * c for lp, x in zip(log_prior, e)]
            best = max(logits)
            logits = [z - best for z in logits]
        weights = [math.exp(z) for z in logits]
        total = sum(weights)
        lam = [w / total for w in weights]
        torques = self._torques.Eval(context).tolist()
        u = [sum([lam[i] * torques[i * nu + k] for i in range(n)]) for k in range(nu)]
        if not math.isfinite(total + sum(e) + sum(u)):
            self._fail(context, f"the prediction errors or torque are not finite: {e + u!r}.")
        if self.torque_limit is not None:
            limit = self.torque_limit
            u = [min(max(v, -limit), limit) for v in u]
        discrete_state.set_value(self._u_state, u)
        discrete_state.set_value(self._lam_state, lam)
        discrete_state.set_value(self._err_state, e)
        return None
