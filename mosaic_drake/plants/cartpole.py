"""A third plant: Drake's multibody cart-pole swung up and balanced by two MOSAIC modules.

The plant is a continuous (``time_step = 0``) ``MultibodyPlant`` parsed from Drake's
``drake/examples/multibody/cart_pole/cart_pole.sdf``, wrapped in a small ``Diagram`` that exports only
the cart force (input port 0) and the state (output port 0), so the library's generic wiring
``plant.get_input_port()`` / ``plant.get_output_port()`` works as it does for ``AcrobotPlant``.

State x = (x, θ, ẋ, θ̇) [m, rad, m/s, rad/s], the ``MultibodyPlant``'s own order (positions
``CartSlider_x``, ``PolePin_q``, then velocities). θ = 0 hangs straight down: the SDF puts the pole's
point mass 0.5 m *below* the pin at q = 0, and the pin's axis is −y, so the pole's centre of mass is at
(x + L sin θ, −L cos θ) and θ = π is upright. Only θ is an angle (wrapped); the cart position is not.
Input: the force F [N] on the cart along +x (the SDF's only actuator, on ``CartSlider``).

Parameters, read from the parsed SDF (:func:`cartpole_parameters`) when first used; nothing is parsed
at import (Drake's parser needs a working directory, and importing the package must not):

=========  ========  ==========================================================
symbol     value     meaning
=========  ========  ==========================================================
M          10 kg     cart mass
m          1 kg      pole mass (a point mass at the pole's end)
L          0.5 m     pin to the pole's centre of mass
I          1e-20     pole's moment of inertia about its centre of mass [kg·m²]
b_x, b_θ   0         joint damping of ``CartSlider`` / ``PolePin``
g          9.81      gravity [m/s²]
=========  ========  ==========================================================

The spec's reward models (made at import) take m·L from the SDF's values as declared here
(:data:`CARTPOLE_POLE_MASS`, :data:`CARTPOLE_POLE_COM`); the first parse checks the SDF against them and
refuses a model that differs.

Modules: pole down (x_1 = 0) and pole up (x_2 = (0, π, 0, 0)), both equilibria. The reward
has the shape of the paper's Eq. 19: r(θ) = −½·m·L·cos θ (½·m·height of the pole's centre of mass, no
g), so Q_θθ = −∂²r/∂θ² = −½·m·L·cos θ_i = ∓0.25 at the two points; the down module's negative entry is
flipped by Appendix 2's sign trick (a pumping controller), the up module balances. A small cart-position
weight q_x (ours; the paper has no cart) keeps the cart near x = 0 in both modules; velocities are free.
Note: LQR gains are unchanged when Q and R are scaled together, so (R, q_x) here with Q_θθ = ∓0.25 equal
(2R, 2q_x) with a reward of −m·L·cos θ (Q_θθ = ∓0.5).
"""

import functools
from dataclasses import dataclass
from typing import Optional

import numpy as np
from pydrake.common import FindResourceOrThrow
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder

from ..core.errors import MosaicError
from ..core.modules import build_modules
from .base import PlantSpec

#: Drake's cart-pole model (a resource path for ``FindResourceOrThrow``).
CARTPOLE_SDF = "drake/examples/multibody/cart_pole/cart_pole.sdf"

#: State entries that are angles: θ only (the cart position is not wrapped).
CARTPOLE_ANGLE_INDICES = (1,)
CARTPOLE_STATE_NAMES = ("x", "theta", "xdot", "thetadot")

#: Pole down (hanging, pumping module) and pole up (the goal, balancing module).
CARTPOLE_OPERATING_POINTS = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, np.pi, 0.0, 0.0]])
CARTPOLE_GOAL = CARTPOLE_OPERATING_POINTS[1]

#: Defaults, chosen from a grid over (R, q_x) on noisy runs from rest: torque cost R [1/N²] and
#: cart-position weight q_x [1/m²].
CARTPOLE_DEFAULT_R = 5e-5
CARTPOLE_DEFAULT_QX = 0.005
CARTPOLE_DEFAULT_INITIAL_STATE = (0.0, 0.0, 0.0, 0.0)  # at rest, hanging: the noise starts the swing

#: The swing-up region (our choice): |wrap(θ − π)| < 0.3 rad and |ẋ|, |θ̇| < 1.5 (m/s, rad/s); the cart's
#: position does not count (the track is unbounded and the cart travels metres during a swing).
CARTPOLE_SUCCESS_POSITION_INDICES = (1,)


#: The pole's mass [kg] and the pin-to-centre-of-mass distance [m] of Drake's SDF, for the spec's reward
#: models; :func:`cartpole_parameters` checks the parsed model against them.
CARTPOLE_POLE_MASS = 1.0
CARTPOLE_POLE_COM = 0.5


def _parse_cartpole() -> MultibodyPlant:
    plant = MultibodyPlant(time_step=0.0)
    Parser(plant).AddModels(FindResourceOrThrow(CARTPOLE_SDF))
    plant.Finalize()
    return plant


