"""The study's claims as the paper states them: the claim functions on cases from the paper's text."""

import pytest

from mosaic_drake.experiments.study import (
    CLAIMS,
    LOOSE_CLAIMS,
    PAPER_SENTENCES,
    has_a_2_before_the_first_3,
    pumps_before_swinging_up,
    rate_rises,
    stops_without_turning,
)

# Sec. 3.2.2's transitions of lambda for R = 0.0009, 0.001 and 0.002 (Fig. 6).
PAPER_FIG6 = ["1-2-1-2-1-3-4-1-3-4-3-4-3-4", "1-2-1-2-1-3-4-1-3-4-3-4", "1-2-1-2-1-2-1-3-4-1-3-4"]


@pytest.mark.parametrize("symbols", PAPER_FIG6 + ["1-2-1-2-1-3-4"])
def test_the_papers_fig6_sequences_pump(symbols):
    assert pumps_before_swinging_up(symbols) and has_a_2_before_the_first_3(symbols)


@pytest.mark.parametrize("symbols, why", [
    ("1-4-2-4-3", "module 4 (upright) acting at the bottom"),
    ("1-2-1-3-4", "one 2: no alternation 'several times'"),
    ("2-1-2-1-3", "does not start 1-2"),
    ("1-2-1-2-1", "never swings up (no 3)"),
    ("1-3-4-3-1-3-4", "no pumping at all"),
    ("", "no symbols"),
])
def test_what_is_not_fig6_pumping(symbols, why):
    assert not pumps_before_swinging_up(symbols), why


def test_the_loose_reading_accepts_what_the_strict_one_refuses():
    assert has_a_2_before_the_first_3("1-4-2-4-3") and not pumps_before_swinging_up("1-4-2-4-3")


def cell(successes, trials=50):
    return {"successes": successes, "trials": trials, "rate": successes / trials}


def test_a_rate_rises_only_when_significantly_higher_and_is_untested_at_the_ceiling():
    assert rate_rises(cell(45), cell(30)) is True       # z = 3.5
    assert rate_rises(cell(33), cell(30)) is False      # higher, not significantly
    assert rate_rises(cell(30), cell(30)) is False      # "rises" is more than "not below"
    assert rate_rises(cell(50), cell(50)) is None       # alone at 50/50 cannot rise
    assert rate_rises(cell(10), cell(30)) is False


def test_fig7_needs_the_teacher_without_a_turn_and_the_learners_reaching_the_goal():
    turned = {False: [True] * 4, True: [False] * 4}
    reached = {False: [True] * 4, True: [True] * 4}
    assert stops_without_turning(turned, reached, teacher_turned=False)
    assert not stops_without_turning(turned, reached, teacher_turned=True)
    # Most learners alone turn link 2 but never reach the goal: the paper's "came to rest at the
    # inversion point" fails, although the looser reading (turns only) would pass.
    assert not stops_without_turning(turned, {False: [False, False, False, True], True: [True] * 4}, False)
    # The imitating learners do not turn, but do not reach the goal either.
    assert not stops_without_turning(turned, {False: [True] * 4, True: [False, False, True, False]}, False)


def test_every_strict_claim_the_paper_states_loosely_quotes_its_sentence_and_keeps_its_loose_variant():
    for claim in ("fig6-pumping", "imitation-raises-rate", "fig7-no-rotation"):
        assert claim in CLAIMS and len(PAPER_SENTENCES[claim].split()) > 10
        assert f"{claim}-loose" in LOOSE_CLAIMS
    assert not set(CLAIMS) & set(LOOSE_CLAIMS)
