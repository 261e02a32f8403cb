"""The study's claims as the paper states them: the claim functions on cases from the paper's text."""

import numpy as np
import pytest

from mosaic_drake.experiments.batch import BatchResult
from mosaic_drake.experiments.claims import CLAIMS, LOOSE_CLAIMS, PAPER_SENTENCES, REGISTRY, Evidence
from mosaic_drake.experiments.paper_claims import (
    fig8,
    has_a_2_before_the_first_3,
    pumps_before_swinging_up,
    rate_rises,
    stops_without_turning,
)
from mosaic_drake.experiments.study import one_hot_share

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


# --- a claim is one declaration -----------------------------------------------------------------

@pytest.fixture
def only_these_claims():
    """The registry emptied for the test (the paper's claims put back after it)."""
    from mosaic_drake.experiments.claims import REGISTRY

    saved = dict(REGISTRY)
    REGISTRY.clear()
    yield REGISTRY
    REGISTRY.clear()
    REGISTRY.update(saved)


def _mostly_succeeds(evidence):
    from mosaic_drake.experiments.claims import Cell

    rate = evidence.rate(Cell(R=0.002, teacher_R=0.002))
    return {"holds": rate["rate"] > 0.5, "rate": rate["rate"], "ci": rate["ci"]}


def test_a_claim_declared_here_is_registered_and_scored_by_the_study(tmp_path, only_these_claims):
    from mosaic_drake.experiments.claims import Cell, Claim, register_claim
    from mosaic_drake.experiments.study import LITERAL, StudySettings, report_markdown, run_study

    register_claim(Claim("imitating-the-fig7-teacher-works", "imitating the R = 0.002 teacher, R = 0.002 from "
                         "π/12 mostly succeeds", (Cell(R=0.002, teacher_R=0.002),), _mostly_succeeds))
    register_claim(Claim("alone-rate", "reported, not scored", (Cell(R=0.002),),
                         lambda evidence: {"holds": True, "rate": evidence.rate(Cell(R=0.002))["rate"]}, scored=False))
    study = run_study([LITERAL], StudySettings(trials=2, candidates=3, duration=20.0), tmp_path, workers=1)
    reading, = study["readings"]
    mine, reported = reading["claims"]
    assert (mine["id"], mine["scored"], reported["id"], reported["scored"]) == (
        "imitating-the-fig7-teacher-works", True, "alone-rate", False)
    assert 0.0 <= mine["rate"] <= 1.0 and mine["ci"][0] <= mine["rate"] <= mine["ci"][1]
    assert reading["score"] == int(mine["holds"])  # the unscored one does not count
    assert set(reading["cells"]) == {"R=0.002 from 0.2618 imitating R=0.002", "R=0.002 from 0.2618"}
    assert list(reading["teachers"]) == ["0.002"]
    assert "`imitating-the-fig7-teacher-works`" in report_markdown(study)


def test_a_new_claim_makes_a_stored_reading_stale(only_these_claims):
    from mosaic_drake.experiments.claims import Cell, Claim, register_claim, unregister_claim
    from mosaic_drake.experiments.study import LITERAL, StudySettings, reading_key

    settings = StudySettings(trials=2)
    before = reading_key(LITERAL, settings)
    register_claim(Claim("x", "x", (Cell(R=0.002),), _mostly_succeeds))
    assert reading_key(LITERAL, settings) != before
    unregister_claim("x")
    assert reading_key(LITERAL, settings) == before


@pytest.mark.parametrize("fields, parameter", [
    (dict(id="two words"), "id"),
    (dict(id=""), "id"),
    (dict(cells=()), "cells"),
    (dict(cells=[0.002]), "cells"),
    (dict(score="not callable"), "score"),
])
def test_a_malformed_claim_is_refused_by_name(fields, parameter):
    from mosaic_drake.core.errors import InvalidParameterError
    from mosaic_drake.experiments.claims import Cell, Claim

    values = dict(id="ok", checks="ok", cells=(Cell(R=0.002),), score=_mostly_succeeds)
    values.update(fields)
    with pytest.raises(InvalidParameterError) as info:
        Claim(**values)
    assert info.value.parameter == parameter


