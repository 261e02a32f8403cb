"""A second plant: Drake's ``PendulumPlant`` swung up by two MOSAIC modules.

State x = (θ, θ̇) [rad, rad/s], θ = 0 hanging down; input τ [N·m] at the pivot. Drake's default
parameters, read from ``PendulumParams`` (today mass 1 kg, length 0.5 m, damping 0.1 N·m·s/rad,
gravity 9.81 m/s²). The modules sit at the
bottom (θ = 0: its reward Hessian is negative, so the sign trick makes an energy-pumping, destabilizing
controller) and at the top (θ = π: a balancing LQR). The reward has the shape of the paper's Eq. 19,
r(θ) = −½·m·l·cos θ (height, without g), so Q_i = −∇²r(x_i).
"""

from __future__ import annotations

import numpy as np
from pydrake.examples import PendulumParams, PendulumPlant
from pydrake.systems.framework import DiagramBuilder

from ..core.modules import build_modules
from .base import PlantSpec

PENDULUM_OPERATING_POINTS = np.array([[0.0, 0.0], [np.pi, 0.0]])
_DRAKE_DEFAULTS = PendulumParams()
#: Drake's ``PendulumParams`` defaults [kg, m, N·m·s/rad, m/s²], read from Drake.
MASS, LENGTH, DAMPING, GRAVITY = (float(_DRAKE_DEFAULTS.mass()), float(_DRAKE_DEFAULTS.length()),
                                  float(_DRAKE_DEFAULTS.damping()), float(_DRAKE_DEFAULTS.gravity()))


def AddPendulum(builder: DiagramBuilder, *, name: str = "pendulum") -> PendulumPlant:
    """Adds Drake's ``PendulumPlant`` (default parameters) and returns it."""
    plant = builder.AddSystem(PendulumPlant())
    plant.set_name(name)
    return plant


def pendulum_reward_model(x, mass: float = MASS, length: float = LENGTH) -> np.ndarray:
    """Q = −∇²r at x for r(θ) = −½·m·l·cos θ: [[−½·m·l·cos θ, 0], [0, 0]]."""
    return np.array([[-0.5 * mass * length * np.cos(x[0]), 0.0], [0.0, 0.0]])


def pendulum_modules(R: float = 0.01):
    """The pendulum's two modules (bottom: pumping, top: balancing) at torque cost ``R``."""
    plant = PendulumPlant()
    return build_modules(
        plant,
        PENDULUM_OPERATING_POINTS,
        [pendulum_reward_model(x) for x in PENDULUM_OPERATING_POINTS],
        R,
        angle_indices=(0,),
    )


def pendulum_derivative(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """ẋ of Drake's ``PendulumPlant`` (default parameters) for X (2, N), U (1, N), trial axis last:
    m·l²·θ̈ = τ − b·θ̇ − m·g·l·sin θ (:func:`pendulum_acceleration`)."""
    return np.stack([X[1], pendulum_acceleration(X[0], X[1], U[0])])


def pendulum_acceleration(theta, omega, tau):
    """θ̈ = (τ − b·θ̇ − m·g·l·sin θ) / (m·l²), elementwise: arrays (numpy) or numbers (the compiled
    derivative :func:`pendulum_rates`)."""
    m, l, b, g = MASS, LENGTH, DAMPING, GRAVITY
    return (tau - b * omega - m * g * l * np.sin(theta)) / (m * l * l)


def pendulum_rates(X, U, p, out):
    """:func:`pendulum_derivative` trial by trial into ``out`` (2, N), U (N,); ``p`` unused (the
    parameters are Drake's defaults): the compiled path's derivative."""
    for t in range(X.shape[1]):
        out[0, t] = X[1, t]
        out[1, t] = pendulum_acceleration(X[0, t], X[1, t], U[t])


#: How the compiled path computes ẋ: (the loop, the elementwise equations it calls, a function giving
#: the parameters; None: none).
pendulum_derivative.compiled = (pendulum_rates, {"pendulum_acceleration": pendulum_acceleration}, None)


def pendulum_height(x: np.ndarray) -> np.ndarray:
    """Height of the bob above the pivot [m]."""
    return -LENGTH * np.cos(np.asarray(x)[:, 0])


PLANT = PlantSpec(
    name="pendulum",
    add=AddPendulum,
    configure=lambda plant, context: None,  # Drake's defaults
    state_names=("theta", "thetadot"),
    state_symbols=("θ", "θ̇"),
    angle_indices=(0,),
    operating_points=PENDULUM_OPERATING_POINTS,
    reward_models=np.array([pendulum_reward_model(x) for x in PENDULUM_OPERATING_POINTS]),
    goal=PENDULUM_OPERATING_POINTS[1],
    default_initial_state=(np.pi / 6, 0.0),
    module_names=("bottom", "top"),
    default_R=0.01,
    height=pendulum_height,
    top=LENGTH,
    derivative=pendulum_derivative,
    # m·g·l ≈ 4.9 N·m lifts it; 1e4 N·m is thousands of times that.
    implausible_input=1e4,
    implausible_state=1e3,  # [rad/s]
    # [rad, rad/s]: wide enough to hold the start θ = π/6, where the pumping module 1 is in charge.
    receptive_field=(1.0, 4.0),
)
