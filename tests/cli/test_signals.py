"""Ctrl-C and SIGTERM in every phase of sweep, study and imitate: exit 130 or 143, one line, no worker.

Each case starts the real command with a test-only hook (tests/_signal_hook/sitecustomize.py) that
creates a marker file when the phase's function is first called; the test waits for the marker, not for
a fixed time, then signals, however busy the machine is.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

HOOK = Path(__file__).parents[1] / "_signal_hook"
STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}

SWEEP = ["sweep", "--engine", "per-trial", "--trials", "6", "--workers", "2", "--no-progress"]
STUDY = ["study", "--trials", "2", "--no-progress"]
IMITATE = ["imitate", "--teacher", "teacher.npz", "--duration", "20", "--plot", "x.png"]

CASES = [
    # (command, the phase's function, hold [s], signal)
    (SWEEP, "mosaic_drake.experiments.sweep:search_teacher", 0.0, signal.SIGINT),
    (SWEEP, "mosaic_drake.experiments.observe:observe", 0.0, signal.SIGTERM),
    (SWEEP, "mosaic_drake.experiments.pool:run_tasks", 0.5, signal.SIGINT),
    (SWEEP, "mosaic_drake.experiments.sweep:write_sweep", 1.0, signal.SIGTERM),
    (STUDY, "mosaic_drake.experiments.study:_teacher", 0.0, signal.SIGTERM),
    (STUDY, "mosaic_drake.experiments.observe:observe_batched", 0.0, signal.SIGINT),
    (STUDY, "mosaic_drake.experiments.study:_batch", 0.5, signal.SIGTERM),
    (STUDY, "mosaic_drake.experiments.study:report_markdown", 1.0, signal.SIGINT),
    (IMITATE, "mosaic_drake.experiments.observe:observe", 0.0, signal.SIGINT),
    (IMITATE, "mosaic_drake.experiments.swingup:SwingUpRunner.run", 0.3, signal.SIGTERM),
    (IMITATE, "mosaic_drake.viz.plots:figure_imitation", 1.0, signal.SIGINT),
]


def _with_marker(token: str) -> list[int]:
    """Live processes whose environment carries ``token`` (every process the command started)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                if token.encode() in (entry / "environ").read_bytes():
                    state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
                    if state != "Z":
                        found.append(int(entry.name))
            except OSError:
                pass
    return found


@pytest.fixture(scope="module")
def teacher_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("teacher")
    r = subprocess.run([sys.executable, "-m", "mosaic_drake", "swingup", "--duration", "15", "--save",
                        "teacher.npz", "--plot", "t.png"], cwd=folder, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    return folder / "teacher.npz"


@pytest.mark.slow
@pytest.mark.parametrize("argv, phase, hold, sig", CASES,
                         ids=[f"{c[0][0]}-{c[1].split(':')[1]}-{signal.Signals(c[3]).name}" for c in CASES])
def test_a_signal_in_each_phase_gives_its_status_one_line_and_no_worker(argv, phase, hold, sig, tmp_path,
                                                                          teacher_file):
    token = f"mosaic-signal-test-{os.getpid()}-{tmp_path.name}"
    marker = tmp_path / "phase.started"
    (tmp_path / "teacher.npz").write_bytes(teacher_file.read_bytes())
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HOOK), os.environ.get("PYTHONPATH", "")]),
               MOSAIC_TEST_PHASE=phase, MOSAIC_TEST_MARKER=str(marker), MOSAIC_TEST_HOLD=str(hold),
               MOSAIC_SIGNAL_TEST_TOKEN=token)
    out_args = ["--out", "out"] if argv[0] in ("sweep", "study") else []
    proc = subprocess.Popen([sys.executable, "-m", "mosaic_drake", *argv, *out_args], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 600  # catches a hang only
    while not marker.exists():
        if proc.poll() is not None:
            pytest.fail(f"the command ended before {phase} began: {proc.returncode} {proc.stderr.read()}")
        assert time.monotonic() < deadline, "the phase never began"
        time.sleep(0.01)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=300)
    lines = [line for line in err.splitlines() if line.strip() and "\r" not in line]
    assert proc.returncode == STATUS[sig], err
    assert "Traceback" not in err and len(lines) == 1 and lines[0].startswith("mosaic-drake: interrupted"), err
    end = time.monotonic() + 30
    while _with_marker(token) and time.monotonic() < end:
        time.sleep(0.05)
    assert _with_marker(token) == [], "a process the command started outlived it"


def test_the_hook_runs_the_phase_itself_and_marks_only_the_first_call(tmp_path):
    # The hook must not change what the phase computes: the wrapped function returns the original's result.
    marker = tmp_path / "m"
    env = dict(os.environ, PYTHONPATH=str(HOOK), MOSAIC_TEST_PHASE="mosaic_drake.core.symbols:symbol_sequence",
               MOSAIC_TEST_MARKER=str(marker))
    script = ("import numpy as np\nfrom mosaic_drake.core import symbols\nimport mosaic_drake\n"
              "lam = np.eye(3)[[0] * 50 + [2] * 50]\n"
              "print(symbols.symbol_sequence(lam, 0.01, 0.1), mosaic_drake.symbol_sequence(lam, 0.01, 0.1))\n")
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["1-3", "1-3"] and marker.exists()
