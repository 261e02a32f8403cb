"""What the pipeline needs to know about a plant, so that the acrobot is the first plant, not the only one.

A :class:`PlantSpec` names a Drake ``System`` with a continuous state x, one vector input u (port 0)
and a state output (port 0); how to add it to a builder and set its parameters in a context; its state
names, which entries are angles and how many are positions; its operating points and reward models;
the goal and default start of a swing-up, its default torque cost and success region; how to draw it
(or that it is not drawn); and, where it can, a vectorized numpy derivative for batched runs. Teacher
files, observation, imitation, sweeps, plots and the command line's ``--plant`` choices all derive from
it. Each plant is one file in this package defining ``PLANT``; :mod:`mosaic_drake.plants` finds them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from pydrake.systems.framework import Context, DiagramBuilder, System

from ..core.errors import InvalidParameterError
from ..core.modules import Module, build_modules


_PLANT_DIAGRAMS: dict = {}  # plant name -> (diagram, plant): one stand-alone plant per spec


@dataclass(frozen=True)
class PlantSpec:
    """A plant for the swing-up experiments.

    Attributes:
        name: its name in configs and on the command line.
        add: ``add(builder)`` adds the plant to a builder and returns it (input port 0: u, output port
            0: the full state x).
        configure: writes its parameters into the plant's context.
        state_names: a name per state entry (teacher CSV columns), e.g. ``("theta1", …)``.
        state_symbols: how figures write them, e.g. ``("θ1", …)``; empty: the names.
        angle_indices: the state entries wrapped in every difference.
        num_positions: how many leading state entries are positions; the next as many are velocities.
        operating_points: x_i, shape (n, nx).
        reward_models: Q_i, shape (n, nx, nx).
        goal: the state the swing-up must reach (an operating point).
        default_initial_state: where a swing-up starts by default.
        module_names: a short name per module, for legends.
        default_R: the torque cost its swing-up uses by default.
        imitation_start: where an imitating learner starts by default (the paper's acrobot: θ1 = π/12);
            None: ``default_initial_state``. teacher_R: the sweep's teacher's torque cost (the paper's
            R = 0.001); None: ``default_R``.
        success_angle, success_velocity: the default success region: every counted position within
            ``success_angle`` of the goal (wrapped for angles), every velocity below ``success_velocity``.
        success_positions: which positions count (default all).
        receptive_field: the learning experiment's default receptive-field radii in the state (nx).
        add_scene: ``add_scene(builder, state_port, prefix)`` adds a ``SceneGraph`` whose geometry follows
            ``state_port`` and returns it (the views in ``viz`` draw it, live or into a recording, in
            their own colours); None: the plant is not drawn.
        view_bounds: the 2-D Meshcat view (xmin, xmax, ymin, ymax) [m] when drawn.
        height: ``height(x)`` the height [m] of the plant's tip above its pivot per row of x, for plots;
            ``top`` its value at the goal.
        derivative: optional ``derivative(X, U)``, ẋ (nx, N) for states X (nx, N) and inputs U (nu, N),
            the trial axis last, numpy, elementwise per trial (for batched runs); tested against the
            Drake plant.
    """

    name: str
    add: Callable[[DiagramBuilder], System]
    configure: Callable[[System, Context], None]
    state_names: tuple[str, ...]
    angle_indices: tuple[int, ...]
    operating_points: np.ndarray
    reward_models: np.ndarray
    goal: np.ndarray
    default_initial_state: tuple[float, ...]
    module_names: tuple[str, ...]
    default_R: float = 0.002
    imitation_start: Optional[tuple[float, ...]] = None
    teacher_cost: Optional[float] = None
    num_positions: Optional[int] = None
    success_angle: float = 0.3
    success_velocity: float = 1.5
    success_positions: Optional[tuple[int, ...]] = None
    receptive_field: tuple[float, ...] = ()
    add_scene: Optional[Callable] = None
    view_bounds: tuple[float, float, float, float] = (-4.6, 4.0, -3.0, 3.0)
    height: Optional[Callable[[np.ndarray], np.ndarray]] = None
    top: float = 0.0
    derivative: Optional[Callable[[np.ndarray, np.ndarray], np.ndarray]] = None
    num_inputs: int = 1
    state_symbols: tuple[str, ...] = ()

    def __post_init__(self):
        nx = self.operating_points.shape[1]
        if len(self.state_names) != nx:
            raise InvalidParameterError(
                "state_names", f"plant {self.name!r}: {len(self.state_names)} state names for {nx} states.")
        if not self.state_symbols:
            object.__setattr__(self, "state_symbols", tuple(self.state_names))
        if self.num_positions is None:
            object.__setattr__(self, "num_positions", nx // 2)

    @property
    def learner_initial_state(self) -> tuple[float, ...]:
        return tuple(self.default_initial_state if self.imitation_start is None else self.imitation_start)

    @property
    def teacher_R(self) -> float:
        return self.default_R if self.teacher_cost is None else self.teacher_cost

    @property
    def num_states(self) -> int:
        return self.operating_points.shape[1]

    @property
    def num_modules(self) -> int:
        return self.operating_points.shape[0]

    @property
    def drawn(self) -> bool:
        return self.add_scene is not None

    def plant_context(self) -> tuple[System, Context]:
        """The plant (one per spec, kept) and a new context holding its parameters."""
        if self.name not in _PLANT_DIAGRAMS:
            builder = DiagramBuilder()
            plant = self.add(builder)
            _PLANT_DIAGRAMS[self.name] = (builder.Build(), plant)  # the diagram owns the plant
        plant = _PLANT_DIAGRAMS[self.name][1]
        context = plant.CreateDefaultContext()
        self.configure(plant, context)
        return plant, context

    def modules(self, R) -> list[Module]:
        """The plant's modules at torque cost ``R`` (Eqs. 13–17, Appendix 2)."""
        plant, context = self.plant_context()
        return build_modules(plant, self.operating_points, self.reward_models, R, plant_context=context,
                             angle_indices=self.angle_indices, num_positions=self.num_positions)

    def rest_derivative(self, x0) -> np.ndarray:
        """f(x0, u = 0) from the Drake plant."""
        plant, context = self.plant_context()
        context.SetContinuousState(x0)
        plant.get_input_port(0).FixValue(context, np.zeros(plant.get_input_port(0).size()))
        return np.array(plant.EvalTimeDerivatives(context).CopyToVector())
