"""One MOSAIC module as one Drake system: its forward model (Eq. 14) and its LQR controller (Eq. 13).

:func:`AddMosaicModule` adds module i to the caller's builder as one named ``Diagram``, ``module_i``,
of Drake's C++ primitives (no Python runs in it during a step), computing:

* the **forward model** ẋ̂_i = c_i + A_i·wrap(m − x_i) + B_i·u at the midpoint m = ½(x_k + x_{k−1})
  of the tick just ended, and its residual r_i = ẋ̂_i − ẋ against the measured derivative
  ẋ = (x_k − x_{k−1})/dt, the mean of ẋ over that tick (‖r_i‖² is the prediction error of Eqs. 2, 7);
* the **controller** u_i = −K_i·wrap(x − x_i), with K_i from Drake's ``LinearQuadraticRegulator`` after
  Appendix 2's sign trick (:func:`~mosaic_drake.core.modules.synthesize_controller`).

The module has one input, ``inputs`` = [x_k; x_{k−1}; u_{k−1}] (observing: [x_k; x_{k−1}]), and one
output, ``prediction`` = [r_i; u_i], all the mixer needs of it. In ``"control"`` mode (closing the loop
around a plant) the controller reads x_k and the forward model predicts with the torque that acted over
the tick, u_{k−1} (the mixer's held output; the noise is in the measurement, not the prediction); one
chain of three primitives computes both. In ``"observe"`` mode (replaying someone else's movement, Eqs. 5–6)
the controller reads x_{k−1}, so u_i is what module i would have applied over the tick, and the forward
model predicts with that, its OWN controller's torque.

wrap(x − x_i), with the angles in (−π, π] (the package's convention, :func:`~mosaic_drake.core.modules.wrap_angles`), comes from a ``WrapToSystem``. That
system wraps into half-open intervals [low, high), so each chain wraps the *negated* state:
w = wrap into [−x_i − π, −x_i + π) of −x, and then wrap(x − x_i) = −w − x_i lies in (−π, π]; the sign is
folded into the following ``AffineSystem``. (The boundary matters: the paper's start θ2 = 0 lies exactly
on it for the modules with θ2 = π.)
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pydrake.math as drake_math
from pydrake.systems.framework import Diagram, DiagramBuilder, InputPort, LeafSystem, LeafSystem_, OutputPort
from pydrake.systems.primitives import AffineSystem, Multiplexer, Saturation, WrapToSystem
from pydrake.systems.scalar_conversion import TemplateSystem

from ..core.errors import InvalidParameterError, check_positive
from ..core.modules import SATURATION, Module, check_modules, hysteresis_branch

MODES = ("control", "observe")


@TemplateSystem.define("WrapAngles_")
def WrapAngles_(T):

    class Impl(LeafSystem_[T]):
        """Drake's ``WrapToSystem`` as a scalar-convertible system: entry i of the input wrapped into
        [low_i, high_i), the others passed through, by the formula of Drake's ``math::wrap_to``
        (u − (high − low)·floor((u − low)/(high − low)), so a ``float`` instance gives the very bits
        ``WrapToSystem`` gives). Its derivative is 1 away from the jumps.

        .. pydrake_system::

            name: WrapAngles
            input_ports:
            - u0
            output_ports:
            - y0
        """

        def _construct(self, size: int, intervals=(), converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.size = int(size)
            self.intervals = tuple((int(i), float(low), float(high)) for i, low, high in intervals)
            self._input = self.DeclareVectorInputPort("u0", self.size)
            self.DeclareVectorOutputPort("y0", self.size, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.size, other.intervals, converter=converter)

        def _calc(self, context, output):
            y = self._input.Eval(context).copy()
            for i, low, high in self.intervals:
                span = high - low
                y[i] = y[i] - span * drake_math.floor((y[i] - low) / span)
            output.SetFromVector(y)

    return Impl



class HysteresisWrap(LeafSystem):
    """The ``"hysteresis"`` wrap of a module's negated differences (:data:`~mosaic_drake.core.modules.WRAPS`):
    entry e = (index, x_ij) of the input, −m_j, leaves as −m_j + 2π·k_e, where k_e is the branch of
    s = m_j − x_ij (:func:`~mosaic_drake.core.modules.hysteresis_branch`), so that the chain's deviation
    is s − 2π·k_e; the other entries pass through. The branches are discrete state (NaN before the first
    tick), moved once per tick, and the output computes this tick's from the input, so the output and
    the next tick's state agree.

    .. pydrake_system::

        name: HysteresisWrap
        input_ports:
        - u0
        output_ports:
        - y0
    """

    def __init__(self, size: int, entries, dt: float):
        LeafSystem.__init__(self)
        self._index = np.array([int(i) for i, _ in entries], dtype=np.intp)
        self._x = np.array([float(v) for _, v in entries])
        self._input = self.DeclareVectorInputPort("u0", int(size))
        self._branch = self.DeclareDiscreteState(np.full(len(self._index), np.nan))
        self.DeclareVectorOutputPort("y0", int(size), self._calc, prerequisites_of_calc={
            self.input_port_ticket(self._input.get_index()), self.xd_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(dt, 0.0, self._update)

    def _branches(self, context):
        w = self._input.Eval(context)
        return w, hysteresis_branch(-w[self._index] - self._x, context.get_discrete_state(self._branch).value())

    def _calc(self, context, output):
        w, turns = self._branches(context)
        y = np.array(w, copy=True)
        y[self._index] = w[self._index] + 2.0 * np.pi * turns
        output.SetFromVector(y)

    def _update(self, context, discrete_state):
        discrete_state.set_value(self._branch, self._branches(context)[1])


def _static_affine(D: np.ndarray, y0: np.ndarray) -> AffineSystem:
    """y = D·u + y0, a stateless ``AffineSystem``."""
    rows, cols = D.shape
    return AffineSystem(
        np.zeros((0, 0)), np.zeros((0, cols)), np.zeros(0), np.zeros((rows, 0)), D, y0
    )


def _prepare(nx: int, nu: int, with_state: bool) -> np.ndarray:
    """[a; b; u] ↦ [−½(a + b); (−a;) a; b; u]: the negated midpoint (and state) to wrap, and the rest."""
    eye = np.eye(nx)
    rows = (4 if with_state else 3) * nx + nu
    prepare = np.zeros((rows, 2 * nx + nu))
    prepare[:nx, :nx] = -0.5 * eye
    prepare[:nx, nx:2 * nx] = -0.5 * eye
    if with_state:
        prepare[nx:2 * nx, :nx] = -eye
    prepare[rows - (2 * nx + nu):, :] = np.eye(2 * nx + nu)
    return prepare


def _forward_model_rows(module: Module, dt: float, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """r_i = c_i + A_i·(−w_m − x_i) + B_i·u − (a − b)/dt as rows over [w_m; …; a; b; u], with w_m the
    wrapped −½(a + b)."""
    nx, nu = module.num_states, module.num_inputs
    D = np.zeros((nx, columns))
    D[:, :nx] = -module.A
    D[:, columns - (2 * nx + nu):columns - (nx + nu)] = -np.eye(nx) / dt
    D[:, columns - (nx + nu):columns - nu] = np.eye(nx) / dt
    D[:, columns - nu:] = module.B
    return D, module.c - module.A @ module.x


def _add_chain(builder: DiagramBuilder, module: Module, dt: float, with_state: bool, convertible: bool = False):
    """[a; b; u] → negate → wrap → affine: [r_i; u_i] (``with_state``, u_i = K_i·(w_a + x_i)) or r_i.

    Returns (the chain's input port, its output port).
    """
    nx, nu = module.num_states, module.num_inputs
    prepare = _prepare(nx, nu, with_state)
    negate = builder.AddNamedSystem("negate", _static_affine(prepare, np.zeros(len(prepare))))
    blocks = (0, nx) if with_state else (0,)
    wrap = builder.AddNamedSystem(
        "wrap_angles", _negated_wrap(module, len(prepare), dt, blocks=blocks, convertible=convertible))
    wrap = _add_saturation(builder, module, wrap, len(prepare), blocks, "saturate_angles")
    D, y0 = _forward_model_rows(module, dt, len(prepare))
    name = "forward_model"
    if with_state:  # the controller's rows
        D_u = np.zeros((nu, len(prepare)))
        D_u[:, nx:2 * nx] = module.K
        D, y0 = np.vstack([D, D_u]), np.concatenate([y0, module.K @ module.x])
        name = "forward_model_and_controller"
    out = builder.AddNamedSystem(name, _static_affine(D, y0))
    builder.Connect(negate.get_output_port(), wrap.get_input_port())
    builder.Connect(wrap.get_output_port(), out.get_input_port())
    return negate.get_input_port(), out.get_output_port()


class _Chained:
    """Two systems in series seen as one: the first's input port, the second's output port."""

    def __init__(self, first, second):
        self._first, self._second = first, second

    def get_input_port(self):
        return self._first.get_input_port()

    def get_output_port(self):
        return self._second.get_output_port()


def _add_saturation(builder: DiagramBuilder, module: Module, wrap, size: int, blocks, name: str):
    """Under the ``"saturated"`` wrap, a Drake ``Saturation`` after ``wrap`` holding each wrapped −x
    within [−x_i[j] − b, −x_i[j] + b] (so wrap(x − x_i) within ±b, b = SATURATION); ``wrap`` itself
    otherwise. Returns what to connect as the wrap."""
    if module.wrap != "saturated":
        return wrap
    low, high = np.full(size, -np.inf), np.full(size, np.inf)
    for b in blocks:
        for j in module.angle_indices:
            low[b + j], high[b + j] = -module.x[j] - SATURATION, -module.x[j] + SATURATION
    saturation = builder.AddNamedSystem(name, Saturation(low, high))
    builder.Connect(wrap.get_output_port(), saturation.get_input_port())
    return _Chained(wrap, saturation)


def _add_observing(builder: DiagramBuilder, module: Module, dt: float, convertible: bool = False):
    """[a; b] ↦ [r_i; u_i] with u_i = μ_i(b) = K_i·(w_b + x_i), the module's own torque (Eqs. 5–6)."""
    nx, nu = module.num_states, module.num_inputs
    select = np.zeros((nx, 2 * nx))
    select[:, nx:] = -np.eye(nx)  # −b
    negate = builder.AddNamedSystem("controller_negate_state", _static_affine(select, np.zeros(nx)))
    wrap = builder.AddNamedSystem("controller_wrap_angles", _negated_wrap(module, nx, dt, convertible=convertible))
    wrap = _add_saturation(builder, module, wrap, nx, (0,), "controller_saturate_angles")
    gain = builder.AddNamedSystem("controller", _static_affine(module.K, module.K @ module.x))
    stack = builder.AddNamedSystem("forward_model_inputs", Multiplexer([2 * nx, nu]))
    model_in, residual = _add_chain(builder, module, dt, with_state=False, convertible=convertible)
    both = builder.AddNamedSystem("residual_and_torque", Multiplexer([nx, nu]))
    builder.Connect(negate.get_output_port(), wrap.get_input_port())
    builder.Connect(wrap.get_output_port(), gain.get_input_port())
    builder.Connect(gain.get_output_port(), stack.get_input_port(1))
    builder.Connect(stack.get_output_port(), model_in)
    builder.Connect(residual, both.get_input_port(0))
    builder.Connect(gain.get_output_port(), both.get_input_port(1))
    return (negate.get_input_port(), stack.get_input_port(0)), both.get_output_port()


@dataclass(frozen=True)
class MosaicModule:
    """Module i as :func:`AddMosaicModule` added it: one ``Diagram`` named ``module_i``.

    Attributes:
        module: the module record.
        system: the ``module_i`` diagram.
        inputs: input port [x_k; x_{k−1}; u_{k−1}] (control) or [x_k; x_{k−1}] (observe).
        prediction: output port [r_i; u_i] (nx + nu): the forward model's residual r_i = ẋ̂_i − ẋ and
            the controller's torque u_i.
    """

    module: Module
    system: Diagram
    inputs: InputPort
    prediction: OutputPort


def MakeMosaicModule(module: Module, *, dt: float, mode: str = "control", convertible: bool = False) -> Diagram:
    """Module i's forward model and controller as one ``Diagram`` named ``module_i``.

    ``convertible=True`` builds the same chain with :data:`WrapAngles_` in place of Drake's
    ``WrapToSystem`` (which has no scalar conversion): the module then converts to AutoDiffXd and
    Expression (``Linearize``, ``Clone``) and computes the same bits in ``float``, at the cost of a
    Python call per evaluation.

    .. pydrake_system::

        name: module_i
        input_ports:
        - inputs
        output_ports:
        - prediction
    """
    if not isinstance(module, Module):
        raise InvalidParameterError("module", f"module must be a Module record, got {type(module).__name__}.")
    dt = check_positive("dt", dt)
    if mode not in MODES:
        raise InvalidParameterError("mode", f"mode must be one of {', '.join(MODES)}, got {mode!r}.")
    builder = DiagramBuilder()
    if mode == "control":
        chain_in, prediction = _add_chain(builder, module, dt, with_state=True, convertible=convertible)
        builder.ExportInput(chain_in, "inputs")
    else:  # Eq. 5: the module's own torque over the tick just ended, μ_i(x_{k−1}); Eq. 6 predicts with it
        (control_in, model_in), prediction = _add_observing(builder, module, dt, convertible=convertible)
        builder.ExportInput(control_in, "inputs")
        builder.ConnectInput("inputs", model_in)
    builder.ExportOutput(prediction, "prediction")
    diagram = builder.Build()
    diagram.set_name(f"module_{module.index}")
    return diagram


def AddMosaicModule(
    builder: DiagramBuilder, module: Module, *, dt: float, mode: str = "control", convertible: bool = False
) -> MosaicModule:
    """Adds module i (:func:`MakeMosaicModule`) to ``builder`` as ``module_i``; returns its ports."""
    if not isinstance(builder, DiagramBuilder):
        raise InvalidParameterError("builder", f"builder must be a DiagramBuilder, got {type(builder).__name__}.")
    if isinstance(module, Module) and builder.HasSubsystemNamed(f"module_{module.index}"):
        raise InvalidParameterError(
            "module", f"builder already has a system named 'module_{module.index}'; each module once.")
    system = builder.AddSystem(MakeMosaicModule(module, dt=dt, mode=mode, convertible=convertible))
    return MosaicModule(module=module, system=system, inputs=system.GetInputPort("inputs"),
                        prediction=system.GetOutputPort("prediction"))


def _negated_wrap(module: Module, size: int, dt: float, blocks=(0,), convertible: bool = False):
    """Wraps entry b + j (module's angle j in the block starting at b) of a ``size`` input into
    [−x_i[j] − π, −x_i[j] + π) (a ``WrapToSystem``, or a :data:`WrapAngles_` when ``convertible``); under
    the ``"hysteresis"`` wrap, a :class:`HysteresisWrap` of those entries."""
    if module.wrap == "hysteresis":
        if convertible:
            raise InvalidParameterError("convertible", "the hysteresis wrap's module holds a Python system of "
                                                       "float only; build it with convertible=False.")
        return HysteresisWrap(size, [(b + j, module.x[j]) for b in blocks for j in module.angle_indices], dt)
    intervals = [(b + j, -module.x[j] - np.pi, -module.x[j] + np.pi) for b in blocks for j in module.angle_indices]
    if convertible:
        return WrapAngles_[float](size, intervals)
    wrap = WrapToSystem(size)
    for index, low, high in intervals:
        wrap.set_interval(index, low, high)
    return wrap


def AddMosaicModules(builder: DiagramBuilder, modules, *, dt: float, mode: str = "control",
                     convertible: bool = False) -> tuple:
    """Adds ``module_1`` … ``module_n`` (:func:`AddMosaicModule` each); returns their ports."""
    return tuple(AddMosaicModule(builder, m, dt=dt, mode=mode, convertible=convertible)
                 for m in check_modules(modules))


def _deprecated(name: str):
    def builder_function(builder, modules, *, dt: float = 0.01, **_ignored):
        warnings.warn(f"{name} added all modules' forward models (or controllers) as one block-matrix "
                      "bank; each module is now one system: use AddMosaicModule / AddMosaicModules, which "
                      "this call now does.", DeprecationWarning, stacklevel=2)
        return AddMosaicModules(builder, modules, dt=dt)

    builder_function.__name__ = builder_function.__qualname__ = name
    builder_function.__doc__ = f"Deprecated: adds ``module_1`` … ``module_n`` (see :func:`AddMosaicModules`)."
    return builder_function


#: Names of the former block-matrix banks, kept importable; they add the per-module systems now.
AddForwardModels = _deprecated("AddForwardModels")
AddModuleControllers = _deprecated("AddModuleControllers")
