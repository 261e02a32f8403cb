"""The symbolic prior as a Drake system: imitation that follows the recognized sequence (README,
"Imitation by symbols"). The math is :mod:`mosaic_drake.core.symbolic`'s; this system runs it once per
tick beside a :class:`~mosaic_drake.systems.mixer.ResponsibilityMixer`, feeding the mixer's
``log_prior`` port from the mixer's own ``prediction_errors``.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ..core.errors import SimulationFailedError, check_positive
from ..core.symbolic import BeliefState, SymbolicBelief


class SymbolicPrior(LeafSystem):
    """The log-belief over positions in the recognized sequence s_1..s_m, and the prior log λ̂ it gives.

    .. pydrake_system::

        name: SymbolicPrior
        input_ports:
        - prediction_errors
        output_ports:
        - log_prior

    ``prediction_errors`` (n) takes the mixer's ``prediction_errors`` output E; ``log_prior`` (n) goes
    to the mixer's ``log_prior`` input. Both run on the same tick ``dt`` with offset 0.

    **Ordering within a tick.** Drake performs every discrete update at a tick from the state before
    that tick. So at tick k the mixer reads this system's ``log_prior`` and forms
    λ_k = softmax(log λ̂_k − E_k/2σ²) while computing E_k, and this system, updating at the same
    instant, can only see the mixer's E from tick k − 1 (its held state). The rule needs
    λ̂_k = prior(predict(ℓ_{k−1})) with ℓ_{k−1} already updated with E_{k−1}, which no state written at
    tick k − 1 can hold (E_{k−1} is written at that very instant). Hence:

    * the discrete state holds ℓ⁻_{k−1}, the belief predicted for tick k − 1 (the one the mixer's prior
      at tick k − 1 came from), not yet updated with E_{k−1}; with the fallback's count and a flag for
      "E pending" (0 before the first tick);
    * the output ``log_prior`` is computed from that state and the input E_{k−1}: update ℓ_{k−1} =
      normalize(ℓ⁻_{k−1} − E_{k−1}/2σ²), clock fallback, predict ℓ⁻_k, and give log λ̂_k. It does not
      read E_k (which the mixer has not yet produced), so the prior at tick k is taken before E_k enters;
    * the periodic update at tick k stores ℓ⁻_k (the same computation), so E_{k−1} enters the belief
      exactly once, and E_k waits in the mixer's state until tick k + 1.

    At tick 0 no error is pending (the mixer's E is its initial 0, ignored): the output is the prior of
    predict(one-hot at position 1). The output feeds through from ``prediction_errors``, but the mixer's
    ``prediction_errors`` is a state output, so the loop mixer → prior → mixer is not algebraic.
    This reproduces :meth:`~mosaic_drake.core.symbolic.SymbolicBelief.step` tick by tick.

    Args:
        symbols: s_1..s_m, 1-based modules in 1..``num_modules``. durations: D_j [s], > 0.
        num_modules: n. dt: the tick [s], the mixer's. sigma: the learner's σ (the mixer's).

    Raises:
        InvalidParameterError: a parameter out of range, naming it.
        SimulationFailedError: during a simulation, non-finite prediction errors.
    """

    def __init__(self, symbols, durations, num_modules: int, *, dt: float = 0.01, sigma: float = 1.0):
        super().__init__()
        self.belief = SymbolicBelief(symbols, durations, num_modules, dt=check_positive("dt", dt),
                                     sigma=check_positive("sigma", sigma))
        self.n = self.belief.num_modules
        self.m = self.belief.num_positions
        self.dt = self.belief.dt
        initial = self.belief.initial_state()
        # [ℓ⁻ (m), position, ticks, pending]; ℓ⁻ starts as ℓ_init, which nothing predicts from before
        # tick 0 (pending = 0).
        start = np.concatenate([initial.log_belief, [initial.position, initial.ticks, 0.0]])
        self._state = self.DeclareDiscreteState(BasicVector(start))
        self._errors = self.DeclareVectorInputPort("prediction_errors", self.n)
        self.DeclareVectorOutputPort(
            "log_prior", self.n, self._calc_log_prior,
            prerequisites_of_calc={self.xd_ticket(), self.input_port_ticket(self._errors.get_index())})
        self.DeclarePeriodicDiscreteUpdateEvent(self.dt, 0.0, self._update)

    @classmethod
    def from_observation(cls, log_lam_obs, *, dt: float = 0.01, sigma: float = 1.0,
                         min_duration: float = 0.1) -> "SymbolicPrior":
        """The prior over the sequence recognized in the learner's own log λ_obs (ticks, n)."""
        belief = SymbolicBelief.from_observation(log_lam_obs, dt=dt, sigma=sigma, min_duration=min_duration)
        return cls(belief.symbols, belief.durations, belief.num_modules, dt=dt, sigma=sigma)

    def _next(self, context) -> tuple[np.ndarray, BeliefState]:
        """(ℓ⁻_k, the belief after E_{k−1}) from the held state and the input."""
        held = context.get_discrete_state(self._state).value()
        m = self.m
        if held[m + 2] == 0.0:
            after = self.belief.initial_state()
        else:
            errors = self._errors.Eval(context)
            if not all(math.isfinite(e) for e in errors):
                raise SimulationFailedError(
                    f"SymbolicPrior at t = {context.get_time():.2f} s: the prediction errors are not "
                    f"finite: {errors.tolist()!r}.")
            before = BeliefState(log_belief=held[:m], position=int(held[m]), ticks=int(held[m + 1]))
            after = self.belief.update(before, held[:m], errors)
        return self.belief.predict(after.log_belief), after

    def _calc_log_prior(self, context, output):
        predicted, _ = self._next(context)
        output.SetFromVector(self.belief.log_prior(predicted))

    def _update(self, context, discrete_state):
        predicted, after = self._next(context)
        discrete_state.set_value(
            self._state, np.concatenate([predicted, [after.position, after.ticks, 1.0]]))
        return None

    def belief_state(self, context) -> BeliefState:
        """The belief held in ``context``: ℓ⁻ of the last tick (or ℓ_init before tick 0) and the count."""
        held = context.get_discrete_state(self._state).value()
        m = self.m
        return BeliefState(log_belief=np.array(held[:m]), position=int(held[m]), ticks=int(held[m + 1]))
