"""The responsibility mixer (Eqs. 4, 7, 18): the Drake system that mixes the modules every tick.

The ``float`` system's tick is :func:`mosaic_drake.core.tick.scalar_tick` (the softmax of
:mod:`mosaic_drake.core.responsibility`, specialized to the sizes); this system applies it once per tick inside a
diagram, reading every module's residual and torque from one stacked port. It is a
``TemplateSystem``: ``ResponsibilityMixer`` is the ``float`` instance, ``ResponsibilityMixer_[T]`` the
one for ``T`` in (float, AutoDiffXd, Expression), so ``ToAutoDiffXd()``, ``ToSymbolic()`` and
``Clone()`` work and Drake's ``Linearize`` can differentiate through it.
"""

from __future__ import annotations

import math

import numpy as np
import pydrake.math as drake_math
from pydrake.autodiffutils import AutoDiffXd
from pydrake.symbolic import Expression
from pydrake.systems.framework import BasicVector_, LeafContext_, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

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
from ..core.responsibility import check_log_prior, log_responsibility
from ..core.tick import error_scale as _error_scale
from ..core.tick import scalar_tick

#: The entries of the mixer's numeric parameter, in order (``torque_limit`` = inf: no limit).
PARAMETERS = ("sigma", "epsilon", "torque_limit")

_UNCHANGED = object()


def _checked_parameters(sigma, epsilon, torque_limit) -> list[float]:
    return [check_range("sigma", sigma, *SIGMA_RANGE), check_range("epsilon", epsilon, *EPSILON_RANGE, unit=" s"),
            math.inf if torque_limit is None else check_positive("torque_limit", torque_limit)]


def _value(x) -> float:
    """The double value of a parameter of any scalar type (its derivatives are not followed)."""
    if isinstance(x, AutoDiffXd):
        return x.value()
    if isinstance(x, Expression):
        return x.Evaluate()
    return float(x)


