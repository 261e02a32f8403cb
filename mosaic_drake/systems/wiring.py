"""The checks every ``Add…`` builder function makes of the builder and ports it is given."""

from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort

from ..core.errors import InvalidParameterError
from ..core.modules import wrapped_angles


def check_wiring(builder, *, outputs=None, inputs=None, names=()) -> None:
    """Checks the builder and ports a builder function was given, before Drake would abort on them.

    Raises :class:`InvalidParameterError` for a non-builder, a non-port, an input port that is
    already connected, or a system name the builder already holds (Drake needs unique names: add
    the second controller to a diagram of its own).
    """
    if not isinstance(builder, DiagramBuilder):
        raise InvalidParameterError("builder", f"builder must be a DiagramBuilder, got {type(builder).__name__}.")

    def in_builder(port) -> bool:
        system = port.get_system()
        return builder.HasSubsystemNamed(system.get_name()) and (
            builder.GetSubsystemByName(system.get_name()) is system)

    for kind, ports in ((OutputPort, outputs or {}), (InputPort, inputs or {})):
        for name, port in ports.items():
            if not isinstance(port, kind):
                raise InvalidParameterError(
                    name, f"{name} must be a Drake {kind.__name__}, got {type(port).__name__}.")
            if not in_builder(port):
                raise InvalidParameterError(name, f"{name} belongs to a system that is not in this builder.")
            if kind is InputPort and builder.IsConnectedOrExported(port):
                raise InvalidParameterError(name, f"{name} ({port.get_name()}) is already connected.")
    for name in names:
        if builder.HasSubsystemNamed(name):
            raise InvalidParameterError(
                "builder", f"builder already has a system named {name!r}; build this part in a "
                "diagram of its own.")


def check_name(name) -> str:
    """A system name a builder can take: a non-empty string without '/' (Drake's path separator)."""
    if not isinstance(name, str) or not name.strip() or "/" in name:
        raise InvalidParameterError("name", f"name must be a non-empty system name without '/', got {name!r}.")
    return name


def check_modules_fit(modules, spec, name: str = "modules"):
    """``modules`` (checked Module records) fit the plant ``spec`` (a PlantSpec): its state size, its
    input size and its angles (the state entries wrapped in every difference x − x_i, which a module
    keeps from the plant it was built for: the cart-pole's modules wrap θ alone, the acrobot's θ1 and
    θ2; under a wrap convention, :func:`~mosaic_drake.core.modules.with_wrap`, the ones it keeps).
    Returns the modules.

    Raises:
        InvalidParameterError: naming ``name``, the plant and what does not fit.
    """
    first = modules[0]
    problems = []
    if first.num_states != spec.num_states:
        problems.append(f"{first.num_states} states, the {spec.name} has {spec.num_states}")
    if first.num_inputs != spec.num_inputs:
        problems.append(f"{first.num_inputs} inputs, the {spec.name} has {spec.num_inputs}")
    if not problems:
        wrapped = sorted({tuple(m.angle_indices) for m in modules})
        if any(tuple(m.angle_indices) != wrapped_angles(spec.angle_indices, m.wrap) for m in modules):
            problems.append(f"angles at state entries {', '.join(map(str, wrapped))}, the {spec.name}'s are "
                            f"{tuple(spec.angle_indices)}")
    if problems:
        raise InvalidParameterError(
            name, f"{name} do not fit the {spec.name}: they have {'; '.join(problems)} (were they built for "
            f"another plant? build them with plant_spec({spec.name!r}).modules(R) or build_modules).")
    return modules
