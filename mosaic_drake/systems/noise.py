"""Seeded torque noise N(0, dt) per tick (Appendix 1: "noise N(0, dt) ... at the final stage input")."""

from __future__ import annotations

import math
from dataclasses import dataclass

from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.systems.framework import Context, DiagramBuilder, InputPort
from pydrake.systems.primitives import Adder, Gain, RandomSource

from ..core.errors import check_positive, check_range, check_seed
from .wiring import check_name, check_wiring


@dataclass(frozen=True)
class TorqueNoise:
    """The systems :func:`AddTorqueNoise` added.

    Attributes:
        source: Drake's ``RandomSource``, a standard normal held over each tick.
        scale: the ``Gain`` √dt that makes it N(0, dt).
        adder: the ``Adder`` of commanded torque and noise, feeding the plant.
        command_input: where the controller's commanded torque goes (the adder's first input).
    """

    source: RandomSource
    scale: Gain
    adder: Adder
    command_input: InputPort

    def seed(self, root_context: Context, seed: int) -> None:
        """Redraws the noise sequence in ``root_context`` from ``seed`` (same seed, same noise)."""
        seed = check_seed("seed", seed)
        context = self.source.GetMyMutableContextFromRoot(root_context)
        self.source.SetRandomContext(context, RandomGenerator(seed))


def AddTorqueNoise(
    builder: DiagramBuilder, *, torque_input: InputPort, dt: float = 0.01, std: float | None = None,
    name: str = "torque_noise",
) -> TorqueNoise:
    """Adds u_applied = u_command + σ_u·w_k, w_k ~ N(0, 1) drawn once per tick, in front of ``torque_input``.

    σ_u defaults to √dt, the paper's N(0, dt). Connect the controller's torque to the returned
    ``command_input``. Seed the draws per context with :meth:`TorqueNoise.seed`; an unseeded context
    repeats Drake's default sequence. The systems are named ``name``, ``name_scale`` and
    ``name_plus`` (``torque_noise``, ``torque_noise_scale`` and ``torque_plus_noise`` by default), so
    each plant in one builder can have its own.
    """
    name = check_name(name)
    names = (name, f"{name}_scale", "torque_plus_noise" if name == "torque_noise" else f"{name}_plus")
    check_wiring(builder, inputs={"torque_input": torque_input}, names=names)
    dt = check_positive("dt", dt)
    std = math.sqrt(dt) if std is None else check_range("std", std, 1e-12, 1e6)
    size = torque_input.size()
    source = builder.AddNamedSystem(
        names[0], RandomSource(RandomDistribution.kGaussian, size, sampling_interval_sec=dt)
    )
    scale = builder.AddNamedSystem(names[1], Gain(std, size))
    adder = builder.AddNamedSystem(names[2], Adder(2, size))
    builder.Connect(source.get_output_port(), scale.get_input_port())
    builder.Connect(scale.get_output_port(), adder.get_input_port(1))
    builder.Connect(adder.get_output_port(), torque_input)
    return TorqueNoise(source=source, scale=scale, adder=adder, command_input=adder.get_input_port(0))
