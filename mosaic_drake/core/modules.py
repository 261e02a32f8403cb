"""MOSAIC modules as data: a forward model and an LQR controller per operating point (Eqs. 9–17).

:func:`build_modules` takes any Drake ``System`` with continuous state and a vector input, a list of
operating points x_i, one reward model Q_i per point and the torque cost R, and returns one
:class:`Module` record per point:

* the forward model ẋ̂_i = c_i + A_i·wrap(x − x_i) + B_i·u (Eq. 14), with (A_i, B_i) Drake's
  first-order Taylor expansion of the plant at (x_i, u = 0) and c_i = f(x_i, 0), zero at an equilibrium;
* the controller u_i = −K_i·wrap(x − x_i) (Eq. 13), with K_i from Drake's ``LinearQuadraticRegulator``
  after Appendix 2's sign trick (:func:`synthesize_controller`).

``wrap`` maps the angle components of a difference to (−π, π]. The records hold the numbers; the
engines evaluate the model and the controller (:func:`~mosaic_drake.systems.module.AddMosaicModule` as
Drake systems for one trial, :class:`~mosaic_drake.systems.batched.BatchedMosaic` for many at once).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from pydrake.systems.controllers import LinearQuadraticRegulator
from pydrake.systems.framework import (
    Context,
    InputPort,
    InputPortIndex,
    OutputPortSelection,
    PortDataType,
    System,
)
from pydrake.systems.primitives import FirstOrderTaylorApproximation

from .errors import (
    InvalidParameterError,
    MosaicError,
    check_finite_array,
    check_int,
    check_range,
    check_symmetric,
)


class ControllerSynthesisError(MosaicError, ValueError):
    """LQR found no gain for a module (e.g. its (A_i, B_i) is not stabilizable)."""


def wrap_angles(dx: np.ndarray, angle_indices: Sequence[int]) -> np.ndarray:
    """Returns a copy of ``dx`` (last axis = state) with the angle entries wrapped to (−π, π]."""
    out = np.array(dx, dtype=float, copy=True)
    if len(angle_indices):
        idx = list(angle_indices)
        out[..., idx] = np.pi - np.mod(np.pi - out[..., idx], 2.0 * np.pi)
    return out


@dataclass(frozen=True, eq=False)
class Module:
    """One MOSAIC module: the linear forward model and LQR controller about ``x`` (Eqs. 13–17).

    Attributes:
        index: 1-based module number, as in the paper.
        x: operating point x_i, shape (nx,).
        A, B: forward-model matrices, shapes (nx, nx) and (nx, nu).
        c: forward-model offset f(x_i, 0), shape (nx,); zero at an equilibrium.
        Q: the reward model Q_i (Eq. 15) before the sign trick, shape (nx, nx).
        Q_lqr: the positive semi-definite matrix handed to LQR (Appendix 2).
        R: torque cost, shape (nu, nu).
        K: the module's gain after the sign trick, shape (nu, nx).
        S: the Riccati solution P_i of (A, B, Q_lqr, R) (Eq. 16).
        flipped_joints: 1-based joints whose sign was flipped (Appendix 2).
        angle_indices: 0-based state entries wrapped in every difference x − x_i.
        wrap: the :data:`WRAPS` convention that chose them from the plant's angles (``"all"``: as built).
    """

    index: int
    x: np.ndarray
    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    Q: np.ndarray
    Q_lqr: np.ndarray
    R: np.ndarray
    K: np.ndarray
    S: np.ndarray
    flipped_joints: tuple[int, ...]
    angle_indices: tuple[int, ...]
    wrap: str = "all"

    @property
    def num_states(self) -> int:
        return self.A.shape[0]

    @property
    def num_inputs(self) -> int:
        return self.B.shape[1]

    def error(self, x: np.ndarray) -> np.ndarray:
        """wrap(x − x_i) under the module's wrap convention; ``x`` may be a batch (..., nx). (Under
        ``"hysteresis"`` the branch depends on the past: this is the wrap a fresh branch takes.)"""
        d = wrap_angles(np.asarray(x, dtype=float) - self.x, self.angle_indices)
        if self.wrap == "saturated" and len(self.angle_indices):
            d[..., list(self.angle_indices)] = saturate(d[..., list(self.angle_indices)])
        return d

    def to_dict(self) -> dict:
        """A JSON-ready description (1-based ``index`` and ``flipped_joints``)."""
        return {
            "index": self.index,
            "x": self.x.tolist(),
            "A": self.A.tolist(),
            "B": self.B[:, 0].tolist() if self.num_inputs == 1 else self.B.tolist(),
            "c": self.c.tolist(),
            "Q": self.Q.tolist(),
            "Q_lqr": self.Q_lqr.tolist(),
            "R": self.R.tolist(),
            "flipped_joints": list(self.flipped_joints),
            "K": self.K[0].tolist() if self.num_inputs == 1 else self.K.tolist(),
        }


#: Which angles the modules wrap in x − x_i, and how, which the paper leaves open: ``"all"``, every
#: angle the plant declares, into (−π, π] (as built); ``"last"``, only its last one (the acrobot's θ2;
#: for a plant of one angle, the same as ``"all"``); ``"saturated"``, every angle wrapped and then held
#: within ±:data:`SATURATION` (the jump at the antipode, and the kick it gives, bounded);
#: ``"hysteresis"``, every angle on a continuous branch x_j − x_ij − 2πk that each wrapped signal keeps
#: from tick to tick, moving to the branch that wraps it into (−π, π] only when it leaves
#: ±(π + :data:`HYSTERESIS`) (:func:`hysteresis_branch`): no jump at the antipode, and no chatter about it.
WRAPS = ("all", "last", "saturated", "hysteresis")
#: The bound of the ``"saturated"`` wrap [rad].
SATURATION = np.pi / 2
#: How far past the antipode a ``"hysteresis"`` branch follows its signal before it moves [rad].
HYSTERESIS = np.pi / 4


def hysteresis_branch(s, k):
    """The ``"hysteresis"`` wrap's branch after this tick, in turns: ``k`` (the branch before it; NaN:
    none yet) while the unwrapped difference s = x_j − x_ij keeps |s − 2πk| ≤ π + HYSTERESIS, else the
    branch that wraps s into (−π, π] (a NaN s gives a NaN branch). The deviation is s − 2π·branch."""
    s, k = np.asarray(s, dtype=float), np.asarray(k, dtype=float)
    fresh = np.floor((s - wrap_angles(s[..., None], [0])[..., 0]) / (2.0 * np.pi) + 0.5)
    return np.where(np.abs(s - 2.0 * np.pi * k) <= np.pi + HYSTERESIS, k, fresh)


def saturate(d, bound: float = SATURATION):
    """``d`` held within ±bound (a NaN stays NaN): the ``"saturated"`` wrap's step after the wrap."""
    return np.where(d > bound, bound, np.where(d < -bound, -bound, d))


