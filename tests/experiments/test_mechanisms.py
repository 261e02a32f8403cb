"""The mechanism figures of a reading search: a PNG per top reading, linked from the report under its
reading, its panels the runs of the paper's Figs. 6 and 7 titled with their own symbols; never over a
user's file; none for another plant."""

import re
from dataclasses import asdict, replace

import numpy as np
import pytest

from mosaic_drake.core.errors import InvalidParameterError
from mosaic_drake.core.symbols import symbol_sequence
from mosaic_drake.experiments import paper_claims
from mosaic_drake.experiments.imitate import imitate
from mosaic_drake.experiments.mechanisms import (figure_mechanisms, figure_paths, is_mechanism_figure,
                                                 mechanism_runs, write_mechanism_figures)
from mosaic_drake.experiments.search import search_report
from mosaic_drake.experiments.study import LITERAL, StudySettings, swingup_config
from mosaic_drake.experiments.swingup import SwingUpRunner
from mosaic_drake.storage.teacher import Teacher

#: Seed 10000 of the literal reading's R = 0.002 teacher reaches the goal within 6 s.
SETTINGS = StudySettings(trials=1, duration=6.0)
SHORT = StudySettings(trials=1, duration=2.0)
TEACHER_SEED = 10_000
ERROR = "None of the 10 teacher candidates swung up and stayed up (a stand-in)"


def _result(reading=LITERAL, teacher=True):
    claims = [{"id": "fig6-pumping", "holds": False, "scored": True, "margin": 0.25, "rate": 0.1},
              {"id": "imitation-rescues", "holds": True, "scored": True, "margin": 1.0, "rate": 0.9}]
    result = {"params": asdict(reading), "claims": claims, "score": 1, "cells": {}}
    if teacher:
        result["teachers"] = {"0.002": {"R": 0.002, "seed": TEACHER_SEED}}
    else:
        result.update(teachers={}, error=ERROR)
    return result


def _search(settings, top):
    return {"settings": asdict(settings), "searched": len(top), "readings": top, "confirm_trials": 200, "top": top}


def _titles(fig):
    """The panel titles, in the figure's order (each panel's upper axes carries its title)."""
    return [ax.get_title() for ax in fig.axes if ax.get_title()]


def _symbols(title):
    match = re.search(r"symbols ([0-9-]*);", title)
    return None if match is None else match.group(1)


def _alone(settings, R, start, seed):
    """The run as the paper's text describes it, made here from the public pieces: the reading's config
    at R from ``start``, with the batched engine's noise draws for ``seed``."""
    config = replace(swingup_config(LITERAL, settings, R, start), noise_source="numpy", seed=seed)
    return SwingUpRunner(config).run()


def test_the_figure_has_a_panel_per_run_of_figs_6_and_7_titled_with_that_runs_symbols():
    fig = figure_mechanisms(LITERAL, SETTINGS, _result())
    titles = _titles(fig)
    assert len(titles) == 6 and len(fig.axes) == 12  # each panel: θ1, θ2 above, λ below
    assert [t.split(":")[0] for t in titles] == ["Fig. 6"] * 3 + ["Fig. 7"] * 3
    # The truth, run independently: Fig. 6's learners alone from π/6, Fig. 7's teacher (its seed the
    # study's), the learner alone from π/12 and the same learner imitating that teacher (imitate()).
    dt, shortest = 0.01, 0.1
    fig6 = [_alone(SETTINGS, R, paper_claims.TEACHER_START, SETTINGS.seed) for R in paper_claims.FIG6_R]
    teacher = _alone(SETTINGS, 0.002, None, TEACHER_SEED)
    alone = _alone(SETTINGS, 0.002, paper_claims.LEARNER_START, SETTINGS.seed)
    learner = replace(swingup_config(LITERAL, SETTINGS, 0.002, paper_claims.LEARNER_START), noise_source="numpy",
                      seed=SETTINGS.seed)
    imitating = imitate(Teacher.from_result(teacher), config=learner, prior="time").swingup
    truth = [symbol_sequence(run.lam, dt, shortest) for run in [*fig6, teacher, alone, imitating]]
    assert [_symbols(t) for t in titles] == truth
    assert f"seed {TEACHER_SEED}" in titles[3] and teacher.success  # the teacher the figure imitates succeeds
    assert all(f"seed {SETTINGS.seed}" in t for k, t in enumerate(titles) if k != 3)
    for R, title in zip(paper_claims.FIG6_R, titles):
        assert f"R = {R:g} alone from θ1 = π/6" in title
    assert "from θ1 = π/12" in titles[4] and "imitating" in titles[5]


