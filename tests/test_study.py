"""The reproduction study and long runs' signals: outputs, reuse, resume, Ctrl-C, SIGTERM, no orphans."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mosaic_drake.experiments.study import CLAIMS, LITERAL, StudySettings, grid, run_study


def _default_signals():
    # A test run started in the background of a non-interactive shell inherits an ignored SIGINT
    # (POSIX), and Python keeps it ignored; the command under test gets the signals a terminal gives.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(args, cwd):
    return subprocess.Popen([sys.executable, "-m", "mosaic_drake", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_default_signals)


def _alive_with(marker: str) -> list[int]:
    """Processes whose command line holds ``marker`` (forked workers share their parent's)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if marker in (entry / "cmdline").read_bytes().decode(errors="replace"):
                    found.append(int(entry.name))
            except OSError:
                pass
    return found


def test_the_quick_grid_holds_the_literal_reading_and_one_change_at_a_time():
    readings = grid("quick")
    assert len(readings) >= 8 and readings[0] == LITERAL
    assert LITERAL.torque_limit is None and LITERAL.epsilon == 0.0 and LITERAL.sigma == 1.0
    assert len(grid("full")) == 5 * 3 * 3 * 2 * 2 * 2 * 2


@pytest.mark.slow
def test_a_study_writes_its_outputs_and_a_rerun_reuses_them(tmp_path):
    first = _start(["study", "--trials", "2", "--out", "s", "--no-progress"], tmp_path)
    start = time.perf_counter()
    out, err = first.communicate(timeout=600)
    elapsed = time.perf_counter() - start
    assert first.returncode == 0, err
    study = json.loads((tmp_path / "s" / "study.json").read_text())
    assert len(study["readings"]) == len(grid("quick"))
    for reading in study["readings"]:
        assert set(reading["params"]) == {"torque_limit", "epsilon", "sigma", "loop_break", "integrator",
                                          "success", "teacher"}
        assert [c["id"] for c in reading["claims"]] == list(CLAIMS)
        assert reading["score"] == sum(c["holds"] for c in reading["claims"])
    assert study["best"]["score"] == max(r["score"] for r in study["readings"])
    assert study["readings"][0]["params"]["torque_limit"] is None  # null for no limit
    report = (tmp_path / "s" / "report.md").read_text()
    assert "Best reading" in report and "No reading reproduces" in report
    assert (tmp_path / "s" / "study.png").read_bytes()[:4] == b"\x89PNG"
    again = _start(["study", "--trials", "2", "--out", "s", "--no-progress"], tmp_path)
    start = time.perf_counter()
    again.communicate(timeout=600)
    assert again.returncode == 0
    assert time.perf_counter() - start <= 0.25 * elapsed
    assert json.loads((tmp_path / "s" / "study.json").read_text())["readings"] == study["readings"]


@pytest.mark.slow
def test_an_interrupted_study_resumes_with_identical_results(tmp_path):
    settings = StudySettings(trials=2)
    readings = grid("quick")[:3]
    clean = run_study(readings, settings, tmp_path / "clean", workers=1)
    stopped = []

    def stop_after_one(done, total):
        if done == 1:
            stopped.append(done)
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(readings, settings, tmp_path / "resumed", workers=1, progress=stop_after_one)
    assert stopped and len(list((tmp_path / "resumed" / "readings").iterdir())) == 1
    resumed = run_study(readings, settings, tmp_path / "resumed", workers=1)
    assert resumed["readings"] == clean["readings"]


def _wait_for(condition, what: str, proc, limit: float = 600.0) -> float:
    """Polls ``condition`` until it holds; returns the seconds it took. The limit only catches a hang."""
    start = time.perf_counter()
    while not condition():
        assert proc.poll() is None, f"the command ended before {what}: {proc.communicate()}"
        assert time.perf_counter() - start < limit, f"no {what} after {limit} s"
        time.sleep(0.05)
    return time.perf_counter() - start


def _rows(path: Path) -> int:
    try:
        return max(0, len(path.read_text().splitlines()) - 1)  # less the header
    except OSError:
        return 0


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_sweep_stops_at_once_on_a_signal_and_leaves_no_worker(sig, status, tmp_path):
    marker = f"out-{sig}-{os.getpid()}"
    partial = tmp_path / marker / "trials.csv.partial"
    proc = _start(["sweep", "--engine", "per-trial", "--trials", "40", "--workers", "2", "--no-progress",
                   "--out", marker], tmp_path)
    # Signal once trials are running (a row has been written: past start-up, the teacher and the
    # observations), however busy the machine is, rather than after a fixed sleep.
    started = _wait_for(lambda: _rows(partial) >= 1, "trial row", proc)
    sent = time.perf_counter()
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=max(60.0, 4 * started))
    except subprocess.TimeoutExpired:
        proc.kill()  # and its workers die with it (PR_SET_PDEATHSIG)
        raise
    stopped = time.perf_counter() - sent
    # "At once", measured against this machine's own pace: stopping takes less than the start-up took
    # (the start-up is seconds of real work on a quiet machine; both stretch alike under load).
    assert stopped < max(3.0, started), (stopped, started)
    assert proc.returncode == status, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines[-1].startswith("mosaic-drake: interrupted;") and "trials done, results kept in" in lines[-1]
    assert "Traceback" not in err
    deadline = time.perf_counter() + 30.0
    while _alive_with(marker) and time.perf_counter() < deadline:
        time.sleep(0.05)
    assert _alive_with(marker) == []
    assert partial.exists() and _rows(partial) >= 1
