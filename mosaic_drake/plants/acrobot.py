"""The paper's acrobot (Table 1, Appendix 1) as Drake's ``AcrobotPlant``.

State x = (θ1, θ2, θ̇1, θ̇2): θ1 [rad] is the first link's angle from hanging straight down, θ2 [rad] the
second link's angle relative to the first; the torque u [N·m] acts at joint 2 only.

============  =================  ======  ===========================================
symbol        field              value   meaning
============  =================  ======  ===========================================
m1, m2        ``m1``, ``m2``     1 kg    link masses
l1, l2        ``l1``, ``l2``     1 m     link lengths (l2 only draws the acrobot)
r1, r2        ``lc1``, ``lc2``   0.5 m   joint-to-centre-of-mass distances
I1, I2        ``Ic1``, ``Ic2``   1 kg·m² moments of inertia about each centre of mass
b1, b2        ``b1``, ``b2``     0       joint damping [N·m·s/rad] (the paper has none)
g             ``gravity``        9.81    gravitational acceleration [m/s²]
============  =================  ======  ===========================================

Drake keeps these numbers in the plant's *context*, not in the plant, so every context that holds an
acrobot needs :func:`set_acrobot_parameters` (the experiments do this for you).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.examples import AcrobotGeometry, AcrobotParams, AcrobotPlant
from pydrake.geometry import SceneGraph
from pydrake.symbolic import Evaluate, Jacobian, Variable, cos
from pydrake.systems.framework import Context, DiagramBuilder, LeafSystem

from ..core.errors import SimulationFailedError, check_finite_array, check_positive
from ..core.modules import build_modules
from .base import PlantSpec

#: The acrobot's angle components of x = (θ1, θ2, θ̇1, θ̇2), wrapped to (-π, π] in every difference.
ACROBOT_ANGLE_INDICES = (0, 1)

#: The four equilibria of Fig. 4 (rows): hanging, link 2 up, link 1 up, upright (x4, the goal).
ACROBOT_EQUILIBRIA = np.array(
    [
        [0.0, 0.0, 0.0, 0.0],
        [0.0, np.pi, 0.0, 0.0],
        [np.pi, np.pi, 0.0, 0.0],
        [np.pi, 0.0, 0.0, 0.0],
    ]
)


@dataclass(frozen=True)
class AcrobotParameters:
    """Physical parameters of the acrobot; the defaults are the paper's Table 1 (SI units)."""

    m1: float = 1.0  # kg
    m2: float = 1.0  # kg
    l1: float = 1.0  # m
    l2: float = 1.0  # m, drawn only: the dynamics do not depend on it
    lc1: float = 0.5  # m, r1 in the paper
    lc2: float = 0.5  # m, r2 in the paper
    Ic1: float = 1.0  # kg m^2, about the centre of mass
    Ic2: float = 1.0  # kg m^2, about the centre of mass
    b1: float = 0.0  # N m s / rad
    b2: float = 0.0  # N m s / rad
    gravity: float = 9.81  # m / s^2

    def __post_init__(self):
        for name in ("m1", "m2", "l1", "l2", "lc1", "lc2", "Ic1", "Ic2", "gravity"):
            check_positive(name, getattr(self, name))
        for name in ("b1", "b2"):
            check_positive(name, getattr(self, name), allow_zero=True)


#: Table 1 of the paper.
PAPER_ACROBOT = AcrobotParameters()


def set_acrobot_parameters(
    plant: AcrobotPlant, plant_context: Context, params: AcrobotParameters = PAPER_ACROBOT
) -> None:
    """Writes ``params`` into the acrobot's parameters in ``plant_context``."""
    write_acrobot_params(params, plant.get_mutable_parameters(plant_context))


def write_acrobot_params(params: AcrobotParameters, p) -> None:
    """Copies ``params`` into Drake's ``AcrobotParams`` vector ``p``."""
    p.set_m1(params.m1)
    p.set_m2(params.m2)
    p.set_l1(params.l1)
    p.SetAtIndex(3, params.l2)  # pydrake binds no set_l2; index 3 is l2
    p.set_lc1(params.lc1)
    p.set_lc2(params.lc2)
    p.set_Ic1(params.Ic1)
    p.set_Ic2(params.Ic2)
    p.set_b1(params.b1)
    p.set_b2(params.b2)
    p.set_gravity(params.gravity)


def AddAcrobot(builder: DiagramBuilder, *, name: str = "acrobot") -> AcrobotPlant:
    """Adds Drake's ``AcrobotPlant`` to ``builder`` and returns it.

    Its parameters live in the context: call :func:`set_acrobot_parameters` on the plant's subcontext.
    """
    plant = builder.AddSystem(AcrobotPlant())
    plant.set_name(name)
    return plant


