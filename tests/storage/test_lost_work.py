"""Lost work is never a result, runs never share an output folder, clusters answer or are refused,
errors cross processes, and Ctrl-C has no window.

Real processes throughout: ``dask scheduler`` / ``dask worker`` on 127.0.0.1, an HTTP server on
127.0.0.1, the command itself. Every process a test starts runs in its own process group with
``PR_SET_PDEATHSIG`` (it dies with the test, even if pytest is killed) and its group is killed in a
``finally``. Tests wait for progress markers (a row in ``trials.csv.partial``, a library mapped by the
command, a line on stderr), never for a fixed time, before they kill or signal.
"""

from __future__ import annotations

import csv
import ctypes
import dataclasses
import functools
import http.server
import json
import multiprocessing
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from mosaic_drake.core.errors import (
    IncompleteRunError,
    InvalidParameterError,
    MosaicError,
    SimulationFailedError,
)
from mosaic_drake.core.modules import ControllerSynthesisError
from mosaic_drake.experiments import pool
from mosaic_drake.experiments.sweep import TrialOutcome, TrialsFile
from mosaic_drake.storage.files import LOCK_NAME, output_lock
from mosaic_drake.storage.teacher import TeacherFileError
from mosaic_drake.plants import plant_spec

ROOT = Path(__file__).resolve().parents[2]
HANG = 600.0  # seconds: only catches a hang


# --- processes that die with the test -----------------------------------------------------------

