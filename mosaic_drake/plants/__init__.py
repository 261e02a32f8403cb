"""The plants: one file each, every one defining ``PLANT``, a :class:`~.base.PlantSpec`.

:data:`PLANTS` maps each name to its spec; it is found by listing this package, so a new plant is one
new file here and nothing else changes.
"""

import importlib
import pkgutil

from ..core.errors import InvalidParameterError
from .base import PlantSpec


def _discover() -> dict[str, PlantSpec]:
    found = {}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name == "base":
            continue
        spec = getattr(importlib.import_module(f"{__name__}.{info.name}"), "PLANT", None)
        if isinstance(spec, PlantSpec):
            found[spec.name] = spec
    return found


#: The shipped plants by name: the paper's acrobot first.
PLANTS: dict[str, PlantSpec] = dict(sorted(_discover().items(), key=lambda kv: kv[0] != "acrobot"))


def register_plant(spec: PlantSpec) -> PlantSpec:
    """Adds a plant of your own, defined outside this package, to :data:`PLANTS` under ``spec.name``
    (the experiments and sweeps then take it by name; a shipped plant's name is refused)."""
    if not isinstance(spec, PlantSpec):
        raise InvalidParameterError("spec", f"spec must be a PlantSpec, got {type(spec).__name__}.")
    if spec.name in PLANTS and PLANTS[spec.name] is not spec:
        raise InvalidParameterError("spec", f"a plant named {spec.name!r} is already registered.")
    PLANTS[spec.name] = spec
    return spec


def plant_spec(name) -> PlantSpec:
    """The shipped plant called ``name`` (see :data:`PLANTS`)."""
    if isinstance(name, PlantSpec):
        return name
    if name not in PLANTS:
        raise InvalidParameterError("plant", f"plant must be one of {', '.join(PLANTS)}, got {name!r}.")
    return PLANTS[name]


__all__ = ["PLANTS", "PlantSpec", "plant_spec", "register_plant"]
