"""The online learner as a Drake system: the modules' forward models learned once per tick.

The estimator is :class:`~mosaic_drake.core.learning.ResponsibilityWeightedRLS`; this system feeds it the
controller's own samples inside a diagram.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ..core.errors import InvalidParameterError, SimulationFailedError, check_positive
from ..core.learning import LinearModel, ResponsibilityWeightedRLS


class ModuleLearner(LeafSystem):
    """Learns the modules' forward models online, once per tick (the same estimator as offline).

    .. pydrake_system::

        name: ModuleLearner
        input_ports:
        - state
        - previous_state
        - applied_torque
        - responsibility
        output_ports:
        - parameters

    ``state`` is x_k (nx); ``previous_state`` x_{k−1} (nx), e.g. the controller's state hold;
    ``applied_torque`` the torque that acted over the tick just ended, u_{k−1} plus noise (nu);
    ``responsibility`` the λ the mixer held over that tick (n). ``parameters`` is the estimator's packed
    state (see :meth:`ResponsibilityWeightedRLS.pack`); decode it with :meth:`models`.

    The estimator's state lives in the context (one discrete state vector), so each context learns
    on its own and a reset context starts again from the initial models.
    """

    def __init__(self, estimator: ResponsibilityWeightedRLS, *, dt: float = 0.01):
        super().__init__()
        if not isinstance(estimator, ResponsibilityWeightedRLS):
            raise InvalidParameterError(
                "estimator", f"estimator must be a ResponsibilityWeightedRLS, got {type(estimator).__name__}.")
        self._estimator = estimator
        self.dt = check_positive("dt", dt)
        nx, nu, n = estimator.nx, estimator.nu, len(estimator.modules)
        self._x = self.DeclareVectorInputPort("state", nx)
        self._x_prev = self.DeclareVectorInputPort("previous_state", nx)
        self._u = self.DeclareVectorInputPort("applied_torque", nu)
        self._lam = self.DeclareVectorInputPort("responsibility", n)
        self._state = self.DeclareDiscreteState(BasicVector(estimator.pack()))
        self.DeclareStateOutputPort("parameters", self._state)
        self.DeclarePeriodicDiscreteUpdateEvent(self.dt, 0.0, self._update)

    def _update(self, context, discrete_state):
        if context.get_time() < 0.5 * self.dt:
            return  # tick 0: no tick has ended yet
        x, x_prev = self._x.Eval(context), self._x_prev.Eval(context)
        est = self._estimator
        est.unpack_unchecked(context.get_discrete_state(self._state).value())  # finite: every sample was checked
        u, lam = self._u.Eval(context), self._lam.Eval(context)
        sample = np.concatenate([x, x_prev, u, lam])
        if not np.isfinite(sample).all() or lam.min() < 0.0 or lam.max() > 1.0:
            # Raised, not returned as EventStatus.Failed (see ResponsibilityMixer._fail).
            raise SimulationFailedError(
                f"ModuleLearner at t = {context.get_time():.2f} s: the sample is not finite or λ is "
                f"outside [0, 1] (x = {x.tolist()!r}, u = {u.tolist()!r}, λ = {lam.tolist()!r}).")
        est.update_unchecked(0.5 * (x + x_prev), u, (x - x_prev) / self.dt, lam)  # checked just above
        discrete_state.set_value(self._state, est.pack())

    def estimator(self, context) -> ResponsibilityWeightedRLS:
        """The estimator loaded with what ``context`` (this system's own) has learned so far."""
        self._estimator.unpack(context.get_discrete_state(self._state).value())
        return self._estimator

    def models(self, context) -> list[LinearModel]:
        """The models learned so far in ``context`` (this system's own context)."""
        return self.estimator(context).models()
