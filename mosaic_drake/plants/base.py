"""What the pipeline needs to know about a plant, so that the acrobot is the first plant, not the only one.

A :class:`PlantSpec` names a Drake ``System`` with a continuous state x, one vector input u (port 0)
and a state output (port 0); how to add it to a builder and set its parameters in a context; its state
names, which entries are angles and how many are positions; its operating points and reward models;
the goal and default start of a swing-up, its default torque cost; how to draw it (or that it is not
drawn); and, where it can, a vectorized numpy derivative for batched runs. Teacher files, observation,
imitation, sweeps, plots and the command line's ``--plant`` all derive from it. Each shipped plant is one
file in this package defining ``PLANT``; :mod:`mosaic_drake.plants` finds them, and takes a plant of
your own as ``"package.module:NAME"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from pydrake.systems.framework import Context, DiagramBuilder, System

from ..core.errors import InvalidParameterError, check_finite_array
from ..core.modules import Module, build_modules


_PLANT_DIAGRAMS: dict = {}  # plant name -> (spec, diagram, plant): one stand-alone plant per spec


@dataclass(frozen=True)
class PlantSpec:
    """A plant for the swing-up experiments: the contract a plant of your own fulfils.

    The plant itself is any Drake ``System`` (``double`` scalar) with continuous state x (nx entries)
    whose **input port 0** is the vector input u (``num_inputs`` entries; a torque or force) and whose
    **output port 0** is the full state x. A ``MultibodyPlant`` has other ports first: wrap it in a
    ``Diagram`` that exports only its actuation input and its state output (see
    :mod:`mosaic_drake.plants.cartpole`). Its modules are Drake's linearizations of it, so it must also
    convert to ``AutoDiffXd`` (``TemplateSystem`` Python systems, C++ systems and diagrams of them do;
    a plain Python ``LeafSystem`` does not).

    Required (no default), in this order:

    Attributes:
        name: the plant's name in configs, teacher files and messages. A plant found as
            ``"package.module:NAME"`` is renamed to that string (:func:`mosaic_drake.plants.plant_spec`).
        add: ``add(builder)`` adds the plant to a ``DiagramBuilder`` and returns it (input port 0: u,
            output port 0: x). Called once per diagram (each swing-up, observation, and one stand-alone
            copy for the modules), so it must build a new system each call.
        configure: ``configure(plant, context)`` writes the plant's parameters into its context (called
            on every new context; ``lambda plant, context: None`` when the defaults are right).
        state_names: a name per state entry: a teacher CSV's column names, ``--initial-state``'s order,
            messages. Its length fixes nx, which must equal ``operating_points.shape[1]``.
        angle_indices: 0-based state entries that are angles: wrapped to (−π, π] in every difference
            x − x_i (modules, observation, success). At most two are drawn in plots' phase portraits.
        operating_points: x_i, shape (n, nx): one MOSAIC module per row, linearized there at u = 0 (it
            need not be an equilibrium: the forward model keeps f(x_i, 0) as an offset).
        reward_models: Q_i, shape (n, nx, nx), symmetric: minus the Hessian of the reward at x_i. A
            negative diagonal entry of a position makes that module's LQR pump that joint (Appendix 2's
            sign trick); after the trick each Q_i must be positive semi-definite.
        goal: the state a swing-up must reach, shape (nx,) (usually an operating point): the success
            region is around it.
        default_initial_state: where a swing-up (and a sweep's teacher) starts by default, nx entries.
        module_names: a short name per module (n of them), for legends and the live view.

    With defaults:

    Attributes:
        default_R: the torque cost R a swing-up, an observation and ``modules`` use by default
            (default 0.002, the paper's acrobot).
        imitation_start: where an imitating learner (``imitate``, the sweep's learners) starts by
            default; None (default): ``default_initial_state``.
        teacher_cost: the sweep's teacher's torque cost (read through the property ``teacher_R``);
            None (default): ``default_R``.
        num_positions: how many leading state entries are positions; the next as many are their
            velocities (the sign trick, the success region's velocities, phase portraits). None
            (default): nx // 2.
        success_angle, success_velocity: declared for a plant's own success region (defaults 0.3 and
            1.5), but not read: the region is the config's ``success`` (``SuccessRegion``, the same
            defaults).
        success_positions: which positions the success region counts (0-based state indices); None
            (default): all ``num_positions``. E.g. ``(1,)`` for a cart-pole whose cart may stop anywhere.
        receptive_field: the learning experiment's (``learn``) receptive-field radii, nx entries in the
            state's units; empty (default): ``learn`` needs ``receptive_field`` in its config.
        add_scene: ``add_scene(builder, state_port, prefix)`` adds a ``SceneGraph`` named
            ``<prefix>_scene_graph`` whose geometry follows ``state_port`` and returns it (the views in
            ``viz`` draw it, live or into a recording, in their own colours); None (default): the plant
            is not drawn (``--meshcat`` and ``--html`` refuse it; plots still work).
        view_bounds: the 2-D Meshcat view (xmin, xmax, ymin, ymax) [m] when drawn (default fits the
            acrobot).
        height: ``height(x)``: the height [m] of the plant's tip above its pivot per row of x (N, nx),
            for the swing-up figure's height panel; None (default): no such panel. ``top``: its value at
            the goal, drawn as a line (default 0).
        derivative: ``derivative(X, U)``: ẋ (nx, N) for states X (nx, N) and inputs U (nu, N), the trial
            axis last, numpy, elementwise per trial (a trial's result must not depend on the others).
            The batched engine (a sweep's default) steps all trials with it; None (default): sweeps
            need ``engine: per-trial``. Test it against the Drake plant.
        num_inputs: nu, the size of input port 0 (default 1; teacher files hold ``u`` for one input,
            ``u_1 … u_nu`` for more).
        state_symbols: how figures write the state entries, e.g. ``("θ1", …)``; empty (default): the
            names.
        input_name, input_unit: what input port 0 is and its unit, for messages, figures and the command
            line (default ``"torque"`` in ``"N·m"``; the cart-pole's is a ``"force"`` in ``"N"``).
        implausible_input: a peak |u| above this (in ``input_unit``) is physically absurd for the plant:
            a result that reaches it carries a warning (default 1e5). Set it per plant, well above what
            its honest runs command.
        implausible_state: a state entry that is not an angle (velocities, a cart's position) above this
            in magnitude, in the state's own units, is physically absurd (default 1e3). Angles are not
            checked: a run may wind a joint round any number of times.

    ``__post_init__`` checks the shapes (naming the field) and fills the derived defaults. Everything
    else (the module count, plots, the CLI's ``--theta1``: the first angle) derives from these fields.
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
    input_name: str = "torque"
    input_unit: str = "N·m"
    implausible_input: float = 1e5
    implausible_state: float = 1e3

    def __post_init__(self):
        name = self.name
        if not isinstance(name, str) or not name:
            raise InvalidParameterError("name", f"a plant's name must be a non-empty string, got {name!r}.")
        for field in ("add", "configure"):
            if not callable(getattr(self, field)):
                raise InvalidParameterError(field, f"plant {name!r}: {field} must be callable, got "
                                                   f"{type(getattr(self, field)).__name__}.")
        points = check_finite_array("operating_points", self.operating_points)
        if points.ndim != 2 or points.shape[0] == 0 or points.shape[1] == 0:
            raise InvalidParameterError(
                "operating_points", f"plant {name!r}: operating_points must have shape (n, nx), n, nx >= 1, "
                f"got shape {points.shape}.")
        n, nx = points.shape
        object.__setattr__(self, "operating_points", points)
        object.__setattr__(self, "reward_models",
                           check_finite_array("reward_models", self.reward_models, (n, nx, nx)))
        object.__setattr__(self, "goal", check_finite_array("goal", self.goal, (nx,)))
        if len(self.state_names) != nx:
            raise InvalidParameterError(
                "state_names", f"plant {name!r}: {len(self.state_names)} state names for {nx} states.")
        if len(self.default_initial_state) != nx:
            raise InvalidParameterError(
                "default_initial_state", f"plant {name!r}: default_initial_state has "
                f"{len(self.default_initial_state)} entries for {nx} states.")
        if len(self.module_names) != n:
            raise InvalidParameterError(
                "module_names", f"plant {name!r}: {len(self.module_names)} module names for {n} modules.")
        if not all(isinstance(i, (int, np.integer)) and 0 <= i < nx for i in self.angle_indices):
            raise InvalidParameterError(
                "angle_indices", f"plant {name!r}: angle_indices must be state indices in [0, {nx}), got "
                f"{tuple(self.angle_indices)!r}.")
        if self.receptive_field and len(self.receptive_field) != nx:
            raise InvalidParameterError(
                "receptive_field", f"plant {name!r}: receptive_field has {len(self.receptive_field)} radii "
                f"for {nx} states.")
        for field in ("input_name", "input_unit"):
            if not isinstance(getattr(self, field), str) or not getattr(self, field):
                raise InvalidParameterError(field, f"plant {name!r}: {field} must be a non-empty string, got "
                                                   f"{getattr(self, field)!r}.")
        for field in ("implausible_input", "implausible_state"):
            value = getattr(self, field)
            if not isinstance(value, (int, float, np.floating, np.integer)) or not value > 0:
                raise InvalidParameterError(field, f"plant {name!r}: {field} must be a number > 0, got {value!r}.")
        if not self.state_symbols:
            object.__setattr__(self, "state_symbols", tuple(self.state_names))
        if self.num_positions is None:
            object.__setattr__(self, "num_positions", nx // 2)

    def implausible(self, peak_input: float, states=None) -> tuple[str, ...]:
        """What about a run is physically absurd for this plant: one sentence per finding, empty when
        nothing is. ``peak_input`` is the run's largest |u| (``input_unit``); ``states`` its states
        (N, nx), optional: each entry that is not an angle is held to ``implausible_state``."""
        found = []
        if peak_input is not None and not abs(peak_input) <= self.implausible_input:
            found.append(f"peak {self.input_name} {abs(peak_input):.4g} {self.input_unit} exceeds the "
                         f"{self.implausible_input:g} {self.input_unit} the {self.name} declares plausible")
        if states is not None:
            x = np.asarray(states, dtype=float).reshape(-1, self.num_states)
            for j in range(self.num_states):
                if j in self.angle_indices or not x.size:
                    continue
                top = float(np.max(np.abs(x[:, j])))
                if not top <= self.implausible_state:
                    found.append(f"|{self.state_names[j]}| reaches {top:.4g}, beyond the "
                                 f"{self.implausible_state:g} the {self.name} declares plausible")
        return tuple(found)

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
        kept = _PLANT_DIAGRAMS.get(self.name)
        if kept is None or kept[0] is not self:  # another spec of the same name: its own plant
            builder = DiagramBuilder()
            plant = self.add(builder)
            _PLANT_DIAGRAMS[self.name] = (self, builder.Build(), plant)  # the diagram owns the plant
        plant = _PLANT_DIAGRAMS[self.name][2]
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
