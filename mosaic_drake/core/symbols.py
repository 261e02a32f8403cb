"""Movement as symbols: the dominant module over time (Sec. 2.2, Fig. 6)."""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from .errors import InvalidParameterError, check_finite_array, check_positive


@dataclass(frozen=True)
class SymbolRun:
    """One symbol of a sequence: ``module`` (1-based) was dominant from ``start`` for ``duration`` s."""

    module: int
    start: float
    duration: float


def dominant_modules(lam) -> np.ndarray:
    """The 1-based dominant module argmax_i λ_i per tick; a tie goes to the lowest-numbered module."""
    lam = check_finite_array("lam", lam, (None, None))
    if lam.shape[1] == 0:
        raise InvalidParameterError("lam", "lam must have at least one module column.")
    return np.argmax(lam, axis=1) + 1


def symbol_runs(lam, dt: float, min_duration: float = 0.1) -> list[SymbolRun]:
    """The runs of the dominant module, with runs shorter than ``min_duration`` merged away.

    Rule: take the dominant module per tick (ties to the lowest number); split into runs;
    then, while some run lasts less than ``min_duration`` and more than one run remains, merge the
    shortest such run (the earliest on a tie) into the longer of its neighbours (the earlier on a tie),
    joining neighbours that now name the same module. So a brief flicker never becomes a symbol, and
    A-B-A with a short B becomes A.

    Args:
        lam: responsibilities, shape (ticks, modules), one row per tick of ``dt`` seconds.
        dt: the tick [s], > 0.
        min_duration: the shortest run kept [s], >= 0.
    """
    return runs_of_dominant(dominant_modules(lam), dt, min_duration)


def runs_of_dominant(dominant, dt: float, min_duration: float = 0.1) -> list[SymbolRun]:
    """:func:`symbol_runs` from the 1-based dominant module per tick (as the batched engine records)."""
    dominant = np.asarray(dominant, dtype=int)
    dt = check_positive("dt", dt)
    min_duration = check_positive("min_duration", min_duration, allow_zero=True)
    if dominant.size == 0:
        return []
    change = np.flatnonzero(np.diff(dominant)) + 1
    starts = np.concatenate([[0], change])
    lengths = np.diff(np.concatenate([starts, [dominant.size]]))
    module, start, length = dominant[starts].tolist(), starts.tolist(), lengths.tolist()
    count = len(module)
    prev, after = list(range(-1, count - 1)), list(range(1, count + 1))  # neighbours (-1, len(module): none)
    alive = [True] * count
    min_ticks = min_duration / dt - 1e-9
    # The short runs by (length, start): the shortest first, the earliest on a tie. A run's entry is
    # stale once it has grown or gone (checked when it comes up); a run that grows pushes a new one.
    heap = [(n, s, i) for i, (s, n) in enumerate(zip(start, length)) if n < min_ticks]
    heapq.heapify(heap)
    while heap and count > 1:
        n, s, i = heapq.heappop(heap)
        if not alive[i] or length[i] != n or start[i] != s:
            continue
        left = prev[i] if prev[i] >= 0 else None
        right = after[i] if after[i] < len(module) else None
        target = left if right is None or (left is not None and length[left] >= length[right]) else right
        length[target] += n
        if target == right:
            start[right] = s
        alive[i] = False
        count -= 1
        if left is not None:
            after[left] = after[i]
        if right is not None:
            prev[right] = prev[i]
        if left is not None and right is not None and module[left] == module[right]:  # they now touch
            length[left] += length[right]
            alive[right] = False
            count -= 1
            after[left] = after[right]
            if after[right] < len(module):
                prev[after[right]] = left
            target = left
        if length[target] < min_ticks:
            heapq.heappush(heap, (length[target], start[target], target))
    return [SymbolRun(module=module[i], start=start[i] * dt, duration=length[i] * dt)
            for i in range(len(module)) if alive[i]]


def symbol_sequence(lam, dt: float, min_duration: float = 0.1) -> str:
    """The movement's symbol sequence, e.g. ``"1-2-1-3-4"`` (see :func:`symbol_runs` for the rule)."""
    return "-".join(str(r.module) for r in symbol_runs(lam, dt, min_duration))


def symbols_from_dominant(dominant, dt: float, min_duration: float = 0.1) -> str:
    """:func:`symbol_sequence` from the 1-based dominant module per tick."""
    return "-".join(str(r.module) for r in runs_of_dominant(dominant, dt, min_duration))