def acrobot_context(params: AcrobotParameters = PAPER_ACROBOT) -> tuple[AcrobotPlant, Context]:
    """A stand-alone ``AcrobotPlant`` and a context that holds ``params``."""
    plant = AcrobotPlant()
    context = plant.CreateDefaultContext()
    set_acrobot_parameters(plant, context, params)
    return plant, context


def acrobot_reward_model(
    operating_point, params: AcrobotParameters = PAPER_ACROBOT
) -> np.ndarray:
    """Q_i of Eq. 20: minus the Hessian of Eq. 19's potential reward at ``operating_point``.

    Eq. 19's state part is r(x) = -½(m1 r1 cos θ1 + m2 l1 cos θ1 + m2 r2 cos(θ1 + θ2)) (no g). Its
    second-order expansion about x_i is r(x_i) + ∇r·δ - ½ δ'Q_i δ, so Q_i = -∇²r(x_i), differentiated
    symbolically here; the velocity rows and columns are zero. At the four equilibria this gives
    Appendix 2's Eqs. A.11–A.14.
    """
    x = check_finite_array("operating_point", operating_point, (4,))
    th1, th2 = Variable("theta1"), Variable("theta2")
    reward = -0.5 * (
        params.m1 * params.lc1 * cos(th1)
        + params.m2 * params.l1 * cos(th1)
        + params.m2 * params.lc2 * cos(th1 + th2)
    )
    angles = np.array([th1, th2])
    gradient = Jacobian(np.array([reward]), angles)[0]
    hessian = Jacobian(gradient, angles)
    q_angles = -Evaluate(hessian, {th1: x[0], th2: x[1]})
    q = np.zeros((4, 4))
    q[:2, :2] = q_angles
    return q


def acrobot_modules(R: float = 0.002, params: AcrobotParameters = PAPER_ACROBOT):
    """The paper's four acrobot modules (Sec. 3.2.1) at torque cost ``R``."""
    plant, context = acrobot_context(params)
    return build_modules(
        plant,
        ACROBOT_EQUILIBRIA,
        [acrobot_reward_model(x, params) for x in ACROBOT_EQUILIBRIA],
        R,
        plant_context=context,
        angle_indices=ACROBOT_ANGLE_INDICES,
    )


def acrobot_derivative(X: np.ndarray, U: np.ndarray, params: AcrobotParameters = PAPER_ACROBOT) -> np.ndarray:
    """ẋ of Appendix 1's Eqs. A.1–A.10 for states X (4, N) and torques U (1, N), trial axis last.

    Elementwise numpy only (the 2×2 mass matrix is inverted in closed form, :func:`acrobot_accelerations`),
    so each trial's result does not depend on the others: the batched engine's derivative. Tested against
    ``AcrobotPlant``.
    """
    a1, a2 = acrobot_accelerations(X[0], X[1], X[2], X[3], U[0], params)
    return np.stack([X[2], X[3], a1, a2])


def acrobot_accelerations(th1, th2, w1, w2, tau, p):
    """(θ̈1, θ̈2) of Eqs. A.1–A.10, elementwise: arrays (numpy) or numbers (the compiled derivative
    :func:`acrobot_rates`). ``p`` has :class:`AcrobotParameters`' fields."""
    c2, s2 = np.cos(th2), np.sin(th2)
    s1, s12 = np.sin(th1), np.sin(th1 + th2)
    I1 = p.Ic1 + p.m1 * p.lc1 * p.lc1
    I2 = p.Ic2 + p.m2 * p.lc2 * p.lc2
    m2l1lc2 = p.m2 * p.l1 * p.lc2
    d11 = I1 + I2 + p.m2 * p.l1 * p.l1 + 2.0 * m2l1lc2 * c2
    d12 = I2 + m2l1lc2 * c2
    d22 = I2
    h1 = -2.0 * m2l1lc2 * s2 * w2 * w1 - m2l1lc2 * s2 * w2 * w2
    h2 = m2l1lc2 * s2 * w1 * w1
    phi1 = (p.m1 * p.lc1 + p.m2 * p.l1) * p.gravity * s1 + p.m2 * p.gravity * p.lc2 * s12
    phi2 = p.m2 * p.gravity * p.lc2 * s12
    # M·q̈ = τ_B − C·q̇ − τ_g − damping, with Drake's sign conventions (AcrobotPlant::DoCalcTimeDerivatives)
    r1 = -h1 - phi1 - p.b1 * w1
    r2 = tau - h2 - phi2 - p.b2 * w2
    det = d11 * d22 - d12 * d12
    a1 = (d22 * r1 - d12 * r2) / det
    a2 = (d11 * r2 - d12 * r1) / det
    return a1, a2