@TemplateSystem.define("ResponsibilityMixer_")
def ResponsibilityMixer_(T):

    class Impl(LeafSystem_[T]):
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
            - log_responsibility (without a prior)
            - log_prior_used (with a prior)

        ``module_predictions`` is the n modules' [r_i; u_i] stacked (n·(nx + nu), see
        :func:`~mosaic_drake.systems.module.AddMosaicModule`); ``log_prior`` (n, only when ``use_prior``)
        is log λ̂, added to the logits as it is, never exponentiated first (−inf excludes a module, on
        purpose only). The outputs λ (n), u = clip(Σ λ_i u_i) (nu, Eq. 18) and E (n) are discrete
        states, held between ticks, so none feeds through an input. Without a prior, ``log_responsibility``
        is log λ from the held errors (finite where λ_i underflows to 0; what observation hands to
        imitation), computed when asked for. With a prior, ``log_prior_used`` holds the log λ̂ the last
        tick used (as the state outputs hold its λ, u and E), so a log of the run has the prior each tick
        had without running the prior again.

        At each tick k, e_i = ‖ẋ̂_i − ẋ‖² (Eq. 2, on derivatives as in Eq. 7; ``error_scale``, one of
        :data:`~mosaic_drake.core.tick.ERROR_SCALES`, may measure it on dt·ẋ or per component); E_i follows Eq. 7's brief
        average (exactly discretized, E = 0 before the first tick; ε = 0 means E = e); λ = Eq. 4 as a
        log-sum-exp softmax with width σ; the torque is Eq. 18, clipped to ±``torque_limit`` when one is
        given. In the swing-up diagram the forward models are fed the torque this system held over the
        last tick, which breaks the λ ↔ u loop. Non-finite errors or torque, or a bad prior, stop the
        simulation with a :class:`~mosaic_drake.core.errors.SimulationFailedError` that says what and
        when.

        σ, ε and the torque limit are the system's numeric parameter (:data:`PARAMETERS`), so one built
        diagram serves trials that differ in them: :meth:`SetParameters` changes them in a context.
        ``dt``, the error scale, the number of modules and their sizes are fixed at construction.
        """

        def _construct(self, num_modules: int, num_states: int, num_inputs: int = 1, *, dt: float = 0.01,
                       sigma: float = 1.0, epsilon: float = 0.0, use_prior: bool = False,
                       torque_limit: float | None = None, error_scale: str = "derivative", converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.n = check_int("num_modules", num_modules, minimum=1)
            self.nx = check_int("num_states", num_states, minimum=1)
            self.nu = check_int("num_inputs", num_inputs, minimum=1)
            self.dt = check_range("dt", dt, *DT_RANGE, unit=" s")
            self.default_parameters = tuple(_checked_parameters(sigma, epsilon, torque_limit))
            self.use_prior = bool(use_prior)
            self.error_scale = error_scale
            self._weight, self._normalized = _error_scale(error_scale, self.dt)

            self._predictions = self.DeclareVectorInputPort("module_predictions", self.n * (self.nx + self.nu))
            self._prior = self.DeclareVectorInputPort("log_prior", self.n) if self.use_prior else None
            self._parameters = self.DeclareNumericParameter(BasicVector_[T](list(self.default_parameters)))

            self._u_state = self.DeclareDiscreteState(self.nu)
            self._lam_state = self.DeclareDiscreteState(BasicVector_[T]([1.0 / self.n] * self.n))
            self._err_state = self.DeclareDiscreteState(self.n)
            self.DeclareStateOutputPort("responsibility", self._lam_state)
            self.DeclareStateOutputPort("torque", self._u_state)
            self.DeclareStateOutputPort("prediction_errors", self._err_state)
            if self.use_prior:
                self._prior_state = self.DeclareDiscreteState(self.n)
                self.DeclareStateOutputPort("log_prior_used", self._prior_state)
            if not self.use_prior:
                self.DeclareVectorOutputPort("log_responsibility", self.n, self._calc_log_responsibility,
                                             prerequisites_of_calc={self.xd_ticket(), self.all_parameters_ticket()})
            if T == float:
                self._tick = scalar_tick(self.n, self.nx, self.nu, with_prior=self.use_prior, weight=self._weight,
                                         normalized=self._normalized)
            update = self._update if T == float else self._update_any_scalar
            self.DeclarePeriodicDiscreteUpdateEvent(self.dt, 0.0, update)

        def _construct_copy(self, other, converter=None):
            sigma, epsilon, limit = other.default_parameters
            Impl._construct(self, other.n, other.nx, other.nu, dt=other.dt, sigma=sigma, epsilon=epsilon,
                            use_prior=other.use_prior, torque_limit=None if math.isinf(limit) else limit,
                            error_scale=other.error_scale, converter=converter)

        @property
        def sigma(self) -> float:
            """The default σ (a context may hold another: :meth:`SetParameters`)."""
            return self.default_parameters[0]

        @property
        def epsilon(self) -> float:
            return self.default_parameters[1]

        @property
        def torque_limit(self) -> float | None:
            limit = self.default_parameters[2]
            return None if math.isinf(limit) else limit

        def SetParameters(self, context, *, sigma=_UNCHANGED, epsilon=_UNCHANGED, torque_limit=_UNCHANGED) -> None:
            """Sets σ, ε [s] and the torque limit (None: none) in ``context`` (this system's own or the
            root's), checked as at construction; the ones not given keep their value."""
            if not isinstance(context, LeafContext_[T]):
                context = self.GetMyMutableContextFromRoot(context)
            values = [_value(v) for v in context.get_numeric_parameter(0).CopyToVector()]
            wanted = [sigma, epsilon, torque_limit]
            current = [values[0], values[1], None if math.isinf(values[2]) else values[2]]
            merged = [c if w is _UNCHANGED else w for c, w in zip(current, wanted)]
            context.get_mutable_numeric_parameter(0).SetFromVector(_checked_parameters(*merged))

        def _calc_log_responsibility(self, context, output):
            E = context.get_discrete_state(self._err_state).CopyToVector()
            sigma = context.get_numeric_parameter(0).CopyToVector()[0]
            if T == float:
                output.SetFromVector(log_responsibility(E, sigma))
                return
            logits = [-x / (2.0 * sigma * sigma) for x in E]
            total = sum((drake_math.exp(z) for z in logits[1:]), drake_math.exp(logits[0]))
            output.SetFromVector(np.array([z - drake_math.log(total) for z in logits], dtype=object))

        def _fail(self, context, problem: str):
            # Raised, not returned as EventStatus.Failed: pydrake 1.51 crashes formatting a failed status
            # of a Python system while AdvanceTo runs without the GIL. The simulator re-raises this error.
            raise SimulationFailedError(f"ResponsibilityMixer at t = {context.get_time():.2f} s: {problem}")

        def _update(self, context, discrete_state):
            # Runs once per tick of every simulation: core.tick's straight-line function of plain floats.
            sigma, epsilon, limit = context.get_numeric_parameter(0).get_value().tolist()
            v = self._predictions.Eval(context).tolist()
            if epsilon != 0.0:  # Eq. 7, exactly discretized over the tick
                a, E = math.exp(-self.dt / epsilon), context.get_discrete_state(self._err_state).value().tolist()
            else:
                a, E = 0.0, None
            c = 1.0 / (2.0 * sigma**2)
            if self._prior is None:
                u, lam, e, finite = self._tick(v, E, a, c, limit)
            else:
                log_prior = self._prior.Eval(context).tolist()
                if not all(x == x and x != math.inf for x in log_prior) or max(log_prior) == -math.inf:
                    try:
                        check_log_prior(log_prior)
                    except InvalidParameterError as exc:
                        self._fail(context, str(exc))
                u, lam, e, finite = self._tick(v, E, a, c, limit, log_prior)
                discrete_state.set_value(self._prior_state, log_prior)
            if not finite:
                self._fail(context, f"the prediction errors or torque are not finite: {e + u!r}.")
            discrete_state.set_value(self._u_state, u)
            discrete_state.set_value(self._lam_state, lam)
            discrete_state.set_value(self._err_state, e)
            return None

        def _update_any_scalar(self, context, discrete_state):
            # The same equations for AutoDiffXd or Expression (Linearize, symbolic analysis). The logits
            # are shifted by the largest one where values can be compared (the softmax does not change,
            # derivatives included); ε and the limit are taken at their values.
            n, nx, nu = self.n, self.nx, self.nu
            sigma, epsilon, limit = context.get_numeric_parameter(0).CopyToVector()
            epsilon, limit = _value(epsilon), _value(limit)
            v = self._predictions.Eval(context)
            w = nx + nu
            squares = [[v[i * w + j] * v[i * w + j] for j in range(nx)] for i in range(n)]
            if self._normalized:  # as core.tick.squared_errors: r_ij² over the modules' mean of it
                means = [sum(squares[i][j] for i in range(n)) / n for j in range(nx)]
                inverse = [1.0 / m if _value(m) > 0.0 else 0.0 for m in means]
                squares = [[row[j] * inverse[j] for j in range(nx)] for row in squares]
            e = [sum(row) * self._weight for row in squares]
            if epsilon != 0.0:
                a = math.exp(-self.dt / epsilon)
                previous = context.get_discrete_state(self._err_state).CopyToVector()
                e = [a * E + (1.0 - a) * x for E, x in zip(previous, e)]
            c = 1.0 / (2.0 * sigma * sigma)
            logits = [-x * c for x in e]
            if self._prior is not None:
                log_prior = self._prior.Eval(context)
                logits = [lp + z for lp, z in zip(log_prior, logits)]
                discrete_state.set_value(self._prior_state, np.array(list(log_prior), dtype=object))
            if T != Expression:
                top = max(logits, key=_value)
                logits = [z - top for z in logits]
            weights = [drake_math.exp(z) for z in logits]
            total = sum(weights[1:], weights[0])
            lam = [x / total for x in weights]
            u = [sum((lam[i] * v[i * w + nx + k] for i in range(1, n)), lam[0] * v[nx + k]) for k in range(nu)]
            if limit != math.inf:
                u = [drake_math.min(drake_math.max(x, -limit), limit) for x in u]
            discrete_state.set_value(self._u_state, np.array(u, dtype=object))
            discrete_state.set_value(self._lam_state, np.array(lam, dtype=object))
            discrete_state.set_value(self._err_state, np.array(e, dtype=object))
            return None

    return Impl


#: The ``float`` mixer (``ResponsibilityMixer_[T]`` for the other scalar types).
ResponsibilityMixer = ResponsibilityMixer_[None]