@dataclass(frozen=True)
class CartPoleParameters:
    """The cart-pole's physical parameters (SI units), as parsed from the SDF."""

    M: float  # cart mass [kg]
    m: float  # pole mass [kg]
    L: float  # pin to the pole's centre of mass [m]
    I: float  # pole's moment of inertia about its centre of mass, about the pin axis [kg·m²]
    b_x: float  # CartSlider damping [N·s/m]
    b_theta: float  # PolePin damping [N·m·s/rad]
    g: float  # gravity magnitude [m/s²]


def _layout(holds: bool, problem: str) -> None:
    if not holds:
        raise MosaicError(f"{CARTPOLE_SDF}: {problem}; the cart-pole's closed-form dynamics assume a cart "
                          "along world x, a pin at its origin about ±y and the pole's centre of mass below it.")


@functools.lru_cache(maxsize=1)
def cartpole_parameters() -> CartPoleParameters:
    """Reads M, m, L, I, damping and g from the parsed SDF (once; cached).

    L is the distance from the pin to the pole's centre of mass, computed from the joint's frame on the
    pole; the code checks the layout the closed-form dynamics assume: a prismatic cart along world x,
    the pin at the cart's origin with its axis along ±y, and the pole's centre of mass straight below
    the pin at θ = 0.
    """
    plant = _parse_cartpole()
    cart, pole = plant.GetBodyByName("Cart"), plant.GetBodyByName("Pole")
    slider, pin = plant.GetJointByName("CartSlider"), plant.GetJointByName("PolePin")
    axis = np.asarray(pin.revolute_axis())
    _layout(np.allclose(slider.translation_axis(), [1.0, 0.0, 0.0]),
            f"CartSlider moves along {slider.translation_axis()}, not world x")
    _layout(np.allclose(np.abs(axis), [0.0, 1.0, 0.0]), f"PolePin turns about {axis}, not ±y")
    _layout(np.allclose(pin.frame_on_parent().GetFixedPoseInBodyFrame().GetAsMatrix4(), np.eye(4)),
            "PolePin is not at the cart's origin")
    # The pole's centre of mass in the pin's child frame, at θ = 0.
    X_PinPole = pin.frame_on_child().GetFixedPoseInBodyFrame().inverse()
    p_com = X_PinPole.multiply(pole.default_com())
    _layout(abs(p_com[0]) < 1e-15 and abs(p_com[1]) < 1e-15 and p_com[2] < 0.0,
            f"the pole's centre of mass is at {p_com} from the pin at θ = 0, not straight below it")
    L = float(-p_com[2])
    # Rotational inertia of the pole about its centre of mass, about the pin axis.
    I_Bo = pole.default_rotational_inertia().CopyToFullMatrix3()
    c = np.asarray(pole.default_com())
    m = float(pole.default_mass())
    I_com = I_Bo - m * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    gravity = np.asarray(plant.gravity_field().gravity_vector())
    _layout(np.allclose(gravity[:2], 0.0) and gravity[2] < 0.0, f"gravity is {gravity}, not along −z")
    if not (np.isclose(m, CARTPOLE_POLE_MASS, rtol=1e-12) and np.isclose(L, CARTPOLE_POLE_COM, rtol=1e-12)):
        raise MosaicError(
            f"{CARTPOLE_SDF} has a pole of m = {m:g} kg at L = {L:g} m; the cart-pole's reward models "
            f"assume m = {CARTPOLE_POLE_MASS:g} kg and L = {CARTPOLE_POLE_COM:g} m (CARTPOLE_POLE_MASS, "
            "CARTPOLE_POLE_COM).")
    return CartPoleParameters(
        M=float(cart.default_mass()),
        m=m,
        L=L,
        I=float(axis @ I_com @ axis),
        b_x=float(slider.default_damping()),
        b_theta=float(pin.default_damping()),
        g=float(-gravity[2]),
    )


def MakeCartPole(name: str = "cartpole") -> Diagram:
    """A ``Diagram`` around the continuous ``MultibodyPlant``: input 0 = force [N], output 0 = state.

    .. pydrake_system::

        name: cartpole
        input_ports:
        - force
        output_ports:
        - state
    """
    cartpole_parameters()  # the model the reward models assume (parsed and checked once)
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("plant", MultibodyPlant(time_step=0.0))
    Parser(plant).AddModels(FindResourceOrThrow(CARTPOLE_SDF))
    plant.Finalize()
    builder.ExportInput(plant.get_actuation_input_port(), "force")
    builder.ExportOutput(plant.get_state_output_port(), "state")
    diagram = builder.Build()
    diagram.set_name(name)
    return diagram


def AddCartPole(builder: DiagramBuilder, *, name: str = "cartpole") -> Diagram:
    """Adds the cart-pole (see :func:`MakeCartPole`) to ``builder`` and returns it."""
    return builder.AddSystem(MakeCartPole(name))