def check_wrap(wrap) -> str:
    """``wrap``, after checking it is one of :data:`WRAPS`."""
    if not isinstance(wrap, str) or wrap not in WRAPS:
        raise InvalidParameterError("wrap", f"wrap must be one of {', '.join(WRAPS)}, got {wrap!r}.")
    return wrap


def wrapped_angles(angle_indices: Sequence[int], wrap: str) -> tuple:
    """The state entries the :data:`WRAPS` convention ``wrap`` wraps, of a plant's ``angle_indices``."""
    check_wrap(wrap)
    return tuple(angle_indices[-1:]) if wrap == "last" else tuple(angle_indices)


def with_wrap(modules, wrap: str) -> tuple:
    """``modules`` (built wrapping every angle, or already under ``wrap``) under the :data:`WRAPS`
    convention ``wrap``: the same modules with only :func:`wrapped_angles` wrapped."""
    modules = check_modules(modules)
    check_wrap(wrap)
    if all(m.wrap == wrap for m in modules):
        return modules
    if any(m.wrap != "all" for m in modules):
        raise InvalidParameterError("wrap", f"modules under wrap {sorted({m.wrap for m in modules})} cannot be "
                                            f"put under {wrap!r}: start from modules that wrap every angle.")
    return tuple(replace(m, angle_indices=wrapped_angles(m.angle_indices, wrap), wrap=wrap) for m in modules)


