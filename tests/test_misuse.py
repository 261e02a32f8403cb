"""Regressions from review: misuse is refused clearly, and edge cases give right answers."""

import subprocess
import sys

import numpy as np
import pytest

from mosaic_drake.core.modules import synthesize_controller


def test_nearly_symmetric_q_does_not_abort_drake():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K, *_ = synthesize_controller(A, B, [[1e6, 1e-5], [0.0, 1.0]], 1.0)
    assert np.all(np.isfinite(K))


@pytest.mark.parametrize(
    "args, words",
    [(["swingup", "--duration", "2", "--plot", "{tmp}"], "folder"),
     (["swingup", "--duration", "2", "--out", "{tmp}/file"], "is a file"),
     (["sweep", "--trials", "1", "--R-values", "0.01", "--out", "{tmp}/file"], "not a folder"),
     (["swingup", "--plant", "pendulum", "--theta2", "1"], "one joint")],
)
def test_unwritable_outputs_fail_before_running(tmp_path, args, words):
    (tmp_path / "file").write_text("")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    proc = subprocess.run([sys.executable, "-m", "mosaic_drake", *args], capture_output=True, text=True,
                          cwd=tmp_path, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], proc.stderr
    assert proc.stdout == ""  # nothing ran