def _own_group_dying_with(parent: int) -> None:
    """preexec_fn: a process group of its own, killed when its parent dies, Ctrl-C as a terminal gives.

    PR_SET_PDEATHSIG survives the exec; if the parent died before it took effect, the child ends here.
    """
    os.setpgrp()
    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _test_process_dies_with_pytest() -> None:
    """Under pytest-xdist the test process is an execnet worker, which ends only 5-15 s after its pytest
    is killed (a SIGINT to itself, then os._exit): the processes it started would live that long, and a
    fixture's teardown would run. PR_SET_PDEATHSIG on it (its parent is pytest, which started it from the
    main thread) makes its death, and so theirs, immediate."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def _start(args, *, cwd=ROOT, env=None, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True):
    """Start a process that dies with the test process, and the test process with pytest (see
    tests/test_no_survivors.py).

    A process it starts in turn must die with it too: Dask workers run with --no-nanny (the nanny's
    worker and its resource tracker would not).
    """
    _test_process_dies_with_pytest()
    return subprocess.Popen([str(a) for a in args], cwd=cwd, env=env, stdout=stdout, stderr=stderr,
                            text=text, preexec_fn=functools.partial(_own_group_dying_with, os.getpid()))


def _command(*args):
    return [sys.executable, "-m", "mosaic_drake", *args]


def _kill_group(proc) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    try:
        proc.communicate(timeout=60)
    except (subprocess.TimeoutExpired, ValueError, OSError):
        pass


@contextmanager
def _processes():
    started = []
    try:
        yield started
    finally:
        for proc in started:
            _kill_group(proc)


def _wait_for(condition, what: str, proc=None, limit: float = HANG) -> float:
    start = time.perf_counter()
    while not condition():
        if proc is not None and proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f"the command ended before {what}: exit {proc.returncode}; {err[-2000:]}")
        assert time.perf_counter() - start < limit, f"no {what} after {limit} s"
        time.sleep(0.02)
    return time.perf_counter() - start


def _rows(path: Path) -> int:
    try:
        return max(0, len(path.read_text().splitlines()) - 1)
    except OSError:
        return 0


def _children(pid: int) -> list[int]:
    found = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                found += [int(c) for c in f.read().split()]
    except OSError:
        pass
    return found


def _group_alive(pgid: int) -> list[int]:
    alive = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid and fields[0] != "Z":
                alive.append(int(entry.name))
    return alive


def _lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


def _trial_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _cells(rows) -> list[tuple]:
    return sorted((r["R"], r["imitation"], r["seed"]) for r in rows)


# --- a Dask cluster on 127.0.0.1 ----------------------------------------------------------------

def _dask() -> str:
    pytest.importorskip("distributed")
    return str(Path(sys.executable).with_name("dask"))


def _start_scheduler(folder: Path, started: list) -> tuple[str, subprocess.Popen]:
    file = folder / "scheduler.json"
    log = open(folder / "scheduler.log", "w")
    proc = _start([_dask(), "scheduler", "--host", "127.0.0.1", "--port", "0", "--dashboard-address",
                   "127.0.0.1:0", "--scheduler-file", file], stdout=log, stderr=subprocess.STDOUT)
    started.append(proc)
    _wait_for(lambda: file.exists() and file.stat().st_size > 0, "scheduler file", proc, limit=120)
    return json.loads(file.read_text())["address"], proc


def _start_worker(folder: Path, address: str, started: list, n: int) -> subprocess.Popen:
    log = open(folder / f"worker{n}.log", "w")
    # --no-nanny: one process per worker, so PR_SET_PDEATHSIG covers it.
    proc = _start([_dask(), "worker", address, "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1",
                   "--dashboard-address", "127.0.0.1:0"], stdout=log, stderr=subprocess.STDOUT)
    started.append(proc)
    return proc


def _wait_for_workers(address: str, n: int) -> None:
    from distributed import Client

    with Client(address, timeout="60s", set_as_default=False) as client:
        client.wait_for_workers(n, timeout=120)


# --- 4. errors that travel ------------------------------------------------------------------------

@pytest.mark.parametrize("error", [
    MosaicError("plain"),
    InvalidParameterError("seed", "seed must be <= 4294967295, got 4294967296."),
    SimulationFailedError("the state became non-finite at t = 1.2 s"),
    TeacherFileError("teacher.npz: no array t"),
    ControllerSynthesisError("module 2: (A, B) is not stabilizable"),
    IncompleteRunError("trials", 5, 120, ["a worker process died"]),
], ids=lambda e: type(e).__name__)
def test_every_package_error_pickles_as_itself(error):
    again = pickle.loads(pickle.dumps(error))
    assert type(again) is type(error)
    assert str(again) == str(error) and again.args == error.args
    assert getattr(again, "parameter", None) == getattr(error, "parameter", None)
    assert vars(again) == vars(error)


def _refuse_in_a_worker(task):
    raise InvalidParameterError("seed", f"seed + trials - 1 must be <= 4294967295, got {task}.")


def test_a_workers_refusal_arrives_as_the_same_error():
    done, lost = [], []
    with pytest.raises(InvalidParameterError) as caught:
        pool.run_tasks([4294967296, 4294967297], _refuse_in_a_worker, workers=2,
                       on_done=lambda t, r: done.append(t), on_lost=lambda t, r: lost.append(t))
    assert caught.value.parameter == "seed"
    assert str(caught.value).startswith("seed + trials - 1 must be <= 4294967295, got 429496729")
    assert done == [] and lost == []


# --- 1. a trial is a result only if it ran (the task runner) ------------------------------------

def _die_once(task):
    """Kills its own worker process the first time it runs (a marker file remembers), then answers."""
    folder, value = task
    marker = Path(folder) / f"died-{value}"
    if value == 0 and not marker.exists():
        marker.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    return value * 10


def test_work_lost_with_a_killed_worker_is_run_again(tmp_path):
    done, lost = {}, []
    pool.run_tasks([(str(tmp_path), v) for v in range(4)], _die_once, workers=2,
                   on_done=lambda t, r: done.setdefault(t[1], r), on_lost=lambda t, r: lost.append(t))
    assert (tmp_path / "died-0").exists()  # a worker did die
    assert done == {0: 0, 1: 10, 2: 20, 3: 30} and lost == []


def test_work_lost_on_every_try_is_reported_not_run(tmp_path, monkeypatch):
    monkeypatch.setenv("MOSAIC_DRAKE_RETRIES", "0")
    done, lost = {}, {}
    pool.run_tasks([(str(tmp_path), v) for v in range(4)], _die_once, workers=2,
                   on_done=lambda t, r: done.setdefault(t[1], r), on_lost=lambda t, r: lost.setdefault(t[1], r))
    assert 0 in lost and "worker process died" in lost[0]
    assert set(done) | set(lost) == {0, 1, 2, 3} and not set(done) & set(lost)  # each task one or the other


def test_a_task_error_is_tried_again_then_not_run(monkeypatch):
    calls = []

    def broken(task):
        calls.append(task)
        raise RuntimeError("this batch broke")

    lost = {}
    pool.run_tasks(["a"], broken, workers=1, on_done=lambda t, r: None, on_lost=lost.__setitem__)
    assert calls == ["a"] * (1 + pool.DEFAULT_RETRIES)
    assert "RuntimeError: this batch broke" in lost["a"] and f"tried {1 + pool.DEFAULT_RETRIES} times" in lost["a"]


@pytest.mark.parametrize("text", ["-1", "x", "1.5"])
def test_a_bad_retry_count_is_refused_by_name(text, monkeypatch):
    monkeypatch.setenv("MOSAIC_DRAKE_RETRIES", text)
    with pytest.raises(InvalidParameterError, match="MOSAIC_DRAKE_RETRIES") as caught:
        pool.run_tasks([1], lambda t: t, on_done=lambda t, r: None, on_lost=lambda t, r: None)
    assert caught.value.parameter == "MOSAIC_DRAKE_RETRIES"


def _reading_dying_once(args):
    """A stand-in for a study's reading: the literal one kills its worker the first time it runs."""
    from mosaic_drake.experiments.claims import CLAIMS
    from mosaic_drake.experiments.study import LITERAL

    reading, settings = args
    marker = Path(os.environ["LOST_WORK_MARKERS"]) / "literal-died"
    if reading == LITERAL and not marker.exists():
        marker.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    return reading, {"params": dataclasses.asdict(reading), "score": 0,
                     "claims": [{"id": claim, "holds": False} for claim in CLAIMS]}


