"""symbol_sequence: the dominant module per tick, short runs merged, repeats collapsed."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mosaic_drake.core.errors import InvalidParameterError
from mosaic_drake.core.symbols import symbol_runs, symbol_sequence


def one_hot(sequence, n=4):
    lam = np.full((len(sequence), n), 0.01)
    lam[np.arange(len(sequence)), np.array(sequence) - 1] = 1.0
    return lam


def test_collapses_repeats():
    assert symbol_sequence(one_hot([1] * 30 + [3] * 30 + [4] * 30), 0.01) == "1-3-4"


def test_merges_a_short_run_and_joins_its_neighbours():
    # 5 ticks of module 2 = 0.05 s < 0.1 s: gone, and the two runs of 1 become one.
    assert symbol_sequence(one_hot([1] * 30 + [2] * 5 + [1] * 30 + [4] * 20), 0.01) == "1-4"


def test_a_short_run_between_different_neighbours_joins_the_longer():
    runs = symbol_runs(one_hot([1] * 40 + [2] * 5 + [3] * 20), 0.01)
    assert [r.module for r in runs] == [1, 3]
    assert runs[0].duration == pytest.approx(0.45)


def test_runs_exactly_min_duration_are_kept():
    assert symbol_sequence(one_hot([1] * 10 + [2] * 10 + [1] * 10), 0.01) == "1-2-1"


def test_handles_many_modules():
    seq = [7] * 20 + [12] * 20 + [1] * 20
    assert symbol_sequence(one_hot(seq, n=12), 0.01) == "7-12-1"


def test_ties_go_to_the_lowest_module():
    lam = np.tile([0.4, 0.1, 0.4, 0.1], (20, 1))
    assert symbol_sequence(lam, 0.01) == "1"


def test_a_run_shorter_than_min_duration_alone_is_kept():
    assert symbol_sequence(one_hot([2, 2, 2]), 0.01) == "2"


def test_min_duration_zero_keeps_every_run():
    assert symbol_sequence(one_hot([1, 2, 1, 3]), 0.01, min_duration=0) == "1-2-1-3"


@given(st.lists(st.integers(1, 5), min_size=1, max_size=300), st.floats(0.0, 0.5))
def test_properties(sequence, min_duration):
    runs = symbol_runs(one_hot(sequence, n=5), 0.01, min_duration)
    modules = [r.module for r in runs]
    assert all(a != b for a, b in zip(modules, modules[1:]))
    assert set(modules) <= set(sequence)
    assert sum(r.duration for r in runs) == pytest.approx(len(sequence) * 0.01)
    if len(runs) > 1:
        assert all(r.duration >= min_duration - 1e-9 for r in runs)


@pytest.mark.parametrize(
    "lam, dt, name, says",
    [(np.zeros(4), 0.01, "lam", r"must have shape \(any, any\)"),
     (np.full((3, 2), np.nan), 0.01, "lam", "must be finite"),
     (np.ones((3, 2)), 0.0, "dt", "must be finite and > 0")],
)
def test_bad_input_raises(lam, dt, name, says):
    with pytest.raises(InvalidParameterError, match=f"^{name} {says}") as info:
        symbol_sequence(lam, dt)
    assert info.value.parameter == name


def _rule_as_written(dominant, min_ticks):
    """The merge rule step by step, as the docstring states it: while some run is short and more than one
    remains, merge the shortest (the earliest on a tie) into the longer neighbour (the earlier on a tie),
    then join neighbours that name the same module. Returns (module, first tick, ticks) per run."""
    runs = []
    for k, m in enumerate(dominant):
        if runs and runs[-1][0] == m:
            runs[-1][2] += 1
        else:
            runs.append([m, k, 1])
    while len(runs) > 1:
        short = [i for i, r in enumerate(runs) if r[2] < min_ticks]
        if not short:
            break
        i = min(short, key=lambda j: (runs[j][2], j))
        left = runs[i - 1] if i > 0 else None
        right = runs[i + 1] if i + 1 < len(runs) else None
        target = left if right is None or (left is not None and left[2] >= right[2]) else right
        target[2] += runs[i][2]
        if target is right:
            right[1] = runs[i][1]
        del runs[i]
        joined = [runs[0]]
        for r in runs[1:]:
            if r[0] == joined[-1][0]:
                joined[-1][2] += r[2]
            else:
                joined.append(r)
        runs = joined
    return [tuple(r) for r in runs]


@given(st.lists(st.integers(1, 4), min_size=1, max_size=400), st.integers(0, 30))
def test_the_runs_are_the_rule_as_written(sequence, min_ticks):
    runs = symbol_runs(one_hot(sequence), 0.01, min_ticks * 0.01)
    got = [(r.module, round(r.start / 0.01), round(r.duration / 0.01)) for r in runs]
    assert got == _rule_as_written(sequence, min_ticks - 1e-9)


def test_a_long_chattering_run_merges_as_the_rule_says():
    # 3,000 ticks alternating every tick: 3,000 runs of one tick each, merged pairwise over many rounds.
    chatter = np.tile([1, 2, 3, 4], 750)
    runs = symbol_runs(one_hot(chatter), 0.01, 0.1)
    assert [(r.module, round(r.start / 0.01), round(r.duration / 0.01)) for r in runs] == \
        _rule_as_written(chatter.tolist(), 10 - 1e-9)
