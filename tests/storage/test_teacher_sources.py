"""Teachers from anywhere: a CSV file, any sampling grid, a trajectory optimizer, a time-warped run."""

import importlib.util
import warnings
from pathlib import Path

import numpy as np
import pytest

from mosaic_drake import observe
from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner
from mosaic_drake.storage.teacher import (
    Teacher, TeacherFileError, TeacherResolutionWarning, load_teacher, resample_to_tick, save_teacher_csv,
)

SCRIPT = Path(__file__).parents[2] / "benchmarks" / "make_trajopt_teacher.py"
HEADER = "t,theta1,theta2,theta1dot,theta2dot"
DT = 0.01


def _script():
    spec = importlib.util.spec_from_file_location("make_trajopt_teacher", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@pytest.fixture(scope="module")
def trajopt_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("trajopt") / "trajopt_teacher.csv"
    teacher = _script().make_trajopt_teacher(path)
    return path, teacher


@pytest.fixture(scope="module")
def mosaic_teacher():
    return Teacher.from_result(SwingUpRunner(SwingUpConfig(R=0.001)).run(seed=0))


def test_a_direct_collocation_teacher_loads_resamples_reaches_the_goal_and_is_recognized(trajopt_csv):
    path, made = trajopt_csv
    assert path.read_text().splitlines()[0] == HEADER
    teacher = load_teacher(path, plant="acrobot")
    np.testing.assert_array_equal(teacher.x, made.x)
    assert teacher.source == str(path) and teacher.lam is None and teacher.u is None
    np.testing.assert_allclose(teacher.x[0], [np.pi / 12, 0, 0, 0], atol=1e-9)
    on_tick = resample_to_tick(teacher, DT)  # already sampled every 0.01 s
    assert on_tick.t.size == teacher.t.size
    np.testing.assert_allclose(on_tick.x, teacher.x)
    end = on_tick.x[-1]
    assert abs(_wrap(end[0] - np.pi)) < 0.3 and abs(_wrap(end[1])) < 0.3 and np.all(np.abs(end[2:]) < 1.5), end
    observation = observe(on_tick)
    assert observation.symbols.startswith("1") and observation.symbols.endswith("4"), observation.symbols
    # A path works as well: observe reads the CSV with its plant's state names.
    assert observe(str(path)).symbols == observation.symbols


def test_a_time_warped_mosaic_teacher_resamples_onto_the_tick_and_keeps_its_symbols(tmp_path, mosaic_teacher):
    original = mosaic_teacher
    warped = Teacher(t=original.t * 2.5, x=original.x, u=original.u, lam=original.lam)
    path = save_teacher_csv(tmp_path / "slow.csv", warped, plant="acrobot")  # a bare Teacher records none
    loaded = load_teacher(path)
    np.testing.assert_array_equal(loaded.t, warped.t)  # repr round-trips every float
    np.testing.assert_array_equal(loaded.x, warped.x)
    np.testing.assert_array_equal(loaded.u, warped.u)
    np.testing.assert_array_equal(loaded.lam, warped.lam)
    with pytest.warns(TeacherResolutionWarning, match="2.5×"):
        slow = resample_to_tick(loaded, DT)
    assert slow.t.size == int(np.floor(warped.duration / DT + 1e-9)) + 1
    np.testing.assert_allclose(np.diff(slow.t), DT, atol=1e-12)
    # Every 5th tick (0.05 s) is every 2nd original sample (2 × 0.025 s): the same state.
    common = slow.x[::5]
    np.testing.assert_allclose(common, original.x[::2][:len(common)], rtol=0, atol=1e-9)
    # Read back on every original (warped) grid point, the resampled teacher is the original to
    # linear-interpolation error: within the step to a neighbouring sample, and tiny where it is smooth.
    inner = slice(1, len(warped.t) - 1)
    back = np.column_stack([np.interp(warped.t[inner], slow.t, slow.x[:, i]) for i in range(4)])
    error = np.abs(back - original.x[inner])
    step = np.maximum(np.abs(np.diff(original.x, axis=0))[:-1], np.abs(np.diff(original.x, axis=0))[1:])
    assert np.all(error <= step + 1e-12)
    assert np.all(np.median(error, axis=0) < 1e-3), np.median(error, axis=0)
    # The λ columns are carried by a zero-order hold.
    np.testing.assert_array_equal(slow.lam[::5], original.lam[::2][:len(common)])
    fast_symbols = observe(original).symbols
    slow_symbols = observe(slow).symbols
    print(fast_symbols, slow_symbols)
    assert slow_symbols.startswith(fast_symbols[0]) and slow_symbols.endswith(fast_symbols[-1])
    assert slow_symbols.startswith("1") and slow_symbols.endswith("4")


def _csv(tmp_path, text, name="teacher.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD_ROWS = "\n".join(f"{k * DT:.2f},{0.1 * k},0,0,0" for k in range(5))


def test_a_csv_with_columns_u_and_lam_in_any_order_reads_them(tmp_path):
    rows = "\n".join(f"0.5,{k * DT:.2f},{0.1 * k},0,0,0,0.25,0.75" for k in range(5))
    path = _csv(tmp_path, "# a comment line\nu,t,theta1,theta2,theta1dot,theta2dot,lam_1,lam_2\n" + rows + "\n\n")
    teacher = load_teacher(path)
    np.testing.assert_allclose(teacher.x[:, 0], 0.1 * np.arange(5))
    np.testing.assert_allclose(teacher.u, 0.5)
    np.testing.assert_allclose(teacher.lam, [[0.25, 0.75]] * 5)
    with pytest.raises(TeacherFileError, match="without gaps"):
        load_teacher(_csv(tmp_path, "t,theta1,theta2,theta1dot,theta2dot,lam_2\n0,0,0,0,0,1\n0.01,0,0,0,0,1\n", "gap.csv"))


@pytest.mark.parametrize("text, words", [
    ("t,theta1,theta2,theta1dot\n" + "\n".join(r.rsplit(",", 1)[0] for r in GOOD_ROWS.splitlines()),
     "missing column(s) ['theta2dot']"),
    (HEADER + ",theta3\n" + "\n".join(r + ",0" for r in GOOD_ROWS.splitlines()), "unknown column(s) ['theta3']"),
    (HEADER + ",theta1\n" + "\n".join(r + ",0" for r in GOOD_ROWS.splitlines()), "more than once"),
    (HEADER + "\n" + GOOD_ROWS.replace("0.2,0,0,0", "inf,0,0,0"), "NaN or inf"),
    (HEADER + "\n" + GOOD_ROWS.replace("0.2,0,0,0", "abc,0,0,0"), "'abc' is not a number"),
    (HEADER + "\n" + GOOD_ROWS.replace("0.2,0,0,0", ",0,0,0"), "'' is not a number"),
    (HEADER + "\n" + GOOD_ROWS.replace("0.03,", "0.01,"), "strictly increase"),
    (HEADER + "\n" + GOOD_ROWS.replace("0.2,0,0,0", "0.2,0,0"), "cells"),
    (HEADER + "\n0,0,0,0,0\n", "at least 2"),
    ("", "empty"),
])
def test_hostile_csv_teachers_are_refused_naming_the_file_and_the_problem(tmp_path, text, words):
    path = _csv(tmp_path, text)
    with pytest.raises(TeacherFileError) as info:
        load_teacher(path)
    assert str(path) in str(info.value) and words in str(info.value), str(info.value)


def test_a_csv_is_read_with_the_named_plants_state_names(tmp_path):
    path = _csv(tmp_path, "t,theta,thetadot\n0,0,0\n0.01,0.1,0\n")
    assert load_teacher(path, plant="pendulum").x.shape == (2, 2)
    with pytest.raises(TeacherFileError, match="missing column"):
        load_teacher(path, plant="acrobot")


def test_without_a_plant_a_csv_is_the_plant_whose_state_names_its_header_holds(tmp_path):
    assert load_teacher(_csv(tmp_path, "t,theta,thetadot\n0,0,0\n0.01,0.1,0\n", "p.csv")).x.shape == (2, 2)
    # The cart-pole's columns hold the pendulum's two names as well: the plant with the most wins.
    cartpole = _csv(tmp_path, "t,x,theta,xdot,thetadot\n0,0,0,0,0\n0.01,0,0.1,0,0\n", "c.csv")
    assert load_teacher(cartpole).x.shape == (2, 4)
    assert load_teacher(_csv(tmp_path, HEADER + "\n" + GOOD_ROWS, "a.csv")).x.shape[1] == 4  # the acrobot
    with pytest.raises(TeacherFileError, match="cannot be told") as info:
        load_teacher(_csv(tmp_path, "t,alpha,alphadot\n0,0,0\n0.01,0.1,0\n", "q.csv"))
    assert "acrobot: theta1" in str(info.value)


def test_a_teacher_without_a_recorded_plant_needs_one_to_be_written_as_csv(tmp_path):
    from mosaic_drake.core.errors import InvalidParameterError
    from mosaic_drake.storage.teacher import Teacher, save_teacher_csv

    bare = Teacher(t=np.array([0.0, 0.01]), x=np.zeros((2, 4)))
    with pytest.raises(InvalidParameterError) as info:
        save_teacher_csv(tmp_path / "bare.csv", bare)
    assert info.value.parameter == "plant"
    assert load_teacher(save_teacher_csv(tmp_path / "bare.csv", bare, plant="acrobot")).x.shape == (2, 4)
    with pytest.raises(TeacherFileError, match="nor a .csv"):
        load_teacher(_csv(tmp_path, HEADER + "\n" + GOOD_ROWS, name="teacher.txt"))


def _sampled_every(spacing, duration=2.0):
    t = np.arange(0.0, duration + 1e-9, spacing)
    return Teacher(t=t, x=np.column_stack([np.sin(t), np.cos(t), np.cos(t), -np.sin(t)]), source="coarse.csv")


def test_a_teacher_much_coarser_than_the_tick_is_refused_naming_the_ratio():
    with pytest.raises(TeacherFileError) as info:
        resample_to_tick(_sampled_every(0.5), DT)
    message = str(info.value)
    assert "coarse.csv" in message and "every 0.5 s" in message and "50×" in message and "limit is 10×" in message


def test_a_somewhat_coarse_teacher_is_resampled_with_a_warning_naming_the_ratio():
    teacher = _sampled_every(0.03)
    with pytest.warns(TeacherResolutionWarning, match="3×"):
        fine = resample_to_tick(teacher, DT)
    assert fine.t.size == int(round(teacher.duration / DT)) + 1 and fine.t[0] == 0.0
    np.testing.assert_allclose(fine.x[:, 0], np.sin(fine.t), atol=0.03**2 / 8 + 1e-12)
    np.testing.assert_allclose(fine.x[::3], teacher.x, atol=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        resample_to_tick(_sampled_every(0.015), DT)  # 1.5×: silent
        resample_to_tick(_sampled_every(0.002), DT)  # finer: subsampled silently
    with pytest.raises(TeacherFileError, match="less than one tick"):
        resample_to_tick(_sampled_every(0.001, duration=0.005), DT)