def test_a_study_that_loses_a_reading_says_so_and_a_rerun_runs_only_the_missing(tmp_path, capfd, monkeypatch):
    from mosaic_drake.cli import main
    from mosaic_drake.experiments import study

    monkeypatch.setattr(study, "_task", _reading_dying_once)
    monkeypatch.setenv("LOST_WORK_MARKERS", str(tmp_path))
    monkeypatch.setenv("MOSAIC_DRAKE_RETRIES", "0")
    argv = ["study", "--trials", "2", "--workers", "2", "--out", str(tmp_path / "out")]
    status = main(argv)
    err = capfd.readouterr().err
    assert (tmp_path / "literal-died").exists()
    assert status == 1, err
    last = _lines(err)[-1]
    assert last.startswith("mosaic-drake: error: ") and " of 11 readings were not run (a worker process died" in last
    missing = int(last.split("error: ")[1].split(" of ")[0])
    stored = len(list((tmp_path / "out" / "readings").glob("*.json")))
    assert stored == 11 - missing and not (tmp_path / "out" / "study.json").exists()
    monkeypatch.delenv("MOSAIC_DRAKE_RETRIES")
    status = main(argv)
    err = capfd.readouterr().err
    assert status == 0, err
    assert len(_lines(err)) == missing  # a progress line per reading run: only the missing ones
    assert len(json.loads((tmp_path / "out" / "study.json").read_text())["readings"]) == 11


# --- 2. one run per output folder -----------------------------------------------------------------

def _hold_lock(folder, ready, release):
    with output_lock(folder):
        ready.send("locked")
        release.poll(120)  # until the test says so, or is killed


