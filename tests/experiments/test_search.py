"""The reading search (``study --search``): Optuna's TPE over the readings, resumable, never scoring a
reading twice, the best re-run at more trials."""

import json
from dataclasses import asdict

import pytest

optuna = pytest.importorskip("optuna")

from mosaic_drake.experiments import study as study_module  # noqa: E402
from mosaic_drake.experiments.search import SPACE, objective, run_search, search_report  # noqa: E402
from mosaic_drake.experiments.study import LITERAL, Reading, StudySettings  # noqa: E402

from .test_study import _stand_in_reading  # noqa: E402


def _stand_in_with_margins(reading, settings):
    result = _stand_in_reading(reading, settings)
    for c in result["claims"]:
        c["scored"] = True
        c["margin"] = 1.0 if c["holds"] else round(c["rate"] * 0.99, 6)
    return result


@pytest.fixture
def counted(monkeypatch):
    ran = []
    monkeypatch.setattr(study_module, "run_reading",
                        lambda reading, settings: ran.append((reading, settings.trials)) or _stand_in_with_margins(reading, settings))
    return ran


def test_the_objective_ranks_by_score_and_breaks_ties_by_margin():
    claims = lambda *c: [{"id": str(k), "holds": h, "scored": True, "margin": m} for k, (h, m) in enumerate(c)]
    two = {"score": 2, "claims": claims((True, 1), (True, 1), (False, 0.98), (False, 0.98))}
    one_close = {"score": 1, "claims": claims((True, 1), (False, 0.99), (False, 0.99), (False, 0.99))}
    one_far = {"score": 1, "claims": claims((True, 1), (False, 0.1), (False, 0.1), (False, 0.1))}
    assert objective(two) > objective(one_close) > objective(one_far) >= 1


def test_a_search_draws_from_the_space_scores_each_reading_once_and_re_runs_the_best(tmp_path, counted):
    search = run_search(12, StudySettings(trials=5), tmp_path, top=2, confirm_trials=40, workers=1)
    searched = [r for r, trials in counted if trials == 5]
    assert len(searched) == len(set(searched)) == len(search["readings"])  # each distinct reading once
    assert search["searched"] == 12
    for r in search["readings"]:
        assert all(r["params"][k] in values for k, values in SPACE.items())
    best = sorted(search["readings"], key=lambda r: -r["objective"])[:2]
    assert [r for r, trials in counted if trials == 40] == [Reading(**b["params"]) for b in best]
    as_text = lambda rows: sorted(json.dumps(r["params"], sort_keys=True) for r in rows)
    assert as_text(search["top"]) == as_text(best)
    assert [t["objective"] for t in search["top"]] == sorted((t["objective"] for t in search["top"]), reverse=True)
    report = search_report(search)
    assert "# Reading search" in report and "re-run at 40 trials per cell" in report
    assert "No reading searched reproduces:" in report
    # Each claim's best reading anywhere, with its numbers at the search's trials per cell.
    for claim in {c["id"] for r in search["readings"] for c in r["claims"]}:
        line = next(line for line in report.splitlines() if line.startswith(f"- `{claim}`: holds in"))
        assert "best margin" in line and "at 5 trials per cell" in line and "'rate'" in line


def test_an_interrupted_search_resumes_with_the_readings_of_an_uninterrupted_one(tmp_path, counted, monkeypatch):
    whole = run_search(10, StudySettings(trials=3), tmp_path / "whole", top=1, confirm_trials=3, workers=1)
    calls = {"n": 0}
    real = study_module.run_reading

    def dies_at_the_seventh(reading, settings):
        calls["n"] += 1
        if calls["n"] == 7:
            raise KeyboardInterrupt
        return real(reading, settings)

    monkeypatch.setattr(study_module, "run_reading", dies_at_the_seventh)
    with pytest.raises(KeyboardInterrupt):
        run_search(10, StudySettings(trials=3), tmp_path / "cut", top=1, confirm_trials=3, workers=1)
    monkeypatch.setattr(study_module, "run_reading", real)
    resumed = run_search(10, StudySettings(trials=3), tmp_path / "cut", top=1, confirm_trials=3, workers=1)
    assert [r["params"] for r in resumed["readings"]] == [r["params"] for r in whole["readings"]]
    assert resumed["top"] == whole["top"]


def test_a_search_folder_of_other_settings_is_refused(tmp_path, counted):
    from mosaic_drake.core.errors import InvalidParameterError

    run_search(2, StudySettings(trials=3), tmp_path, top=1, confirm_trials=3, workers=1)
    with pytest.raises(InvalidParameterError) as info:
        run_search(2, StudySettings(trials=4), tmp_path, top=1, confirm_trials=3, workers=1)
    assert info.value.parameter == "out_dir"


def test_the_command_line_refuses_a_bad_search_count():
    from ..cli.test_cli import cli

    proc = cli("study", "--search", "0")
    assert proc.returncode != 0 and "--search" in proc.stderr, proc.stderr


def test_the_report_lists_what_is_reported_not_scored_and_the_mechanisms_across_the_search():
    def result(kick, one_hot):
        claims = [{"id": "fails-alone-0.005", "holds": not kick, "scored": True, "margin": 0.5, "rate": 0.4},
                  {"id": "mechanism-kick-0.005", "holds": kick, "scored": False, "margin": 1.0,
                   "share_starting_1_4": 0.8 if kick else 0.1}]
        return {"params": asdict(LITERAL), "claims": claims, "score": int(not kick), "cells": {},
                "teachers": {}, "one_hot": {"0.001 by 0.002": one_hot}}

    readings = [result(True, 0.98), result(False, 0.5), result(True, 0.9)]
    search = {"settings": asdict(StudySettings(trials=50)), "searched": 3, "readings": readings,
              "confirm_trials": 200, "top": readings[:1]}
    report = search_report(search)
    top = report.split("## Each claim's best")[0]
    assert "Reported, not scored:" in top and "`mechanism-kick-0.005` holds: {'share_starting_1_4': 0.8}" in top
    assert "{'0.001 by 0.002': 0.98}" in top
    mechanisms = report.split("## Reported, not scored, across the search")[1]
    assert "`mechanism-kick-0.005`" in mechanisms and "holds in 2 of 3 readings" in mechanisms
    assert "median 90.0%" in mechanisms and "from 50.0% to 98.0%" in mechanisms
