"""Imitation by symbols: a belief over the positions of the recognized symbol sequence gives log λ̂
(:class:`~mosaic_drake.core.symbolic.SymbolicBelief`)."""

from ...core.symbolic import SymbolicBelief, symbolic_schedule
from . import PriorSpec


def _payload(observation, *, dt, min_symbol_duration):
    symbols, durations = symbolic_schedule(observation.log_lam, dt, min_symbol_duration)
    return (tuple(symbols.tolist()), tuple(durations.tolist()))


def _per_trial(payload, *, dt, sigma, num_modules):
    return SymbolicBelief(payload[0], payload[1], num_modules, dt=dt, sigma=sigma)


def _batch(payload):
    return ("schedule", payload)


PRIOR = PriorSpec(name="symbolic", help="a belief that follows the recognized symbol sequence",
                  payload=_payload, per_trial=_per_trial, batch=_batch)
