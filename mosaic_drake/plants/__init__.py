"""The plants: one file each, every one defining ``PLANT``, a :class:`~.base.PlantSpec`.

:data:`PLANTS` maps each shipped plant's name to its spec; it is found by listing this package, so a new
shipped plant is one new file here and nothing else changes.

A plant of your own lives in your own module and is named wherever a plant is named (``--plant`` on the
command line, a YAML config's ``plant:``, ``plant=`` in Python) as ``"package.module:NAME"``: the module
is imported and its attribute ``NAME``, a :class:`~.base.PlantSpec`, is the plant (see
:func:`plant_spec`). The string is the plant's name from then on (configs record it, teachers recorded on
it name it), so worker processes, which rebuild configs from their fields, import it the same way: the
module must be importable there too. An installed package may instead declare its plants as entry
points in the group ``mosaic_drake.plants`` (``furuta = "mypkg.furuta:PLANT"``): they are then taken by
the entry point's name.
"""

import dataclasses
import importlib
import os
import pkgutil
import re
import sys

from ..core.errors import InvalidParameterError
from .base import PlantSpec

#: The entry-point group an installed package declares its plants in.
ENTRY_POINT_GROUP = "mosaic_drake.plants"

_REFERENCE = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")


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

#: The names of the plants this package ships (:data:`PLANTS` may grow by :func:`register_plant`).
BUILTIN_PLANTS: tuple[str, ...] = tuple(PLANTS)

_RESOLVED: dict[str, PlantSpec] = {}  # "package.module:NAME" or an entry point's name -> its spec


def register_plant(spec: PlantSpec) -> PlantSpec:
    """Adds a plant of your own, defined outside this package, to :data:`PLANTS` under ``spec.name``
    (the experiments then take it by name in this process; a shipped plant's name is refused). Worker
    processes started by spawning (not forking) or on a Dask cluster do not see it: name the plant as
    ``"package.module:NAME"`` for them (:func:`plant_spec`)."""
    if not isinstance(spec, PlantSpec):
        raise InvalidParameterError("spec", f"spec must be a PlantSpec, got {type(spec).__name__}.")
    if spec.name in PLANTS and PLANTS[spec.name] is not spec:
        raise InvalidParameterError("spec", f"a plant named {spec.name!r} is already registered.")
    PLANTS[spec.name] = spec
    return spec


def plant_spec(name) -> PlantSpec:
    """The plant ``name`` stands for.

    ``name`` is a :class:`~.base.PlantSpec` (returned as it is), the name of a shipped or registered plant
    (:data:`PLANTS`), ``"package.module:NAME"`` (the module is imported, from the current folder too if
    it is not found on ``sys.path``, and its attribute ``NAME`` must be a PlantSpec), or the name of an
    entry point in the group ``mosaic_drake.plants``. A plant found by such a string carries the string
    as its ``name``, so configs that record it can be rebuilt anywhere the module imports.

    Raises:
        InvalidParameterError (``plant``): an unknown name, a module that is missing or fails to import, a
            missing attribute, or an attribute that is not a PlantSpec.
    """
    if isinstance(name, PlantSpec):
        return name
    if not isinstance(name, str):
        raise InvalidParameterError(
            "plant", f"plant must be a plant's name, 'package.module:NAME' or a PlantSpec, got "
            f"{type(name).__name__}.")
    if name in PLANTS:
        return PLANTS[name]
    if name in _RESOLVED:
        return _RESOLVED[name]
    if ":" in name:
        spec = _from_reference(name)
    else:
        spec = _from_entry_point(name)
        if spec is None:
            raise InvalidParameterError(
                "plant", f"plant must be one of {', '.join(PLANTS)} or 'package.module:NAME' (a "
                f"PlantSpec of your own), got {name!r}.")
    _RESOLVED[name] = spec
    return spec


def _named(spec: PlantSpec, name: str) -> PlantSpec:
    """``spec`` under ``name`` (a copy when its own name differs)."""
    return spec if spec.name == name else dataclasses.replace(spec, name=name)


def _from_reference(reference: str) -> PlantSpec:
    if not _REFERENCE.match(reference):
        raise InvalidParameterError(
            "plant", f"plant {reference!r} must read 'package.module:NAME' (a dotted module path, a colon, "
            "an attribute name).")
    module_name, attribute = reference.split(":")
    module = _import(reference, module_name)
    value = module
    for part in attribute.split("."):
        if not hasattr(value, part):
            raise InvalidParameterError(
                "plant", f"plant {reference!r}: module {module_name!r} has no attribute {attribute!r}.")
        value = getattr(value, part)
    if not isinstance(value, PlantSpec):
        raise InvalidParameterError(
            "plant", f"plant {reference!r}: {module_name}.{attribute} is a {type(value).__name__}, not a "
            "PlantSpec (see mosaic_drake.plants.base.PlantSpec).")
    return _named(value, reference)


def _missing(error: ModuleNotFoundError, module_name: str) -> bool:
    """Is the module itself (or a package on its path) what is missing, not something it imports?"""
    missing = error.name or ""
    return bool(missing) and (module_name == missing or module_name.startswith(missing + "."))


def _import(reference: str, module_name: str):
    """Imports ``module_name``; when it is not found, once more with the current folder on ``sys.path``
    (as ``python -m`` has it; the ``mosaic-drake`` script does not), which then stays there."""
    try:
        try:
            return importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            here = os.getcwd()
            if not _missing(exc, module_name) or any(os.path.abspath(p or os.curdir) == here for p in sys.path):
                raise
            sys.path.append(here)
            importlib.invalidate_caches()
            try:
                return importlib.import_module(module_name)
            except ModuleNotFoundError as again:
                if _missing(again, module_name):
                    sys.path.remove(here)
                raise
    except ModuleNotFoundError as exc:
        if _missing(exc, module_name):
            raise InvalidParameterError(
                "plant", f"plant {reference!r}: no module named {module_name!r} (not on sys.path nor in "
                f"the current folder {os.getcwd()}).") from None
        raise InvalidParameterError(
            "plant", f"plant {reference!r}: importing {module_name} failed: {type(exc).__name__}: {exc}") from exc
    except Exception as exc:  # the module itself raised while importing
        raise InvalidParameterError(
            "plant", f"plant {reference!r}: importing {module_name} failed: {type(exc).__name__}: {exc}") from exc


def _from_entry_point(name: str):
    """The plant an installed package declares as entry point ``name`` in :data:`ENTRY_POINT_GROUP`."""
    from importlib.metadata import entry_points

    found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if not found:
        return None
    try:
        value = found[0].load()
    except Exception as exc:
        raise InvalidParameterError(
            "plant", f"plant {name!r}: loading its entry point {found[0].value!r} failed: "
            f"{type(exc).__name__}: {exc}") from exc
    if not isinstance(value, PlantSpec):
        raise InvalidParameterError(
            "plant", f"plant {name!r}: its entry point {found[0].value!r} is a {type(value).__name__}, not a "
            "PlantSpec.")
    return _named(value, name)


def plant_choices() -> str:
    """The shipped plants and the form of one's own, for help texts."""
    return ", ".join(BUILTIN_PLANTS) + " or MODULE:NAME (a PlantSpec of your own)"


__all__ = ["BUILTIN_PLANTS", "ENTRY_POINT_GROUP", "PLANTS", "PlantSpec", "plant_choices", "plant_spec",
           "register_plant"]
