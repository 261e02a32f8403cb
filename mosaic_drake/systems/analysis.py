"""MOSAIC in a form Drake's analysis tools take: an unsampled (continuous-time) controller.

The controller that runs (:func:`~mosaic_drake.systems.controller.MakeMosaicController`) ticks: its λ,
u, E and x_{k−1} are discrete states updated every dt. Drake's ``Linearize`` refuses a diagram that
mixes continuous and discrete state, so a closed loop of a continuous plant and that controller cannot
be linearized as it stands. :func:`MakeUnsampledMosaicController` is the same modules without the tick:
u(x) = Σ λ_i·u_i(x) with u_i(x) = −K_i·wrap(x − x_i) and λ = softmax(log λ̂), a stateless function of
the state (and of the prior). Its λ comes from the prior alone: continuous time has no measured
derivative to score the forward models with, and at an operating point whose module holds all
responsibility the errors would change nothing to first order. Every part converts to AutoDiffXd and
Expression, so ``Linearize(plant + this, context)`` at an equilibrium x_i with λ pinned to module i
gives A_i − B_i·K_i, the linear closed loop that module i's own gain makes: for example module 4's
balance at the top, or module 2's trap at x_2 = (0, π), whose closed loop is stable for the larger R.

This is the choice the package makes for analysis (the alternative, linearizing the sampled loop in
discrete time, needs a discretized plant whose update sees the tick's new torque in the same step, which
a Drake diagram of two discrete systems does not give: both update from the same context).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pydrake.math as drake_math
from pydrake.symbolic import Expression
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem_
from pydrake.systems.primitives import ConstantVectorSource, Linearize
from pydrake.systems.scalar_conversion import TemplateSystem

from ..core.errors import InvalidParameterError, check_finite_array, check_int
from ..core.modules import Module, check_modules
from .controller import _add_modules
from .mixer import _value
from .wiring import check_name


@TemplateSystem.define("PriorMixer_")
def PriorMixer_(T):

    class Impl(LeafSystem_[T]):
        """u = Σ λ_i·u_i with λ = softmax(log λ̂), no state: the unsampled controller's mixer.

        .. pydrake_system::

            name: PriorMixer
            input_ports:
            - module_predictions
            - log_prior
            output_ports:
            - torque
            - responsibility

        ``module_predictions`` is the modules' [r_i; u_i] stacked (the residuals are not used here).
        """

        def _construct(self, num_modules: int, num_states: int, num_inputs: int = 1, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.n = check_int("num_modules", num_modules, minimum=1)
            self.nx = check_int("num_states", num_states, minimum=1)
            self.nu = check_int("num_inputs", num_inputs, minimum=1)
            self._predictions = self.DeclareVectorInputPort("module_predictions", self.n * (self.nx + self.nu))
            self._prior = self.DeclareVectorInputPort("log_prior", self.n)
            self.DeclareVectorOutputPort("torque", self.nu, self._calc_torque)
            self.DeclareVectorOutputPort("responsibility", self.n, self._calc_responsibility,
                                         prerequisites_of_calc={self._prior.ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.n, other.nx, other.nu, converter=converter)

        def _lam(self, context):
            logits = list(self._prior.Eval(context))
            if T != Expression:  # shift by the largest where values compare (the softmax is the same)
                top = max(logits, key=_value)
                logits = [z - top for z in logits]
            weights = [drake_math.exp(z) for z in logits]
            total = sum(weights[1:], weights[0])
            return [w / total for w in weights]

        def _calc_responsibility(self, context, output):
            output.SetFromVector(np.array(self._lam(context), dtype=object if T != float else float))

        def _calc_torque(self, context, output):
            lam = self._lam(context)
            v = self._predictions.Eval(context)
            w, nx = self.nx + self.nu, self.nx
            u = [sum((lam[i] * v[i * w + nx + k] for i in range(1, self.n)), lam[0] * v[nx + k])
                 for k in range(self.nu)]
            output.SetFromVector(np.array(u, dtype=object if T != float else float))

    return Impl


def MakeUnsampledMosaicController(
    modules: Sequence[Module], *, log_prior=None, name: str = "mosaic_unsampled"
) -> Diagram:
    """The unsampled MOSAIC controller for analysis (see the module docstring), one ``Diagram``.

    .. pydrake_system::

        name: mosaic_unsampled
        input_ports:
        - state
        - log_prior (when log_prior is None)
        output_ports:
        - torque
        - responsibility

    Args:
        modules: the module records.
        log_prior: a fixed log λ̂ (n entries; e.g. 0 for the module in charge and −1e3 for the others);
            None exports a ``log_prior`` input instead.
        name: the diagram's name.
    """
    modules = check_modules(modules)
    name = check_name(name)
    n, nx, nu = len(modules), modules[0].num_states, modules[0].num_inputs
    builder = DiagramBuilder()
    zero = builder.AddNamedSystem("no_torque", ConstantVectorSource(np.zeros(nu)))
    mixer = builder.AddNamedSystem("prior_mixer", PriorMixer_[float](n, nx, nu))
    # The controller's own module stack, with convertible modules (dt is unused: only u_i is read).
    _, stack = _add_modules(builder, modules, 1.0, "control", mixer, [nx, nx, nu], convertible=True)
    # [x; x; 0]: the controller rows read x; the forward model's rows are not used here.
    builder.ExportInput(stack.get_input_port(0), "state")
    builder.ConnectInput("state", stack.get_input_port(1))
    builder.Connect(zero.get_output_port(), stack.get_input_port(2))
    if log_prior is None:
        builder.ExportInput(mixer.GetInputPort("log_prior"), "log_prior")
    else:
        # Finite (no −inf either): the constant source's derivatives must stay defined.
        values = check_finite_array("log_prior", log_prior, (n,))
        prior = builder.AddNamedSystem("log_prior", ConstantVectorSource(values))
        builder.Connect(prior.get_output_port(), mixer.GetInputPort("log_prior"))
    builder.ExportOutput(mixer.GetOutputPort("torque"), "torque")
    builder.ExportOutput(mixer.GetOutputPort("responsibility"), "responsibility")
    diagram = builder.Build()
    diagram.set_name(name)
    return diagram


def pinned_log_prior(num_modules: int, module_index: int, *, others: float = -1e3) -> np.ndarray:
    """log λ̂ that gives module ``module_index`` (1-based) all responsibility: 0 there, ``others``
    (−1e3: λ of e^−1000 ≈ 0, finite so derivatives stay defined) elsewhere."""
    num_modules = check_int("num_modules", num_modules, minimum=1)
    module_index = check_int("module_index", module_index, minimum=1, maximum=num_modules)
    values = np.full(num_modules, float(others))
    values[module_index - 1] = 0.0
    return values


def CheckedLinearize(system, context, *args, **kwargs):
    """Drake's ``Linearize(system, context, ...)``, after checking what pydrake 1.51 would abort on.

    ``Linearize`` ends the whole process (``linear_system.cc:89``) when the context mixes continuous and
    discrete state, which a continuous plant closed by the ticking MOSAIC controller does; this raises
    :class:`~mosaic_drake.core.errors.InvalidParameterError` naming ``system`` instead, pointing at
    :func:`MakeUnsampledMosaicController`. Drake's own refusals (a point that is not an equilibrium, a
    system that does not convert to AutoDiffXd) still come as Drake's ``RuntimeError``.
    """
    continuous = context.num_continuous_states() > 0
    discrete = context.num_discrete_state_groups() > 0 or context.num_abstract_states() > 0
    if continuous and discrete:
        raise InvalidParameterError(
            "system", f"{system.get_name() or type(system).__name__} has both continuous and discrete state "
            "(a continuous plant closed by the ticking controller), which Drake's Linearize cannot take "
            "(pydrake 1.51 ends the process); close the loop with MakeUnsampledMosaicController for analysis.")
    return Linearize(system, context, *args, **kwargs)