def check_modules(modules) -> tuple[Module, ...]:
    """Returns ``modules`` as a tuple after checking they are Module records of one size."""
    try:
        modules = tuple(modules)
    except TypeError:
        raise InvalidParameterError("modules", f"modules must be a list of Module records, got {modules!r}.") from None
    if not modules or not all(isinstance(m, Module) for m in modules):
        raise InvalidParameterError(
            "modules", "modules must be a non-empty list of Module records (see build_modules)."
        )
    shapes = {(m.num_states, m.num_inputs) for m in modules}
    if len(shapes) != 1:
        raise InvalidParameterError(
            "modules", f"modules must share one state and input size, got {sorted(shapes)}."
        )
    return modules


#: The range of cost entries handed to Drake's LQR: beyond it the Riccati solve loses every digit, and
#: near 1e308 Drake's own symmetry check overflows and aborts the process.
COST_RANGE = (1e-12, 1e12)


def check_cost(name: str, value) -> float:
    """A scalar torque cost R within :data:`COST_RANGE`."""
    return check_range(name, value, *COST_RANGE)


def _as_cost_matrix(R, num_inputs: int) -> np.ndarray:
    R = check_finite_array("R", R)
    R = check_finite_array("R", np.atleast_2d(R), (num_inputs, num_inputs))
    check_symmetric("R", R)
    if np.min(np.linalg.eigvalsh(R)) <= 0.0:
        raise InvalidParameterError("R", f"R must be positive definite (R > 0), got {R.tolist()!r}.")
    low, high = COST_RANGE
    if np.max(np.abs(R)) > high or np.min(np.abs(np.diag(R))) < low:
        raise InvalidParameterError(
            "R", f"R must lie in [{low:g}, {high:g}] (its diagonal), got {R.tolist()!r}.")
    return R


def _named(parameter: str, check, *args):
    """``check(*args)``, its refusal naming ``parameter`` (its message keeps the module's label)."""
    try:
        return check(*args)
    except InvalidParameterError as exc:
        raise InvalidParameterError(parameter, str(exc)) from None


def synthesize_controller(
    A, B, Q, R, *, num_positions: int | None = None, module: str = "module", q_name: str = "Q"
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, ...]]:
    """Appendix 2's LQR synthesis with the sign trick; returns (K, S, Q_lqr, flipped_joints).

    For every joint j (a position coordinate, j < num_positions) whose diagonal entry Q[j, j] is
    negative, that entry is negated; LQR is solved on (A, B, Q̃, R) by Drake's
    ``LinearQuadraticRegulator`` (Eqs. 16–17); then the gain's angle and velocity entries of the flipped
    joints are negated. The result destabilizes ("pumps") the flipped joints and stabilizes the rest.

    Shapes, symmetry, R > 0 and Q̃ ⪰ 0 are checked here, because Drake's LQR aborts the process on
    wrong shapes and returns a gain for an indefinite Q̃ without complaint.

    Raises:
        InvalidParameterError: a wrongly shaped, non-finite, asymmetric or indefinite matrix.
        ControllerSynthesisError: LQR failed (e.g. (A, B) not stabilizable).
    """
    A = _named("A", check_finite_array, f"A ({module})", A)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise InvalidParameterError("A", f"A ({module}) must be a square matrix, got shape {A.shape}.")
    nx = A.shape[0]
    B = _named("B", check_finite_array, f"B ({module})", B)
    if B.ndim == 1:
        B = B.reshape(nx, 1) if B.shape[0] == nx else B
    if B.ndim != 2 or B.shape[0] != nx or B.shape[1] == 0:
        raise InvalidParameterError("B", f"B ({module}) must have shape ({nx}, nu), got {B.shape}.")
    nu = B.shape[1]
    Q = _named(q_name, check_finite_array, f"{q_name} ({module})", Q, (nx, nx))
    _named(q_name, check_symmetric, f"{q_name} ({module})", Q)
    if np.max(np.abs(Q)) > COST_RANGE[1]:
        raise InvalidParameterError(
            q_name, f"{q_name} ({module}) entries must be at most {COST_RANGE[1]:g} in size, got {Q.tolist()!r}.")
    R = _as_cost_matrix(R, nu)
    nq = nx // 2 if num_positions is None else check_int(
        "num_positions", num_positions, minimum=0, maximum=nx // 2)
    flipped = tuple(j for j in range(nq) if Q[j, j] < 0.0)
    Q_lqr = Q.copy()
    for j in flipped:
        Q_lqr[j, j] = -Q_lqr[j, j]
    min_eig = float(np.min(np.linalg.eigvalsh(Q_lqr)))
    if min_eig < -1e-9 * max(1.0, float(np.max(np.abs(Q_lqr)))):
        raise InvalidParameterError(
            q_name,
            f"{q_name} ({module}) stays indefinite after the sign trick (smallest eigenvalue "
            f"{min_eig:.3g}); LQR needs a positive semi-definite Q, got {Q_lqr.tolist()!r}.",
        )
    try:
        # Exactly symmetric copies: Drake asserts symmetry to an absolute 1e-10 and aborts otherwise.
        K, S = LinearQuadraticRegulator(A, B, 0.5 * Q_lqr + 0.5 * Q_lqr.T, 0.5 * R + 0.5 * R.T)
    except RuntimeError as exc:
        raise ControllerSynthesisError(f"LQR failed for {module}: {exc}") from exc
    K = np.array(K)
    for j in flipped:
        K[:, j] = -K[:, j]
        K[:, j + nq] = -K[:, j + nq]
    return K, np.array(S), Q_lqr, tuple(j + 1 for j in flipped)


