"""The priors of imitation: one file each, every one defining ``PRIOR``, a :class:`PriorSpec`.

A prior turns an observation of the teacher (λ_obs over time, :class:`~mosaic_drake.experiments.observe.Observation`)
into what the learner's mixer takes as log λ̂ (Eq. 4), on either engine. :data:`PRIORS` maps each
prior's name to its spec; it is found by listing this package, so a new prior is one new file here: the
command line's ``--prior`` choices, the configs' checks, :func:`~mosaic_drake.experiments.imitate.imitate`,
the sweep and the study all read it.
"""

import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass

from ...core.errors import InvalidParameterError


@dataclass(frozen=True)
class PriorSpec:
    """One kind of prior.

    Attributes:
        name: what ``--prior`` and the configs call it.
        help: one line for ``--help``.
        payload: ``payload(observation, *, dt, min_symbol_duration)``: what the prior keeps of an
            observation, picklable (worker processes receive it); None when it keeps nothing.
        per_trial: ``per_trial(payload, *, dt, sigma, num_modules)``: the prior of
            :class:`~mosaic_drake.experiments.swingup.SwingUpRunner` (a Drake trajectory of log λ̂(t),
            a :class:`~mosaic_drake.core.symbolic.SymbolicBelief`, or None: no prior, Eq. 1).
        batch: ``batch(payload)``: what the batched engine's trial takes: ``("table", log λ̂ per tick
            (ticks, n))``, ``("schedule", (symbols, durations))`` or None (no prior).
    """

    name: str
    help: str
    payload: Callable
    per_trial: Callable
    batch: Callable


def _discover() -> dict:
    found = {}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        spec = getattr(importlib.import_module(f"{__name__}.{info.name}"), "PRIOR", None)
        if isinstance(spec, PriorSpec):
            found[spec.name] = spec
    return found


#: The priors by name: the paper's (``time``) first.
PRIORS: dict = dict(sorted(_discover().items(), key=lambda kv: kv[0] != "time"))


def batch_priors(forms: dict) -> tuple[list, dict]:
    """What the batched engine takes from each cell's :attr:`PriorSpec.batch` form (``forms``: a key per
    cell, its form or None for no prior): the log-prior tables, in the order of ``forms``, and per key
    the fields of its trials' :class:`~mosaic_drake.systems.batched.BatchTrial` (``prior=`` its table's
    index, ``schedule=``, or none)."""
    tabled = [key for key, form in forms.items() if form is not None and form[0] == "table"]
    fields = {key: {} if form is None else {"prior": tabled.index(key)} if form[0] == "table"
              else {"schedule": form[1]} for key, form in forms.items()}
    return [forms[key][1] for key in tabled], fields


def prior_spec(name) -> PriorSpec:
    """The prior called ``name``.

    Raises:
        InvalidParameterError (``prior``): no prior has that name.
    """
    if isinstance(name, PriorSpec):
        return name
    if not isinstance(name, str) or name not in PRIORS:
        raise InvalidParameterError("prior", f"prior must be one of {', '.join(PRIORS)}, got {name!r}.")
    return PRIORS[name]


__all__ = ["PRIORS", "PriorSpec", "batch_priors", "prior_spec"]