def cartpole_reward_model(x, q_x: float = CARTPOLE_DEFAULT_QX,
                          params: Optional[CartPoleParameters] = None) -> np.ndarray:
    """Q = −∇²r at x for r = −½·m·L·cos θ − ½·q_x·x² (Eq. 19's shape plus our cart weight).

    Q = diag(q_x, −½·m·L·cos θ, 0, 0): ∓0.25 for θ at the bottom / top; velocities free.
    """
    p = cartpole_parameters() if params is None else params
    return _reward_model(x, q_x, p.m * p.L)


def _reward_model(x, q_x: float, mL: float) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    return np.diag([float(q_x), -0.5 * mL * np.cos(x[1]), 0.0, 0.0])


def cartpole_derivative(X, U, params: Optional[CartPoleParameters] = None) -> np.ndarray:
    """ẋ = f(x, F) for a batch, trial axis last: X (4, N), U (1, N) → (4, N). Elementwise operations only.

    Lagrange's equations with T = ½(M+m)ẋ² + m·L·cos θ·ẋ·θ̇ + ½(m·L² + I)θ̇², V = −m·g·L·cos θ:

        (M+m)·ẍ + m·L·cos θ·θ̈ = F + m·L·sin θ·θ̇² − b_x·ẋ
        m·L·cos θ·ẍ + (m·L² + I)·θ̈ = −m·g·L·sin θ − b_θ·θ̇

    solved by Cramer's rule trial by trial (no matmul: each trial's result is independent of N).
    """
    p = cartpole_parameters() if params is None else params
    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float)
    out = np.empty_like(X)
    out[0] = X[2]
    out[1] = X[3]
    out[2], out[3] = cartpole_accelerations(X[1], X[2], X[3], U[0], p)
    return out


def cartpole_accelerations(th, xd, thd, F, p):
    """(ẍ, θ̈) by Cramer's rule, elementwise: arrays (numpy) or numbers (the compiled derivative
    :func:`cartpole_rates`). ``p`` has :class:`CartPoleParameters`' fields."""
    s, c = np.sin(th), np.cos(th)
    mL = p.m * p.L
    a11 = p.M + p.m
    a12 = mL * c
    a22 = p.m * p.L * p.L + p.I
    r1 = F + mL * s * thd * thd - p.b_x * xd
    r2 = -mL * p.g * s - p.b_theta * thd
    det = a11 * a22 - a12 * a12
    return (a22 * r1 - a12 * r2) / det, (a11 * r2 - a12 * r1) / det


def cartpole_rates(X, U, p, out):
    """:func:`cartpole_derivative` trial by trial into ``out`` (4, N), U (N,), ``p`` the parameters as
    a named tuple: the compiled path's derivative."""
    for t in range(X.shape[1]):
        a1, a2 = cartpole_accelerations(X[1, t], X[2, t], X[3, t], U[t], p)
        out[0, t] = X[2, t]
        out[1, t] = X[3, t]
        out[2, t] = a1
        out[3, t] = a2


#: How the compiled path computes ẋ: (the loop, the elementwise equations it calls, a function giving
#: the parameters; the SDF is parsed when first needed).
cartpole_derivative.compiled = (cartpole_rates, {"cartpole_accelerations": cartpole_accelerations},
                                cartpole_parameters)


def cartpole_pole_height(x: np.ndarray) -> np.ndarray:
    """Height of the pole's centre of mass above the pin [m] (−L hanging, +L upright)."""
    return -cartpole_parameters().L * np.cos(np.asarray(x)[:, 1])


PLANT = PlantSpec(
    name="cartpole",
    add=AddCartPole,
    configure=lambda plant, context: None,  # the SDF's values live in the plant's default parameters
    state_names=CARTPOLE_STATE_NAMES,
    state_symbols=("x", "θ", "ẋ", "θ̇"),
    angle_indices=CARTPOLE_ANGLE_INDICES,
    operating_points=CARTPOLE_OPERATING_POINTS,
    reward_models=np.array([_reward_model(x, CARTPOLE_DEFAULT_QX, CARTPOLE_POLE_MASS * CARTPOLE_POLE_COM)
                            for x in CARTPOLE_OPERATING_POINTS]),  # nothing parsed at import
    goal=CARTPOLE_GOAL,
    default_initial_state=CARTPOLE_DEFAULT_INITIAL_STATE,
    module_names=("pole down", "pole up"),
    default_R=CARTPOLE_DEFAULT_R,
    num_positions=2,
    success_positions=CARTPOLE_SUCCESS_POSITION_INDICES,
    receptive_field=(1.0, 1.0, 2.0, 4.0),  # [m, rad, m/s, rad/s]; a guess, not tuned
    height=cartpole_pole_height,
    top=CARTPOLE_POLE_COM,  # the pole's centre of mass, upright (the first parse checks it against the SDF)
    derivative=cartpole_derivative,
    input_name="force",
    input_unit="N",
    # A 10 kg cart: 1e5 N is 1000 g on it. Its swing-ups command a few hundred N.
    implausible_input=1e5,
)
