"""Teacher files: round trip, bare trajectories, and the ways a file can be corrupt. The hostile files that
tests/test_hostile.py's catalogue reads through both the CLI and load_teacher (random bytes, an object array,
a missing x, a NaN in x, a t that goes back, bombs and size lies, ...) are refused there, not again here."""


import numpy as np
import pytest

from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner
from mosaic_drake.storage.teacher import Teacher, TeacherFileError, load_teacher, save_teacher


@pytest.fixture(scope="module")
def short_run():
    return SwingUpRunner(SwingUpConfig(duration=2.0)).run()


def test_round_trip_keeps_every_array(tmp_path, short_run):
    path = save_teacher(tmp_path / "teacher.npz", Teacher.from_result(short_run))
    loaded = load_teacher(path)
    np.testing.assert_array_equal(loaded.t, short_run.t)
    np.testing.assert_array_equal(loaded.x, short_run.x)
    np.testing.assert_array_equal(loaded.u, short_run.u_applied)  # the torque that acted, noise included
    np.testing.assert_array_equal(loaded.lam, short_run.lam)
    assert loaded.config["R"] == short_run.config.R
    assert not list(tmp_path.glob("*.tmp"))


def test_a_bare_trajectory_is_a_teacher(tmp_path):
    t = np.linspace(0.0, 1.0, 11)
    np.savez(tmp_path / "mocap.npz", t=t, x=np.zeros((11, 4)))
    loaded = load_teacher(tmp_path / "mocap.npz")
    assert loaded.u is None and loaded.lam is None and loaded.config is None


def _write(tmp_path, **arrays):
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    return path


GOOD_T = np.linspace(0.0, 1.0, 5)
GOOD_X = np.zeros((5, 4))


@pytest.mark.parametrize(
    "arrays, words",
    [
        (dict(t=GOOD_T, x=np.zeros(5)), "shape"),
        (dict(t=GOOD_T, x=np.zeros((4, 4))), "shape"),
        (dict(t=np.array([0.0, 0.1, 0.1, 0.2, 0.3]), x=GOOD_X), "strictly increase"),  # t repeats
        (dict(t=GOOD_T, x=GOOD_X, u=np.full(5, np.inf)), "NaN or inf"),
        (dict(t=GOOD_T, x=GOOD_X, lam=np.ones((4, 4))), "'lam'"),
        (dict(t=GOOD_T, x=GOOD_X, lam=-np.ones((5, 4))), "'lam' holds negative responsibilities"),
        (dict(t=GOOD_T, x=GOOD_X, config=np.array("{not json")), "JSON"),
        (dict(t=GOOD_T[:1], x=GOOD_X[:1]), "n >= 2"),
    ],
)
def test_hostile_or_corrupt_files_are_refused(tmp_path, arrays, words):
    path = _write(tmp_path, **arrays)
    with pytest.raises(TeacherFileError) as info:
        load_teacher(path)
    assert str(path) in str(info.value) and words in str(info.value)


def test_a_config_saved_as_bytes_is_read(tmp_path):
    np.savez(tmp_path / "bytes.npz", t=GOOD_T, x=GOOD_X, config=np.array(b'{"R": 0.002}'))
    assert load_teacher(tmp_path / "bytes.npz").config == {"R": 0.002}


def test_a_missing_file_is_refused(tmp_path):
    with pytest.raises(TeacherFileError, match="missing.npz: no such file"):
        load_teacher(tmp_path / "missing.npz")


def test_a_pickled_payload_is_never_loaded(tmp_path):
    # An object array holding a dict: loading it would need pickle, and pickle could run code.
    payload = np.empty(1, dtype=object)
    payload[0] = {"evil": True}
    path = _write(tmp_path, t=GOOD_T, x=GOOD_X, lam=payload)
    with pytest.raises(TeacherFileError, match="pickle"):
        load_teacher(path)


def test_a_teacher_of_another_plant_is_refused_naming_the_states(tmp_path):
    from mosaic_drake import ObserveConfig, observe

    path = save_teacher(tmp_path / "three.npz", Teacher(t=np.arange(5) * 0.01, x=np.zeros((5, 3))))
    with pytest.raises(TeacherFileError, match="3 states.*acrobot has 4"):
        observe(path, config=ObserveConfig())
