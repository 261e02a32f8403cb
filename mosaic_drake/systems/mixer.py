"""The responsibility mixer (Eqs. 4, 7, 18): the Drake system that mixes the modules every tick.

The math is :mod:`mosaic_drake.core.responsibility`'s; this system applies it once per tick inside a
diagram, reading every module's residual and torque from one stacked port.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ..core.errors import (
    DT_RANGE,
    EPSILON_RANGE,
    SIGMA_RANGE,
    InvalidParameterError,
    SimulationFailedError,
    check_int,
    check_positive,
    check_range,
)
from ..core.responsibility import brief_average_decay, check_log_prior


class ResponsibilityMixer(LeafSystem):
    """MOSAIC's responsibility signal and mixed torque, updated once per tick of ``dt``.

    .. pydrake_system::

        name: ResponsibilityMixer
        input_ports:
        - module_predictions
        - log_prior (optional)
        output_ports:
        - responsibility
        - torque
        - prediction_errors

    ``module_predictions`` is the n modules' [r_i; u_i] stacked (n·(nx + nu), see
    :func:`~mosaic_drake.systems.module.AddMosaicModule`); ``log_prior`` (n, only when ``use_prior``) is
    log λ̂, added to the logits as it is, never exponentiated first (−inf excludes a module, on purpose
    only). The outputs λ (n), u = clip(Σ λ_i u_i) (nu, Eq. 18) and E (n) are discrete states, held
    between ticks, so none feeds through an input.

    At each tick k, e_i = ‖ẋ̂_i − ẋ‖² (Eq. 2, on derivatives as in Eq. 7); E_i follows Eq. 7's brief average (exactly discretized, E = 0
    before the first tick; ε = 0 means E = e); λ = Eq. 4 as a log-sum-exp softmax with width σ; the
    torque is Eq. 18, clipped to ±``torque_limit`` when one is given. In the swing-up diagram the forward
    models are fed the torque this system held over the last tick, which breaks the λ ↔ u loop.
    Non-finite errors or torque, or a bad prior, stop the simulation with a
    :class:`~mosaic_drake.core.errors.SimulationFailedError` that says what and when.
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
        self.dt = check_range("dt", dt, *DT_RANGE, unit=" s")
        self.sigma = check_range("sigma", sigma, *SIGMA_RANGE)
        self.epsilon = check_range("epsilon", epsilon, *EPSILON_RANGE, unit=" s")
        self.torque_limit = None if torque_limit is None else check_positive("torque_limit", torque_limit)
        self.use_prior = bool(use_prior)
        self._decay = brief_average_decay(self.dt, self.epsilon)
        self._inv_two_sigma_sq = 1.0 / (2.0 * self.sigma**2)

        self._predictions = self.DeclareVectorInputPort("module_predictions", self.n * (self.nx + self.nu))
        self._prior = self.DeclareVectorInputPort("log_prior", self.n) if self.use_prior else None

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
        # Runs once per tick of every simulation: plain Python floats, faster than numpy calls on
        # arrays of a handful of entries (benchmarks/bench_swingup.py measures the whole run).
        n, nx, nu = self.n, self.nx, self.nu
        v = self._predictions.Eval(context).tolist()
        w = nx + nu
        e = [sum([r * r for r in v[i * w:i * w + nx]]) for i in range(n)]
        if self._decay:
            a = self._decay
            previous = context.get_discrete_state(self._err_state).value().tolist()
            e = [a * E + (1.0 - a) * x for E, x in zip(previous, e)]
        c = self._inv_two_sigma_sq
        if self._prior is None:
            best = min(e)
            logits = [(best - x) * c for x in e]
        else:
            try:
                log_prior = check_log_prior(self._prior.Eval(context)).tolist()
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
        u = [sum([lam[i] * v[i * w + nx + k] for i in range(n)]) for k in range(nu)]
        if not math.isfinite(total + sum(e) + sum(u)):
            self._fail(context, f"the prediction errors or torque are not finite: {e + u!r}.")
        if self.torque_limit is not None:
            limit = self.torque_limit
            u = [min(max(v, -limit), limit) for v in u]
        discrete_state.set_value(self._u_state, u)
        discrete_state.set_value(self._lam_state, lam)
        discrete_state.set_value(self._err_state, e)
        return None