def test_a_claim_id_is_registered_once_and_a_cell_is_checked(only_these_claims):
    from mosaic_drake.core.errors import InvalidParameterError
    from mosaic_drake.experiments.claims import Cell, Claim, register_claim, unregister_claim

    register_claim(Claim("once", "once", (Cell(R=0.002),), _mostly_succeeds))
    with pytest.raises(InvalidParameterError, match="already registered") as info:
        register_claim(Claim("once", "again", (Cell(R=0.002),), _mostly_succeeds))
    assert info.value.parameter == "claim"
    with pytest.raises(InvalidParameterError) as info:
        unregister_claim("never")
    assert info.value.parameter == "claim_id"
    for bad, parameter in ((dict(R=-1.0), "R"), (dict(R=0.002, teacher_R=0.0), "teacher_R"),
                           (dict(R=0.002, start=[0.1, 0, 0, 0]), "start")):
        with pytest.raises(InvalidParameterError) as info:
            Cell(**bad)
        assert info.value.parameter == parameter


def test_a_readings_key_is_the_same_in_every_process():
    # A rerun in a new process must find the stored readings: no address or other per-process value in
    # the key (the paper's claims' score functions hold nested code objects and closures).
    import subprocess
    import sys

    from mosaic_drake.experiments.study import LITERAL, StudySettings, reading_key

    script = ("from mosaic_drake.experiments.study import LITERAL, StudySettings, reading_key\n"
              "print(reading_key(LITERAL, StudySettings()))")
    keys = {subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout.strip()
            for _ in range(2)}
    assert keys == {reading_key(LITERAL, StudySettings())}


def test_a_study_of_another_plant_scores_that_plants_claims_and_not_the_papers(tmp_path, only_these_claims):
    import math

    from mosaic_drake.core.errors import InvalidParameterError
    from mosaic_drake.experiments.claims import Cell, Claim, register_claim
    from mosaic_drake.experiments.study import LITERAL, StudySettings, run_study

    alone = Cell(R=0.01)  # from the pendulum's own start: it has no imitation start, so its default, π/6
    register_claim(Claim("pendulum-swings-up", "the pendulum alone swings up from π/6", (alone,),
                         lambda evidence: {"holds": evidence.rate(alone)["rate"] > 0.5,
                                           "trials": evidence.rate(alone)["trials"]}, plant="pendulum"))
    register_claim(Claim("acrobot-only", "never scored here", (Cell(R=0.002),),
                         lambda evidence: {"holds": True}, plant="acrobot"))
    study = run_study([LITERAL], StudySettings(plant="pendulum", trials=2, duration=20.0), tmp_path, workers=1)
    reading, = study["readings"]
    assert [c["id"] for c in reading["claims"]] == ["pendulum-swings-up"]
    assert reading["claims"][0]["trials"] == 2
    assert list(reading["cells"]) == [f"R=0.01 from {math.pi / 6:.4g}"]
    only_these_claims.pop("pendulum-swings-up")
    with pytest.raises(InvalidParameterError, match="no registered claim is the pendulum's") as info:
        run_study([LITERAL], StudySettings(plant="pendulum", trials=2, duration=20.0), tmp_path / "b", workers=1)
    assert info.value.parameter == "plant"


def test_a_cell_start_must_fit_the_plant():
    from mosaic_drake.core.errors import InvalidParameterError
    from mosaic_drake.experiments.claims import Cell
    from mosaic_drake.plants import plant_spec

    pendulum = plant_spec("pendulum")
    assert Cell(R=0.01).on(pendulum).start == tuple(pendulum.default_initial_state)
    assert Cell(R=0.01).on(plant_spec("acrobot")).start == tuple(plant_spec("acrobot").imitation_start)
    with pytest.raises(InvalidParameterError, match="2 states") as info:
        Cell(R=0.01, start=(0.1, 0.0, 0.0, 0.0)).on(pendulum)
    assert info.value.parameter == "start"


OUTSIDE_PLANT_WITH_A_CLAIM = '''
import dataclasses
from mosaic_drake.experiments.claims import Cell, Claim, register_claim
from mosaic_drake.plants import plant_spec

PLANT = dataclasses.replace(plant_spec("pendulum"), name="my-pendulum")  # known as my_pendulum:PLANT
ALONE = Cell(R=0.01)
register_claim(Claim("my-pendulum-swings-up", "the pendulum alone swings up", (ALONE,),
                     lambda evidence: {"holds": evidence.rate(ALONE)["rate"] > 0.5}, plant="my_pendulum:PLANT"))
'''