def plant_label(plant: System) -> str:
    """How messages name ``plant``: its name quoted, or its type when it has none."""
    name = plant.get_name()
    return repr(name) if name else f"<unnamed {type(plant).__name__}>"


def _check_plant(plant: System, input_port) -> tuple[int, int, int]:
    """(nx, the input port's index, nu) of ``plant``; ``input_port``: an index, an ``InputPort`` of
    ``plant``, or None (a ``MultibodyPlant``'s actuation input, any other system's port 0)."""
    if not isinstance(plant, System):
        raise InvalidParameterError("plant", f"plant must be a Drake System, got {type(plant).__name__}.")
    label = plant_label(plant)
    nx = plant.num_continuous_states()
    if nx == 0:
        raise InvalidParameterError(
            "plant", f"plant {label} must have continuous state; it has none (a MultibodyPlant needs "
            "time_step=0).")
    if isinstance(input_port, InputPort):
        if input_port.get_system() is not plant:
            raise InvalidParameterError(
                "input_port", f"input_port {input_port.get_name()!r} belongs to "
                f"{plant_label(input_port.get_system())}, not to plant {label}.")
        index = int(input_port.get_index())
    elif input_port is None:
        actuation = getattr(plant, "get_actuation_input_port", None)  # a MultibodyPlant
        index = int(actuation().get_index()) if actuation is not None else 0
    else:
        index = check_int("input_port", input_port, minimum=0)
    if plant.num_input_ports() <= index:
        raise InvalidParameterError(
            "plant", f"plant {label} must have a vector input port (index {index}); it has "
            f"{plant.num_input_ports()} input ports.")
    port = plant.get_input_port(index)
    if port.get_data_type() != PortDataType.kVectorValued or port.size() == 0:
        raise InvalidParameterError(
            "input_port", f"plant {label}'s input port {index} ({port.get_name()!r}) is not a vector input; "
            "give input_port= the port that carries u (a MultibodyPlant's get_actuation_input_port()).")
    return nx, index, port.size()


def _taylor(plant: System, context: Context, index: int, label: str):
    """Drake's first-order Taylor expansion, refused in plain words for a plant without AutoDiff."""
    try:
        return FirstOrderTaylorApproximation(plant, context, InputPortIndex(index), OutputPortSelection.kNoOutput)
    except RuntimeError as exc:
        if "scalar conversion" not in str(exc) and plant.ToAutoDiffXdMaybe() is not None:
            raise
        raise InvalidParameterError(
            "plant", f"plant {label} cannot be linearized: it does not support Drake's AutoDiffXd scalar "
            f"type, which the modules' A_i and B_i are computed with. Write it as a TemplateSystem (Python) "
            f"or a C++ system with scalar conversion, or use a Drake plant. (Drake: {exc})") from None


