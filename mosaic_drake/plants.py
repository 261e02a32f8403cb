"""What the experiments need to know about a plant, so that the acrobot is the first plant, not the only one.

A :class:`PlantSpec` names a Drake ``System`` with a continuous state x, one vector input u and a state
output; how to add it to a builder and set its parameters in a context; its operating points and reward
models; which state entries are angles; and the goal of a swing-up. :data:`PLANTS` holds the shipped
ones: ``"acrobot"`` (the paper's) and ``"pendulum"`` (Drake's ``PendulumPlant``, two modules).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from pydrake.systems.framework import Context, DiagramBuilder, System

from .errors import InvalidParameterError


@dataclass(frozen=True)
class PlantSpec:
    """A plant for the swing-up experiment.

    Attributes:
        name: its name in configs and on the command line.
        add: adds the plant to a builder and returns it.
        configure: writes its parameters into the plant's context.
        operating_points: x_i, shape (n, nx).
        reward_models: Q_i, shape (n, nx, nx).
        angle_indices: the state entries wrapped in every difference.
        goal: the state the swing-up must reach (an operating point).
        default_initial_state: where a swing-up starts by default.
        module_names: a short name per module, for legends.
        modules: R ↦ the module records (see :func:`~mosaic_drake.modules.build_modules`).
        default_R: the torque cost its swing-up uses by default.
        num_inputs: the size of its input u (the swing-up experiments drive one torque).
        receptive_field: the learning experiment's default receptive-field radii in the state (nx):
            how far from an operating point its linear model still holds (see
            :class:`~mosaic_drake.learning.ResponsibilityWeightedRLS`).
    """

    name: str
    add: Callable[[DiagramBuilder], System]
    configure: Callable[[System, Context], None]
    operating_points: np.ndarray
    reward_models: np.ndarray
    angle_indices: tuple[int, ...]
    goal: np.ndarray
    default_initial_state: tuple[float, ...]
    module_names: tuple[str, ...]
    modules: Callable[[float], list]
    default_R: float = 0.002
    num_inputs: int = 1
    receptive_field: tuple[float, ...] = ()

    @property
    def num_states(self) -> int:
        return self.operating_points.shape[1]

    @property
    def num_positions(self) -> int:
        return self.num_states // 2


def plant_spec(name: str) -> PlantSpec:
    """The shipped plant called ``name`` (``"acrobot"`` or ``"pendulum"``)."""
    from .acrobot import ACROBOT
    from .pendulum import PENDULUM

    plants = {"acrobot": ACROBOT, "pendulum": PENDULUM}
    if name not in plants:
        raise InvalidParameterError("plant", f"plant must be one of {', '.join(plants)}, got {name!r}.")
    return plants[name]