def test_study_plant_scores_the_claims_an_outside_plants_module_registers(tmp_path):
    import json
    import os
    import subprocess
    import sys

    (tmp_path / "my_pendulum.py").write_text(OUTSIDE_PLANT_WITH_A_CLAIM)
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    proc = subprocess.run([sys.executable, "-m", "mosaic_drake", "study", "--plant", "my_pendulum:PLANT",
                           "--trials", "2", "--duration", "3", "--workers", "1", "--no-progress", "--json",
                           "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr
    study = json.loads((tmp_path / "o" / "study.json").read_text())
    assert {c["id"] for reading in study["readings"] for c in reading["claims"]} == {"my-pendulum-swings-up"}
    assert len(study["readings"]) == 11  # the quick grid


def test_fig7s_second_learner_runs_as_the_paper_runs_it():
    # "the authors then had the acrobot perform the swing-up task for R = 0.002 (equivalent) and
    # R = 0.0035 (slightly different)", both imitating the R = 0.002 teacher from π/12.
    import math

    from mosaic_drake.experiments import paper_claims  # noqa: F401  (registers them)
    from mosaic_drake.experiments.claims import REGISTRY

    claim = REGISTRY["fig7-no-rotation-0.0035"]
    assert not claim.scored and claim.plant == "acrobot" and "0.0035" in claim.sentence
    assert {(c.R, c.teacher_R, c.start[0]) for c in claim.cells} == {(0.0035, None, math.pi / 12),
                                                                    (0.0035, 0.002, math.pi / 12)}


def test_a_claim_with_imitation_is_scored_on_another_plant(only_these_claims, tmp_path):
    """The pendulum imitating its own teacher: the study observes that teacher with the pendulum's modules
    (it once observed with the acrobot's and refused the teacher)."""
    from mosaic_drake.experiments.claims import Cell, Claim, register_claim
    from mosaic_drake.experiments.study import LITERAL, StudySettings, run_study
    from mosaic_drake.plants import plant_spec

    R = plant_spec("pendulum").default_R
    imitating = Cell(R=R, teacher_R=R)
    register_claim(Claim("pendulum-imitates", "the pendulum imitating its teacher swings up", (imitating,),
                         lambda evidence: {"holds": evidence.rate(imitating)["rate"] > 0.5}, plant="pendulum"))
    study = run_study([LITERAL], StudySettings(plant="pendulum", trials=2, duration=10.0), tmp_path, workers=1)
    reading, = study["readings"]
    assert "error" not in reading, reading.get("error")
    assert [c["id"] for c in reading["claims"]] == ["pendulum-imitates"]
    assert reading["cells"][imitating.on(plant_spec("pendulum")).label()]["trials"] == 2


def _runs(*pairs):
    """Batch results from (symbols, success, peak torque) triples."""
    return [BatchResult(success=ok, stays=ok, time_to_goal=1.0 if ok else None, peak_torque=peak,
                        final_state=(0.0,) * 4, symbols=symbols) for symbols, ok, peak in pairs]


def _evidence(cell, runs):
    return Evidence({cell: runs}, {}, len(runs), lambda c: c)


def test_the_kick_mechanism_counts_the_runs_that_start_1_4_and_what_became_of_them():
    cell = fig8(0.005, False)
    runs = _runs(("1-4-3-4", True, 790.0), ("1-4-2-4", False, 800.0), ("1-4-3-4", True, 780.0), ("1-2-1-3", False, 90.0))
    numbers = REGISTRY["mechanism-kick-0.005"].score(_evidence(cell, runs))
    assert numbers["holds"] and numbers["share_starting_1_4"] == 0.75
    assert numbers["success_of_those"] == pytest.approx(2 / 3) and numbers["success_of_the_others"] == 0.0
    assert numbers["median_peak_torque_of_those"] == 790.0
    assert not REGISTRY["mechanism-kick-0.005"].score(_evidence(cell, runs[2:]))["holds"]  # 1 of 2: not most


def test_the_trap_mechanism_counts_the_runs_that_end_on_module_2_without_the_goal():
    cell = fig8(0.01, False)
    runs = _runs(("1-2", False, 0.0), ("1-2-1-2", False, 0.0), ("1-2-3-4-3-2", True, 0.0), ("1-3", False, 0.0))
    numbers = REGISTRY["mechanism-trap-0.01"].score(_evidence(cell, runs))
    assert numbers["share_ending_on_2_without_goal"] == 0.5 and not numbers["holds"]  # a success does not count
    assert not REGISTRY["mechanism-trap-0.01"].scored and not REGISTRY["mechanism-kick-0.005"].scored


def test_the_one_hot_share_counts_the_ticks_whose_largest_responsibility_exceeds_0_99():
    lam = np.array([[1.0, 0.0], [0.995, 0.005], [0.99, 0.01], [0.5, 0.5]])
    assert one_hot_share(lam) == 0.5