def test_a_folder_in_use_is_refused_naming_the_holder_and_freed_when_it_dies(tmp_path):
    context = multiprocessing.get_context("fork")
    ready_in, ready_out = context.Pipe(duplex=False)
    release_in, release_out = context.Pipe(duplex=False)
    holder = context.Process(target=_hold_lock, args=(tmp_path, ready_out, release_in), daemon=True)
    holder.start()
    try:
        assert ready_in.poll(60) and ready_in.recv() == "locked"
        with pytest.raises(InvalidParameterError) as caught:
            with output_lock(tmp_path, "--out"):
                pass
        assert caught.value.parameter == "--out"
        assert f"in use by another run (PID {holder.pid}" in str(caught.value)
        with pytest.raises(InvalidParameterError, match=f"in use by another run \\(PID {holder.pid}") as caught:
            TrialsFile(tmp_path / "trials.csv", key="k", name="--out").__enter__()
        assert caught.value.parameter == "--out"
        assert not (tmp_path / "trials.csv.partial").exists()
        holder.kill()  # however the holder ends, the lock goes with it
        holder.join(30)
        with output_lock(tmp_path, "--out"):
            with output_lock(tmp_path, "--out"):  # reentrant in one process
                assert (tmp_path / LOCK_NAME).read_text().strip() == str(os.getpid())
    finally:
        if holder.is_alive():
            holder.kill()
        holder.join(30)


