"""A second plant: Drake's ``PendulumPlant`` swung up by two MOSAIC modules.

State x = (θ, θ̇) [rad, rad/s], θ = 0 hanging down; input τ [N·m] at the pivot. Drake's default
parameters: mass 1 kg, length 0.5 m, damping 0.1 N·m·s/rad, gravity 9.81 m/s². The modules sit at the
bottom (θ = 0: its reward Hessian is negative, so the sign trick makes an energy-pumping, destabilizing
controller) and at the top (θ = π: a balancing LQR). The reward has the shape of the paper's Eq. 19,
r(θ) = −½·m·l·cos θ (height, without g), so Q_i = −∇²r(x_i).
"""

from __future__ import annotations

import numpy as np
from pydrake.examples import PendulumPlant
from pydrake.systems.framework import DiagramBuilder

from .modules import build_modules
from .plants import PlantSpec

PENDULUM_OPERATING_POINTS = np.array([[0.0, 0.0], [np.pi, 0.0]])


def AddPendulum(builder: DiagramBuilder, *, name: str = "pendulum") -> PendulumPlant:
    """Adds Drake's ``PendulumPlant`` (default parameters) and returns it."""
    plant = builder.AddSystem(PendulumPlant())
    plant.set_name(name)
    return plant


def pendulum_reward_model(x, mass: float = 1.0, length: float = 0.5) -> np.ndarray:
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


PENDULUM = PlantSpec(
    name="pendulum",
    add=AddPendulum,
    configure=lambda plant, context: None,  # Drake's defaults
    operating_points=PENDULUM_OPERATING_POINTS,
    reward_models=np.array([pendulum_reward_model(x) for x in PENDULUM_OPERATING_POINTS]),
    angle_indices=(0,),
    goal=PENDULUM_OPERATING_POINTS[1],
    default_initial_state=(np.pi / 6, 0.0),
    module_names=("bottom", "top"),
    modules=pendulum_modules,
    default_R=0.01,
    # [rad, rad/s]: wide enough to hold the start θ = π/6, where the pumping module 1 is in charge.
    receptive_field=(1.0, 4.0),
)
