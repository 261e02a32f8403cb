"""Seeded torque noise N(0, dt) per tick (Appendix 1: "noise N(0, dt) ... at the final stage input").

Two sources of the standard normal w_k held over tick k: Drake's ``RandomSource`` (the default), or
:class:`NoiseTable`, the draws ``numpy.random.default_rng(seed).standard_normal(ticks + 1)`` that the
batched engine gives a trial of the same seed, so that a noisy run can be compared across the engines.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Union

import numpy as np
from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.systems.framework import BasicVector, Context, DiagramBuilder, InputPort, LeafSystem
from pydrake.systems.primitives import Adder, Gain, RandomSource

from ..core.errors import (
    InvalidParameterError,
    SimulationFailedError,
    check_int,
    check_positive,
    check_range,
    check_seed,
)
from .wiring import check_name, check_wiring

#: Where the noise's standard normals come from: Drake's RandomSource, or numpy's generator (NoiseTable).
NOISE_SOURCES = ("drake", "numpy")


#: Where the noise enters: ``"torque"``, added to the commanded torque and held over the tick (Appendix
#: 1's); ``"velocity"``, an increment of each velocity at each tick, on the batched engine only (a single
#: run's plant is Drake's own, whose state only its integrator moves).
NOISE_INPUTS = ("torque", "velocity")


def check_noise_input(name) -> str:
    """``name``, after checking it is one of :data:`NOISE_INPUTS`."""
    if not isinstance(name, str) or name not in NOISE_INPUTS:
        raise InvalidParameterError("noise_input", f"noise_input must be one of {', '.join(NOISE_INPUTS)}, "
                                                   f"got {name!r}.")
    return name


def velocity_normals(seed: int, ticks: int, velocities: int) -> np.ndarray:
    """The velocity-increment noise stream of seed ``seed``: (ticks + 1, velocities) standard normals from
    ``numpy.random.default_rng(seed)``, row k for tick k."""
    return np.random.default_rng(seed).standard_normal((ticks + 1, velocities))


def standard_normals(seed: int, ticks: int) -> np.ndarray:
    """The noise stream of seed ``seed`` on numpy's generator: ``ticks + 1`` standard normals, w_k for
    tick k. The batched engine's trials and :class:`NoiseTable` both draw it."""
    return np.random.default_rng(seed).standard_normal(ticks + 1)


class NoiseTable(LeafSystem):
    """A standard normal w_k per tick, held over [t_k, t_k + dt): entry k of a table the context holds
    (a numeric parameter), by default numpy's ``default_rng(seed).standard_normal(ticks + 1)``.

    .. pydrake_system::

        name: NoiseTable
        output_ports:
        - y0

    Like ``RandomSource``, it updates its held value at each tick (a discrete update at k·dt); its output
    is that state. A run longer than the table is refused when it reaches the table's end.
    """

    def __init__(self, dt: float, ticks: int):
        super().__init__()
        self.dt = check_positive("dt", dt)
        self.ticks = check_int("ticks", ticks, minimum=1)
        self._table = self.DeclareNumericParameter(BasicVector(np.zeros(self.ticks + 1)))
        self._held = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("y0", self._held)
        self.DeclarePeriodicDiscreteUpdateEvent(self.dt, 0.0, self._update)

    def _update(self, context, discrete_state):
        k = int(round(context.get_time() / self.dt))
        table = context.get_numeric_parameter(self._table)
        if k >= table.size():
            raise SimulationFailedError(f"NoiseTable at t = {context.get_time():.2f} s: its table holds "
                                        f"{table.size()} ticks; make it for the run's length.")
        discrete_state.get_mutable_vector(self._held).SetAtIndex(0, table.GetAtIndex(k))

    def seed(self, context: Context, seed: int) -> None:
        """The table of ``seed``: :func:`standard_normals`, the batched engine's draws."""
        self.SetTable(context, standard_normals(check_seed("seed", seed), self.ticks))

    def SetTable(self, context: Context, table) -> None:
        """Any finite table of ``ticks + 1`` standard normals (or other values) for this context."""
        table = np.asarray(table, dtype=float)
        if table.shape != (self.ticks + 1,) or not np.all(np.isfinite(table)):
            raise InvalidParameterError("table", f"the table must hold {self.ticks + 1} finite numbers, got "
                                                 f"shape {table.shape}.")
        context.get_mutable_numeric_parameter(self._table).SetFromVector(table)