def test_a_symlinked_partial_file_is_never_written_through(tmp_path, capfd):
    from mosaic_drake.cli import main

    victim = tmp_path / "victim.txt"
    victim.write_text("the user's file\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "trials.csv.partial").symlink_to(victim)
    with pytest.raises(InvalidParameterError, match="trials.csv.partial is a symbolic link") as caught:
        TrialsFile(out / "trials.csv", key="k").__enter__()
    assert caught.value.parameter == "path"
    status = main(["sweep", "--R-values", "0.01", "--trials", "2", "--workers", "1", "--no-progress",
                   "--out", str(out)])
    err = capfd.readouterr().err
    assert status == 2 and len(_lines(err)) == 1 and "symbolic link" in err, err
    assert victim.read_text() == "the user's file\n"
    assert (out / "trials.csv.partial").is_symlink() and not (out / "trials.csv").exists()


def _outcome(seed: int, **kw) -> TrialOutcome:
    return TrialOutcome(R=0.01, imitation=False, seed=seed, success=True, stays=True, time_to_goal=4.81,
                        peak_torque=656.4065383853455, **kw)


def test_a_partial_file_resumes_its_complete_rows_only_and_of_its_own_sweep_only(tmp_path):
    path = tmp_path / "trials.csv"
    with pytest.raises(KeyboardInterrupt):
        with TrialsFile(path, key="sweep-a") as rows:
            rows.write([_outcome(0), _outcome(1, error="SimulationFailedError: diverged,\nat t = 1 s")])
            raise KeyboardInterrupt
    with open(rows.partial, "a") as f:
        f.write("0.01,False,2,True,Tr")  # a row cut short by a kill
    with TrialsFile(path, key="sweep-a") as again:
        assert again.done == [_outcome(0), _outcome(1, error="SimulationFailedError: diverged, at t = 1 s")]
        again.write([_outcome(2)])
    assert [r["seed"] for r in _trial_rows(path)] == ["0", "1", "2"]
    assert not again.partial.exists() and not (tmp_path / "trials.csv.partial.json").exists()
    with pytest.raises(KeyboardInterrupt):
        with TrialsFile(path, key="sweep-a") as rows:
            rows.write([_outcome(0)])
            raise KeyboardInterrupt
    kept = rows.partial.read_bytes()
    with pytest.raises(InvalidParameterError, match="trials.csv.partial holds the rows of another sweep") as caught:
        TrialsFile(path, key="sweep-b").__enter__()
    assert caught.value.parameter == "path"
    assert rows.partial.read_bytes() == kept  # refused, not overwritten
    with pytest.raises(RuntimeError):
        with TrialsFile(tmp_path / "other.csv", key="c"):
            raise RuntimeError("refused before any row")
    assert not (tmp_path / "other.csv.partial").exists()  # nothing to keep, nothing left


# --- 3. clusters that answer or are refused -------------------------------------------------------

SCHEDULER_ADDRESSES = [  # (address, why it is malformed, what the refusal says of it)
    ("", "empty", "an empty address"),
    ("http://127.0.0.1:8786", "scheme", "'http' is not a scheduler's scheme"),
    ("tcp://127.0.0.1", "no port", "': no port"),
    ("tcp://:8786", "no host", "': no host"),
    ("tcp://127.0.0.1:0", "port", r"the port must be an integer in \[1, 65535\], got '0'"),
    ("tcp://127.0.0.1:65536", "port", r"the port must be an integer in \[1, 65535\], got '65536'"),
    ("tcp://127.0.0.1:8786/status", "path", "has no path, query, user or spaces"),
    ("tcp://user@127.0.0.1:8786", "user", "has no path, query, user or spaces"),
    ("tcp://bad_host!:8786", "host", "'bad_host!' is not a host name or an IP address"),
    ("tcp://[::1:8786", "IPv6", r"a bracketed IPv6 address must read \[ADDRESS\]:PORT"),
]


@pytest.mark.parametrize("address, says", [(a, s) for a, _, s in SCHEDULER_ADDRESSES],
                         ids=[f"{a}-{why}" for a, why, _ in SCHEDULER_ADDRESSES])
def test_a_malformed_scheduler_address_is_refused_before_connecting(address, says, tmp_path, capfd):
    from mosaic_drake.cli import main

    with pytest.raises(InvalidParameterError, match=says) as caught:
        pool.check_scheduler_address(address)
    assert caught.value.parameter == "scheduler"
    status = main(["sweep", "--scheduler", address, "--no-progress", "--out", str(tmp_path / "out")])
    err = capfd.readouterr().err
    assert status == 2 and len(_lines(err)) == 1 and "--scheduler" in err, err
    assert not (tmp_path / "out" / "trials.csv.partial").exists()


@pytest.mark.parametrize("address, normal", [
    ("127.0.0.1:8786", "tcp://127.0.0.1:8786"), ("TLS://scheduler.example.org:443", "tls://scheduler.example.org:443"),
    ("tcp://[::1]:8786", "tcp://[::1]:8786"), ("ws://localhost:8787", "ws://localhost:8787"),
])
def test_a_well_formed_scheduler_address_passes(address, normal):
    assert pool.check_scheduler_address(address) == normal


@pytest.fixture
def http_server():
    class Quiet(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args):  # the test's stderr is the command's
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


@pytest.mark.parametrize("command", ["sweep", "study"])
def test_an_http_server_is_refused_as_a_scheduler_within_the_stated_time(command, http_server, tmp_path,
                                                                          capfd, monkeypatch):
    from mosaic_drake.cli import main

    monkeypatch.setenv("MOSAIC_DRAKE_CLUSTER_TIMEOUT", "2")
    start = time.perf_counter()
    status = main([command, "--scheduler", http_server, "--trials", "2", "--no-progress",
                   "--out", str(tmp_path / "out")])
    elapsed = time.perf_counter() - start
    err = capfd.readouterr().err
    assert status == 2 and len(_lines(err)) == 1, err
    assert f"scheduler {http_server}: no answer as a Dask scheduler within 2 s" in err, err
    assert elapsed < 60.0, elapsed  # hang-catching only; the refusal comes at the stated 2 s
    assert not (tmp_path / "out" / "trials.csv.partial").exists()
    assert not list((tmp_path / "out").glob("readings/*.json"))


@pytest.mark.slow
def test_a_scheduler_without_workers_is_refused_within_the_stated_time(tmp_path, capfd, monkeypatch):
    from mosaic_drake.cli import main

    monkeypatch.setenv("MOSAIC_DRAKE_CLUSTER_TIMEOUT", "3")
    with _processes() as started:
        address, _ = _start_scheduler(tmp_path, started)
        for command in ("sweep", "study"):
            status = main([command, "--scheduler", address, "--trials", "2", "--no-progress",
                           "--out", str(tmp_path / command)])
            err = capfd.readouterr().err
            assert status == 2 and len(_lines(err)) == 1, err
            assert "is a Dask scheduler with no worker (waited 3 s" in err, err
            assert not (tmp_path / command / "trials.csv.partial").exists()


# --- 4. derived ranges before any work -------------------------------------------------------------

@pytest.mark.parametrize("command", ["study", "sweep"])
def test_a_last_seed_beyond_the_range_is_refused_before_any_work(command, tmp_path, capfd):
    from mosaic_drake.cli import main

    start = time.perf_counter()
    status = main([command, "--seed", "4294967295", "--trials", "2", "--no-progress", "--out", str(tmp_path / "o")])
    err = capfd.readouterr().err
    assert status == 2 and len(_lines(err)) == 1 and "seed" in err and "4294967296" in err, err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").rglob("*.json"))
    assert time.perf_counter() - start < 60.0  # hang-catching only


# --- 1 and 2 with real processes -------------------------------------------------------------------

#: A sweep of 16 batches of 3 trials, 10 s each (a batch costs its ticks, whatever its size).
SWEEP_YAML = "R_values: [0.002, 0.01]\ntrials: 12\nduration: 10.0\nbatch_size: 3\n"
TRIALS = 12
TOTAL = 2 * 2 * TRIALS


def _sweep(folder: Path) -> list:
    config = folder / "sweep.yaml"
    if not config.exists():
        config.write_text(SWEEP_YAML)
    return ["sweep", "--config", config, "--no-progress"]


def _reference(folder: Path, started: list) -> list[dict]:
    """The same sweep run whole on local workers: its trials.csv rows."""
    proc = _start(_command(*_sweep(folder.parent), "--workers", "2", "--out", folder))
    started.append(proc)
    out, err = proc.communicate(timeout=HANG)
    assert proc.returncode == 0, err
    return _trial_rows(folder / "trials.csv")


def _assert_incomplete(proc, out_dir: Path) -> int:
    """The run exited 1 saying how many trials were not run; nothing lost counts anywhere. Returns the
    number that ran."""
    out, err = proc.communicate(timeout=HANG)
    lines = _lines(err)
    assert proc.returncode == 1, err
    assert "Traceback" not in err, err
    last = lines[-1]
    assert last.startswith("mosaic-drake: error: ") and " trials were not run (" in last, err
    missing = int(last.split("error: ")[1].split(" of ")[0])
    assert f" of {TOTAL} trials were not run" in last and "rerun the same command" in last, last
    assert 0 < missing < TOTAL
    assert not (out_dir / "sweep.csv").exists() and not (out_dir / "trials.csv").exists()
    rows = _trial_rows(out_dir / "trials.csv.partial")
    assert len(rows) == TOTAL - missing == len(set(_cells(rows)))  # only trials that ran, each once
    assert all(r["error"] == "" for r in rows)  # a lost trial is not a failed one
    return len(rows)


def _assert_completed_by_rerun(out_dir: Path, ran: int, reference: list[dict], started: list) -> None:
    proc = _start(_command(*_sweep(out_dir.parent), "--workers", "2", "--out", out_dir))
    started.append(proc)
    out, err = proc.communicate(timeout=HANG)
    assert proc.returncode == 0, err
    assert f"sweep: {ran} of {TOTAL} trials already ran" in err and f"running the {TOTAL - ran} missing" in err
    rows = _trial_rows(out_dir / "trials.csv")
    key = lambda r: (r["R"], r["imitation"], int(r["seed"]))  # noqa: E731
    assert sorted(rows, key=key) == sorted(reference, key=key)  # the same numbers as one whole run
    cells = _trial_rows(out_dir / "sweep.csv")
    assert [int(c["trials"]) for c in cells] == [TRIALS] * 4
    assert not (out_dir / "trials.csv.partial").exists()


@pytest.mark.slow
def test_a_sweep_that_loses_a_local_worker_counts_no_lost_trial_and_a_rerun_completes_it(tmp_path):
    with _processes() as started:
        reference = _reference(tmp_path / "reference", started)
        out_dir = tmp_path / "out"
        env = dict(os.environ, MOSAIC_DRAKE_RETRIES="0")  # lost work is not run again: it stays lost
        proc = _start(_command(*_sweep(tmp_path), "--workers", "2", "--out", out_dir), env=env)
        started.append(proc)
        _wait_for(lambda: _rows(out_dir / "trials.csv.partial") >= 1, "a trial row", proc)
        workers = _children(proc.pid)
        assert workers, "no worker process"
        os.kill(workers[0], signal.SIGKILL)
        ran = _assert_incomplete(proc, out_dir)
        _assert_completed_by_rerun(out_dir, ran, reference, started)


@pytest.mark.slow
def test_a_sweep_that_loses_a_dask_worker_then_the_scheduler_counts_no_lost_trial_and_a_rerun_completes_it(
        tmp_path):
    with _processes() as started:
        reference = _reference(tmp_path / "reference", started)
        address, scheduler = _start_scheduler(tmp_path, started)
        workers = [_start_worker(tmp_path, address, started, n) for n in range(2)]
        _wait_for_workers(address, 2)
        out_dir = tmp_path / "out"
        proc = _start(_command(*_sweep(tmp_path), "--scheduler", address, "--out", out_dir))
        started.append(proc)
        partial = out_dir / "trials.csv.partial"
        _wait_for(lambda: _rows(partial) >= 1, "a trial row", proc)
        os.killpg(workers[0].pid, signal.SIGKILL)
        workers[0].wait(timeout=60)
        seen = _rows(partial)
        _wait_for(lambda: _rows(partial) > seen, "a row after the worker died", proc)
        os.killpg(scheduler.pid, signal.SIGKILL)
        scheduler.wait(timeout=60)
        ran = _assert_incomplete(proc, out_dir)
        _assert_completed_by_rerun(out_dir, ran, reference, started)


@pytest.mark.slow
def test_a_second_sweep_on_the_same_out_is_refused_at_once_and_the_first_is_intact(tmp_path):
    with _processes() as started:
        out_dir = tmp_path / "out"
        (tmp_path / "sweep.yaml").write_text(SWEEP_YAML.replace(f"trials: {TRIALS}", "trials: 30"))
        first = _start(_command(*_sweep(tmp_path), "--workers", "1", "--out", out_dir))
        started.append(first)
        _wait_for(lambda: _rows(out_dir / "trials.csv.partial") >= 1, "a trial row", first)
        second = _start(_command("sweep", "--R-values", "0.005", "--trials", "3", "--seed", "1000",
                                 "--workers", "1", "--no-progress", "--out", out_dir))
        started.append(second)
        out, err = second.communicate(timeout=HANG)
        assert first.poll() is None, "the first sweep ended before the second was refused"
        assert second.returncode == 2 and len(_lines(err)) == 1, err
        assert f"is in use by another run (PID {first.pid}" in err and "--out" in err, err
        out, err = first.communicate(timeout=HANG)
        assert first.returncode == 0, err
        rows = _trial_rows(out_dir / "trials.csv")
        assert all(set(r) == set(TrialsFile.COLUMNS) and None not in r.values() for r in rows)
        expected = sorted((R, imitation, str(seed)) for R in ("0.002", "0.01") for imitation in ("False", "True")
                          for seed in range(30))
        assert _cells(rows) == expected  # every one of the first's trials, once, and none of the second's


# --- 5. no window for Ctrl-C ----------------------------------------------------------------------

def _maps(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return ""


def _assert_interrupted_in_one_line(proc, err: str) -> None:
    assert proc.returncode == 130, err
    lines = _lines(err)
    assert len(lines) == 1 and lines[0].startswith("mosaic-drake: interrupted"), err


@pytest.mark.slow
def test_ctrl_c_during_start_up_and_bursts_during_a_sweep_give_130_and_one_line_ten_times(tmp_path):
    with _processes() as started:
        for attempt in range(10):
            # One Ctrl-C during the start-up imports: once numpy is mapped (the first heavy import),
            # or once pydrake is (deep in them).
            out_dir = tmp_path / f"start-{attempt}"
            proc = _start(_command("sweep", "--no-progress", "--out", out_dir))
            started.append(proc)
            library = "numpy" if attempt % 2 == 0 else "pydrake"
            _wait_for(lambda: library in _maps(proc.pid), f"{library} mapped", proc)
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=HANG)
            _assert_interrupted_in_one_line(proc, err)

            # Six quick Ctrl-Cs once trials are running.
            out_dir = tmp_path / f"sweep-{attempt}"
            proc = _start(_command("sweep", "--R-values", "0.01", "--trials", "40", "--engine", "per-trial",
                                   "--workers", "2", "--no-progress", "--out", out_dir))
            started.append(proc)
            _wait_for(lambda: _rows(out_dir / "trials.csv.partial") >= 1, "a trial row", proc)
            for _ in range(6):
                proc.send_signal(signal.SIGINT)
                time.sleep(0.01 * attempt)  # bursts from back-to-back to 90 ms apart
            out, err = proc.communicate(timeout=HANG)
            _assert_interrupted_in_one_line(proc, err)
            assert "trials done, results kept in" in err, err
            deadline = time.perf_counter() + 60
            while _group_alive(proc.pid) and time.perf_counter() < deadline:
                time.sleep(0.05)
            assert _group_alive(proc.pid) == []  # no worker left behind


# --- 5. nothing heavy at import ---------------------------------------------------------------------

def test_swingup_is_refused_in_one_line_from_a_deleted_working_directory(tmp_path):
    gone = tmp_path / "gone"
    gone.mkdir()
    with _processes() as started:
        probe = _start([sys.executable, "-c", "import os; os.rmdir(os.getcwd()); os.execv(*__import__('json')"
                        ".loads(os.environ['ARGV']))"], cwd=gone,
                       env=dict(os.environ, ARGV=json.dumps([sys.executable, _command("swingup", "--R", "-1")])))
        started.append(probe)
        out, err = probe.communicate(timeout=HANG)
        assert probe.returncode == 2, err
        assert _lines(err) == ["mosaic-drake: error: R must be finite and > 0, got -1.0."], err
        code = ("import mosaic_drake, mosaic_drake.cli; from mosaic_drake.plants import cartpole; "
                "print(cartpole.cartpole_parameters.cache_info().currsize)")
        proc = _start([sys.executable, "-c", code])
        started.append(proc)
        out, err = proc.communicate(timeout=HANG)
        assert proc.returncode == 0 and out.strip() == "0", err  # the model is not parsed at import


# --- a worker's refusal reaches the command as itself -------------------------------------------

def _refusing_derivative(X, U):
    if multiprocessing.parent_process() is not None:  # in a worker process
        raise InvalidParameterError("derivative", "this plant refuses to run in a worker process.")
    return plant_spec("pendulum").derivative(X, U)


REFUSING_PLANT = dataclasses.replace(plant_spec("pendulum"), name="refusing-pendulum",
                                     derivative=_refusing_derivative)


@pytest.mark.slow
def test_a_workers_refusal_reaches_the_command_as_the_same_line(tmp_path, capfd):
    from mosaic_drake.cli import main

    status = main(["sweep", "--plant", f"{__name__}:REFUSING_PLANT", "--R-values", "0.01", "--trials", "4",
                   "--workers", "2", "--no-progress", "--out", str(tmp_path / "out")])
    err = capfd.readouterr().err
    assert status == 2, err
    assert _lines(err)[-1] == "mosaic-drake: error: this plant refuses to run in a worker process.", err
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "trials.csv.partial").exists()