def acrobot_rates(X, U, p, out):
    """:func:`acrobot_derivative` trial by trial into ``out`` (4, N), ``p`` the parameters as a named
    tuple: the compiled path's derivative (:mod:`mosaic_drake.systems.compiled` compiles this source and
    :func:`acrobot_accelerations`'); U is (N,)."""
    for t in range(X.shape[1]):
        a1, a2 = acrobot_accelerations(X[0, t], X[1, t], X[2, t], X[3, t], U[t], p)
        out[0, t] = X[2, t]
        out[1, t] = X[3, t]
        out[2, t] = a1
        out[3, t] = a2


#: How the compiled path computes ẋ: (the loop, the elementwise equations it calls, a function giving
#: the parameters).
acrobot_derivative.compiled = (acrobot_rates, {"acrobot_accelerations": acrobot_accelerations},
                               lambda: PAPER_ACROBOT)


def tip_height(x: np.ndarray, params: AcrobotParameters = PAPER_ACROBOT) -> np.ndarray:
    """Height of link 2's tip above the shoulder [m]: −2 hanging, +2 upright."""
    x = np.asarray(x)
    return -params.l1 * np.cos(x[:, 0]) - params.l2 * np.cos(x[:, 0] + x[:, 1])


def _acrobot_params(params: AcrobotParameters) -> AcrobotParams:
    p = AcrobotParams()
    write_acrobot_params(params, p)
    return p


class FiniteStateGuard(LeafSystem):
    """Passes a state through unchanged, and stops the simulation on one that is not finite.

    .. pydrake_system::

        name: FiniteStateGuard
        input_ports:
        - state
        output_ports:
        - state

    A view puts it between a plant's state and the geometry that draws it: Drake's ``AcrobotGeometry``
    ends the process (``MakeYRotation(): condition 'isfinite(theta)' failed``) on a NaN angle, where
    this raises :class:`~mosaic_drake.core.errors.SimulationFailedError`. Its output depends on its
    input only, so it is computed only when something draws.
    """

    def __init__(self, size: int, what: str = "the state"):
        super().__init__()
        self._what = what
        port = self.DeclareVectorInputPort("state", int(size))
        self.DeclareVectorOutputPort("state", int(size), self._pass, prerequisites_of_calc={port.ticket()})

    def _pass(self, context, output):
        x = self.get_input_port().Eval(context)
        if not np.all(np.isfinite(x)):
            raise SimulationFailedError(
                f"{self._what} is not finite at t = {context.get_time():.2f} s: {np.asarray(x).tolist()} "
                "(refused before it was drawn).")
        output.SetFromVector(x)


def add_acrobot_scene(builder, state_port, prefix, params: AcrobotParameters = PAPER_ACROBOT) -> SceneGraph:
    """Adds a ``SceneGraph`` (``<prefix>_scene_graph``) holding an acrobot that follows ``state_port``
    (Drake's ``AcrobotGeometry``, behind a :class:`FiniteStateGuard` named ``<prefix>_finite_state``);
    a view draws it."""
    scene_graph = builder.AddNamedSystem(f"{prefix}_scene_graph", SceneGraph())
    guard = builder.AddNamedSystem(f"{prefix}_finite_state", FiniteStateGuard(
        state_port.size(), f"The state {prefix} draws"))
    builder.Connect(state_port, guard.get_input_port())
    AcrobotGeometry.AddToBuilder(builder, guard.get_output_port(), _acrobot_params(params), scene_graph)
    return scene_graph


#: The paper's acrobot as a :class:`~mosaic_drake.plants.base.PlantSpec`.
PLANT = PlantSpec(
    name="acrobot",
    add=AddAcrobot,
    configure=lambda plant, context: set_acrobot_parameters(plant, context, PAPER_ACROBOT),
    state_names=("theta1", "theta2", "theta1dot", "theta2dot"),
    state_symbols=("θ1", "θ2", "θ̇1", "θ̇2"),
    angle_indices=ACROBOT_ANGLE_INDICES,
    operating_points=ACROBOT_EQUILIBRIA,
    reward_models=np.array([acrobot_reward_model(x) for x in ACROBOT_EQUILIBRIA]),
    goal=ACROBOT_EQUILIBRIA[3],
    default_initial_state=(np.pi / 6, 0.0, 0.0, 0.0),
    module_names=("hanging", "link 2 up", "link 1 up", "upright"),
    default_R=0.002,
    imitation_start=(np.pi / 12, 0.0, 0.0, 0.0),  # the paper's learner (Sec. 3.3.1)
    teacher_cost=0.001,  # the paper's Fig. 8 teacher
    receptive_field=(0.5, 0.5, 2.0, 2.0),  # [rad, rad, rad/s, rad/s]
    add_scene=add_acrobot_scene,
    height=tip_height,
    top=PAPER_ACROBOT.l1 + PAPER_ACROBOT.l2,
    derivative=acrobot_derivative,
    # The paper's small-R controllers command thousands of N·m on 1 kg links; 1e5 is beyond any of them.
    implausible_input=1e5,
    implausible_state=1e3,  # [rad/s]
)