def build_modules(
    plant: System,
    operating_points,
    reward_models,
    R,
    *,
    plant_context=None,
    angle_indices: Sequence[int] = (),
    num_positions: int | None = None,
    input_port=None,
    input_port_index: int | None = None,
) -> list[Module]:
    """Builds one :class:`Module` per operating point of ``plant`` (Eqs. 13–17, Appendix 2).

    Args:
        plant: a Drake ``System`` with continuous state x (nx) and a vector input u (nu).
        operating_points: x_i, shape (n, nx).
        reward_models: Q_i, shape (n, nx, nx), symmetric (indefinite is fine: see the sign trick).
        R: torque cost, a positive scalar or an (nu, nu) positive-definite matrix.
        plant_context: a context of ``plant`` holding its parameters (default: a new default one).
        angle_indices: the state entries that are angles, wrapped in x − x_i.
        num_positions: how many leading state entries are joint positions (default nx // 2); their
            velocities are the next ``num_positions`` entries.
        input_port: the input port that carries u: an ``InputPort`` of ``plant`` or its index; None
            (default): a ``MultibodyPlant``'s actuation input port, any other system's port 0.
        input_port_index: the same as an index (kept for older callers); give one of the two.

    Raises:
        InvalidParameterError: bad shapes, NaN, R <= 0, an indefinite Q̃, a plant with no vector input
            port, a plant that does not convert to AutoDiffXd (``plant``).
        ControllerSynthesisError: LQR failed for some module.
    """
    if input_port_index is not None:
        if input_port is not None:
            raise InvalidParameterError("input_port", "give input_port or input_port_index, not both.")
        input_port = check_int("input_port_index", input_port_index, minimum=0)
    nx, index, nu = _check_plant(plant, input_port)
    label = plant_label(plant)
    points = check_finite_array("operating_points", operating_points)
    if points.ndim != 2 or points.shape[1] != nx or points.shape[0] == 0:
        raise InvalidParameterError(
            "operating_points",
            f"operating_points must have shape (n, {nx}) with n >= 1, got shape {points.shape}.",
        )
    n = points.shape[0]
    Qs = check_finite_array("reward_models", reward_models, (n, nx, nx))
    R = _as_cost_matrix(R, nu)
    try:
        angles = tuple(check_int("angle_indices", i, minimum=0, maximum=nx - 1) for i in angle_indices)
    except (InvalidParameterError, TypeError):
        raise InvalidParameterError(
            "angle_indices", f"angle_indices must be state indices in [0, {nx}), got {angle_indices!r}."
        ) from None
    base = plant.CreateDefaultContext() if plant_context is None else plant_context
    if not isinstance(base, Context):
        raise InvalidParameterError(
            "plant_context", f"plant_context must be a Drake Context, got {type(base).__name__}.")
    try:
        plant.ValidateContext(base)
    except RuntimeError:
        raise InvalidParameterError(
            "plant_context", f"plant_context must be a context of plant {label}.") from None
    modules = []
    for i in range(n):
        context = base.Clone()
        context.SetContinuousState(points[i])
        plant.get_input_port(index).FixValue(context, np.zeros(nu))
        taylor = _taylor(plant, context, index, label)
        c = np.array(plant.EvalTimeDerivatives(context).CopyToVector())
        name = f"module {i + 1} (x = {points[i].tolist()})"
        K, S, Q_lqr, flipped = synthesize_controller(
            taylor.A(), taylor.B(), Qs[i], R, num_positions=num_positions, module=name,
            q_name=f"reward_models[{i}]",
        )
        modules.append(
            Module(
                index=i + 1,
                x=points[i].copy(),
                A=np.array(taylor.A()),
                B=np.array(taylor.B()),
                c=c,
                Q=Qs[i].copy(),
                Q_lqr=Q_lqr,
                R=R.copy(),
                K=K,
                S=S,
                flipped_joints=flipped,
                angle_indices=angles,
            )
        )
    return modules