def test_the_runs_symbols_are_those_of_their_own_lambda():
    runs = mechanism_runs(LITERAL, SHORT, _result())
    assert len(runs) == 6 and all(run.result is not None for run in runs)
    for run in runs:
        assert run.result.symbols == symbol_sequence(run.result.lam, 0.01, 0.1)
        assert run.result.x.shape[0] == run.result.lam.shape[0] == round(SHORT.duration / 0.01)
    assert runs[5].observed is not None and runs[5].observed.shape[1] == runs[5].result.lam.shape[1]
    assert np.allclose(runs[5].observed.sum(axis=1), 1.0)  # λ_obs, a distribution per tick


def test_without_a_teacher_the_teacher_and_imitation_panels_say_why():
    fig = figure_mechanisms(LITERAL, SHORT, _result(teacher=False))
    titles = _titles(fig)
    assert len(titles) == 6
    assert [_symbols(t) is not None for t in titles] == [True, True, True, False, True, False]
    notes = [text.get_text() for ax in fig.axes for text in ax.texts]
    assert len(notes) == 2 and all("teacher candidates" in " ".join(n.split()) for n in notes)


def test_each_top_reading_gets_a_png_the_report_links_under_its_section(tmp_path):
    top = [_result(), _result(replace(LITERAL, sigma=2.0), teacher=False)]
    search = _search(SHORT, top)
    (tmp_path / "notes.txt").write_text("mine")
    paths = write_mechanism_figures(search, tmp_path)
    assert paths == [tmp_path / "top_1.png", tmp_path / "top_2.png"]
    assert sorted(tmp_path.glob("*.png")) == paths
    from matplotlib.image import imread

    for path in paths:
        assert path.read_bytes().startswith(b"\x89PNG\r\n\x1a\n") and path.stat().st_size > 0
        pixels = imread(path)
        assert pixels.ndim == 3 and pixels.shape[0] > 100 and pixels.shape[1] > 100
        assert pixels.std() > 0  # not a blank image
        assert is_mechanism_figure(path)
    report = search_report(search, figures=paths)
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert links == ["top_1.png", "top_2.png"]  # exactly the files written, by relative name
    sections = re.split(r"^## ", report, flags=re.M)
    for rank, link in enumerate(links, 1):
        section = next(s for s in sections if s.startswith(f"{rank}. "))
        assert f"]({link})" in section
    # A rerun (the search resumed) rewrites its own figures.
    before = paths[0].read_bytes()
    assert write_mechanism_figures(search, tmp_path) == paths
    assert is_mechanism_figure(paths[0]) and len(paths[0].read_bytes()) == len(before)
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_a_report_without_figures_is_as_before_and_a_wrong_count_is_refused():
    search = _search(SHORT, [_result(), _result()])
    report = search_report(search)
    assert "![" not in report and "figure" not in report.lower()
    with pytest.raises(InvalidParameterError) as info:
        search_report(search, figures=["top_1.png"])
    assert info.value.parameter == "figures"