@dataclass(frozen=True)
class TorqueNoise:
    """The systems :func:`AddTorqueNoise` added.

    Attributes:
        source: Drake's ``RandomSource``, a standard normal held over each tick.
        scale: the ``Gain`` √dt that makes it N(0, dt).
        adder: the ``Adder`` of commanded torque and noise, feeding the plant.
        command_input: where the controller's commanded torque goes (the adder's first input).
    """

    source: Union[RandomSource, NoiseTable]
    scale: Gain
    adder: Adder
    command_input: InputPort

    def seed(self, root_context: Context, seed: int) -> None:
        """Redraws the noise sequence in ``root_context`` from ``seed`` (same seed, same noise)."""
        seed = check_seed("seed", seed)
        context = self.source.GetMyMutableContextFromRoot(root_context)
        if isinstance(self.source, NoiseTable):
            self.source.seed(context, seed)
        else:
            self.source.SetRandomContext(context, RandomGenerator(seed))


def AddTorqueNoise(
    builder: DiagramBuilder, *, torque_input: InputPort, dt: float = 0.01, std: float | None = None,
    name: str = "torque_noise", source: str = "drake", ticks: int | None = None,
) -> TorqueNoise:
    """Adds u_applied = u_command + σ_u·w_k, w_k ~ N(0, 1) drawn once per tick, in front of ``torque_input``.

    σ_u defaults to √dt, the paper's N(0, dt). Connect the controller's torque to the returned
    ``command_input``. Seed the draws per context with :meth:`TorqueNoise.seed`; an unseeded context
    repeats Drake's default sequence. The systems are named ``name``, ``name_scale`` and
    ``name_plus`` (``torque_noise``, ``torque_noise_scale`` and ``torque_plus_noise`` by default), so
    each plant in one builder can have its own. ``source``: ``"drake"`` (Drake's ``RandomSource``) or
    ``"numpy"`` (a :class:`NoiseTable` of ``ticks`` + 1 draws: the batched engine's noise for the same
    seed; one input only).
    """
    name = check_name(name)
    names = (name, f"{name}_scale", "torque_plus_noise" if name == "torque_noise" else f"{name}_plus")
    check_wiring(builder, inputs={"torque_input": torque_input}, names=names)
    dt = check_positive("dt", dt)
    std = math.sqrt(dt) if std is None else check_range("std", std, 1e-12, 1e6)
    size = torque_input.size()
    if source not in NOISE_SOURCES:
        raise InvalidParameterError("source", f"source must be one of {', '.join(NOISE_SOURCES)}, got {source!r}.")
    if source == "numpy":
        if size != 1:
            raise InvalidParameterError("source", "the numpy noise table drives one input.")
        if ticks is None:
            raise InvalidParameterError("ticks", "the numpy noise table needs the run's ticks.")
        source = builder.AddNamedSystem(names[0], NoiseTable(dt, ticks))
    else:
        source = builder.AddNamedSystem(
            names[0], RandomSource(RandomDistribution.kGaussian, size, sampling_interval_sec=dt)
        )
    scale = builder.AddNamedSystem(names[1], Gain(std, size))
    adder = builder.AddNamedSystem(names[2], Adder(2, size))
    builder.Connect(source.get_output_port(), scale.get_input_port())
    builder.Connect(scale.get_output_port(), adder.get_input_port(1))
    builder.Connect(adder.get_output_port(), torque_input)
    return TorqueNoise(source=source, scale=scale, adder=adder, command_input=adder.get_input_port(0))
