"""The reproduction study and long runs' signals: outputs, reuse, resume, Ctrl-C, SIGTERM, no orphans."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mosaic_drake.experiments.claims import CLAIMS, LOOSE_CLAIMS
from mosaic_drake.experiments.study import LITERAL, StudySettings, grid, run_study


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
                                          "success", "teacher", "learner_start", "teacher_start", "noise",
                                          "error_scale", "wrap"}
        assert [c["id"] for c in reading["claims"] if c["scored"]] == list(CLAIMS)
        assert sorted(c["id"] for c in reading["claims"] if not c["scored"]) == sorted(LOOSE_CLAIMS)
        assert reading["score"] == sum(c["holds"] for c in reading["claims"] if c["scored"])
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


@pytest.mark.slow  # a 40-trial sweep on two workers, twice (tests/cli/test_signals.py signals every phase)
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


# --- a study's stored readings: reused only when whole and its own -------------------------------

def _stand_in_reading(reading, settings):
    """A cheap stand-in for run_reading: a result shaped like one, its numbers a digest of the reading
    and the settings (so every reading's differs, and the same reading always gives the same)."""
    from dataclasses import asdict
    import hashlib

    digest = hashlib.sha256(json.dumps([asdict(reading), asdict(settings)], sort_keys=True).encode()).digest()
    claims = [{"id": claim, "holds": bool(digest[k] & 1), "rate": digest[k] / 255} for k, claim in enumerate(CLAIMS)]
    return {"params": asdict(reading), "claims": claims, "score": sum(c["holds"] for c in claims),
            "teacher": {"seed": int(digest[10])}}


def _damage(kind: str, files: list[Path]) -> list[Path]:
    """Damages the stored readings ``files`` as ``kind``; returns the files damaged."""
    first, second = files[0], files[1]
    if kind == "swapped":
        a, b = first.read_bytes(), second.read_bytes()
        first.write_bytes(b)
        second.write_bytes(a)
        return [first, second]
    if kind == "truncated":
        data = first.read_bytes()
        first.write_bytes(data[: len(data) // 2])
    elif kind == "emptied":
        first.write_bytes(b"")
    elif kind == "binary":
        first.write_bytes(bytes(range(256)) * 8)
    elif kind == "edited":  # still valid JSON, but not what was computed
        stored = json.loads(first.read_text())
        stored["result"]["score"] += 1
        first.write_text(json.dumps(stored))
    elif kind == "another-reading":  # a whole file of another reading under this one's name
        first.write_bytes(second.read_bytes())
    return [first]


@pytest.mark.parametrize("kind", ["swapped", "truncated", "emptied", "binary", "edited", "another-reading"])
def test_a_damaged_stored_reading_is_run_again_and_the_study_is_a_clean_runs(tmp_path, monkeypatch, kind):
    """The must-hold: a study folder with a reading file swapped, truncated, emptied, binary (or edited)
    re-runs that reading, says so, keeps the bad file aside, and ends with the same study.json as a
    clean run (the CLI, in this process: the readings are a stand-in, the store is the real one)."""
    from mosaic_drake.experiments import study as study_module

    from .._inprocess import run_main

    ran = []

    def counted(reading, settings):
        ran.append(reading)
        return _stand_in_reading(reading, settings)

    monkeypatch.setattr(study_module, "run_reading", counted)
    argv = ["study", "--trials", "3", "--workers", "1", "--no-progress", "--out"]
    clean = run_main([*argv, "clean"], tmp_path, timeout=300)
    assert clean.returncode == 0, clean
    truth = (tmp_path / "clean" / "study.json").read_bytes()
    assert len(ran) == len(grid("quick"))

    damaged = run_main([*argv, "damaged"], tmp_path, timeout=300)
    assert damaged.returncode == 0, damaged
    assert (tmp_path / "damaged" / "study.json").read_bytes() == truth  # a clean run's, to the byte
    files = sorted((tmp_path / "damaged" / "readings").glob("*.json"))
    assert len(files) == len(grid("quick"))
    hit = _damage(kind, files)
    before = {p: p.read_bytes() for p in hit}
    ran.clear()
    again = run_main([*argv, "damaged"], tmp_path, timeout=300)
    assert again.returncode == 0, again
    assert "Traceback" not in again.stderr
    assert (tmp_path / "damaged" / "study.json").read_bytes() == truth
    assert len(ran) == len(hit)  # the damaged ones ran again, and only they
    for path in hit:
        assert path.name in again.stderr and "run again" in again.stderr
        assert (path.parent / (path.name + ".rejected")).read_bytes() == before[path]  # kept, not lost
    ran.clear()
    last = run_main([*argv, "damaged"], tmp_path, timeout=300)  # and the store is whole again
    assert last.returncode == 0 and not ran and "run again" not in last.stderr
    assert (tmp_path / "damaged" / "study.json").read_bytes() == truth


def test_a_stored_reading_of_other_settings_or_code_is_not_reused(tmp_path, monkeypatch):
    """The file name is a digest of the reading, the settings and the code's version: other settings
    or other code never find (or trust) this one's file."""
    from mosaic_drake.experiments import study as study_module

    monkeypatch.setattr(study_module, "run_reading", _stand_in_reading)
    readings = grid("quick")[:2]
    first = run_study(readings, StudySettings(trials=2), tmp_path, workers=1)
    other = run_study(readings, StudySettings(trials=3), tmp_path, workers=1)
    assert other["settings"]["trials"] == 3 and other["readings"] != first["readings"]
    assert len(list((tmp_path / "readings").glob("*.json"))) == 4
    monkeypatch.setattr(study_module, "code_version", lambda: "another version")
    ran = []
    monkeypatch.setattr(study_module, "run_reading", lambda r, s: ran.append(r) or _stand_in_reading(r, s))
    again = run_study(readings, StudySettings(trials=2), tmp_path, workers=1)
    assert len(ran) == 2 and again["readings"] == first["readings"]


@pytest.mark.slow
def test_a_truncated_real_reading_is_run_again_with_identical_results(tmp_path):
    """As above with the real readings (two, one trial per cell): the rerun of a truncated one gives
    the study a clean run gives."""
    settings = StudySettings(trials=1)
    readings = grid("quick")[:2]
    clean = run_study(readings, settings, tmp_path / "clean", workers=1)
    run_study(readings, settings, tmp_path / "damaged", workers=1)
    victim = sorted((tmp_path / "damaged" / "readings").glob("*.json"))[0]
    victim.write_bytes(victim.read_bytes()[:100])
    notes = []
    again = run_study(readings, settings, tmp_path / "damaged", workers=1, notice=notes.append)
    assert json.dumps(again) == json.dumps(clean)
    assert len(notes) == 1 and victim.name in notes[0]