@pytest.mark.parametrize("kind", ["text", "picture", "folder"])
def test_a_file_that_is_not_such_a_figure_is_never_overwritten(tmp_path, kind):
    search = _search(SHORT, [_result(), _result()])
    target = tmp_path / "top_2.png"
    if kind == "text":
        target.write_text("my notes")
    elif kind == "picture":  # a PNG of the user's, without the figures' mark
        from matplotlib.figure import Figure

        fig = Figure()
        fig.subplots().plot([0, 1])
        fig.savefig(target, format="png")
    else:
        target.mkdir()
    before = None if kind == "folder" else target.read_bytes()
    with pytest.raises(InvalidParameterError) as info:
        write_mechanism_figures(search, tmp_path)
    assert info.value.parameter == "out_dir" and "top_2.png" in str(info.value)
    assert not (tmp_path / "top_1.png").exists()  # refused before any figure is drawn
    if before is not None:
        assert target.read_bytes() == before
    with pytest.raises(InvalidParameterError, match="top_2.png is a") as info:
        figure_paths(tmp_path, 2)
    assert info.value.parameter == "out_dir"
    assert figure_paths(tmp_path, 1) == [tmp_path / "top_1.png"]


def test_no_figure_for_another_plant(tmp_path):
    settings = replace(SHORT, plant="pendulum")
    search = _search(settings, [_result()])
    assert write_mechanism_figures(search, tmp_path) == []
    assert not list(tmp_path.iterdir())
    report = search_report(search, figures=[])
    assert "![" not in report
    line = next(line for line in report.splitlines() if line.startswith("No mechanism figure"))
    assert "acrobot" in line and "pendulum" in line
    with pytest.raises(InvalidParameterError) as info:
        figure_mechanisms(LITERAL, settings, _result())
    assert info.value.parameter == "settings"


def test_bad_input_is_refused_by_name(tmp_path):
    cases = [(("literal", SHORT, _result()), "reading"), ((LITERAL, asdict(SHORT), _result()), "settings"),
             ((LITERAL, SHORT, [_result()]), "result"),
             ((LITERAL, SHORT, dict(_result(), teachers={"0.002": {"seed": "10000"}})), "result"),
             ((LITERAL, SHORT, dict(_result(), teachers=[1])), "result")]
    for args, parameter in cases:
        with pytest.raises(InvalidParameterError) as info:
            mechanism_runs(*args)
        assert info.value.parameter == parameter, args
    with pytest.raises(InvalidParameterError) as info:
        figure_mechanisms(LITERAL, SHORT, _result(), runs=[])
    assert info.value.parameter == "runs"
    for search in ({"top": 1}, [], {"settings": {"trials": "many"}, "top": []},
                   {"settings": asdict(SHORT), "top": [{"params": {"sigma2": 1}}]}):
        with pytest.raises(InvalidParameterError) as info:
            write_mechanism_figures(search, tmp_path)
        assert info.value.parameter == "search", search
    with pytest.raises(InvalidParameterError) as info:
        figure_paths(tmp_path, -1)
    assert info.value.parameter == "count"


def test_the_command_line_refuses_a_users_file_at_a_figures_path_before_searching(tmp_path):
    pytest.importorskip("optuna")
    from ..cli.test_cli import cli

    (tmp_path / "top_1.png").write_text("mine")
    proc = cli("study", "--search", "1", "--top", "1", "--trials", "1", "--duration", "2", "--workers", "1",
               "--out", str(tmp_path))
    assert proc.returncode != 0 and "--out" in proc.stderr and "top_1.png" in proc.stderr, proc.stderr
    assert (tmp_path / "top_1.png").read_text() == "mine"
    assert not (tmp_path / "search.db").exists()  # refused before the search began


def test_the_command_line_search_writes_and_links_the_figures(tmp_path):
    pytest.importorskip("optuna")
    from ..cli.test_cli import cli

    proc = cli("study", "--search", "1", "--top", "1", "--confirm-trials", "1", "--trials", "1", "--duration", "2",
               "--workers", "1", "--no-progress", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    figure = tmp_path / "top_1.png"
    assert is_mechanism_figure(figure) and str(figure) in proc.stdout
    report = (tmp_path / "report.md").read_text()
    assert re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report) == ["top_1.png"]
