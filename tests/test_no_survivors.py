"""A test run killed during a Dask test leaves no process behind.

Each test here runs pytest on one of the Dask tests in a subprocess, with a unique marker in its
environment (every process it starts inherits it: the test process, an xdist worker, `dask scheduler`,
`dask worker`, anything they spawn). Once the Dask processes are up, pytest is killed with SIGKILL, so
nothing of it runs after (no fixture teardown, no atexit); then no process carrying the marker may
remain. The Dask processes die with the test process by PR_SET_PDEATHSIG (tests/storage/test_lost_work.py's
_start; workers without a nanny, whose worker process and resource tracker would not), and an xdist
worker (the test process under `-n`) ends when its pytest's pipe closes. Run both ways.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from .storage.test_lost_work import _start

ROOT = Path(__file__).resolve().parents[1]
MARKER = "MOSAIC_DRAKE_TEST_MARKER"
HANG = 600.0  # seconds: only catches a hang
DEATH = 10.0  # seconds for a SIGKILLed tree to be gone; PR_SET_PDEATHSIG acts at once


def _marked(marker: str) -> dict[int, str]:
    """Live (not zombie) processes whose environment holds MARKER=marker: pid -> command line."""
    needle = f"{MARKER}={marker}".encode()
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if needle not in (entry / "environ").read_bytes().split(b"\0"):
                continue
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:  # gone, or not ours to read
            continue
        if state not in ("Z", "X"):
            found[int(entry.name)] = cmdline.strip()
    return found


def _dask(processes: dict[int, str], role: str) -> list[int]:
    return [pid for pid, cmd in processes.items() if f"/dask {role}" in cmd]


BATCHED = "tests/systems/test_batched.py::test_a_sweep_on_a_dask_cluster_equals_the_local_sweep_even_when_a_worker_dies"
LOST_WORK = ("tests/storage/test_lost_work.py::test_a_sweep_that_loses_a_dask_worker_then_the_scheduler_counts_no_lost_"
             "trial_and_a_rerun_completes_it")
NO_WORKERS = "tests/storage/test_lost_work.py::test_a_scheduler_without_workers_is_refused_within_the_stated_time"


@pytest.mark.slow
@pytest.mark.parametrize("test, workers, xdist", [
    (BATCHED, 2, "-n0"),  # the test process is pytest
    (BATCHED, 2, "-n1"),  # the test process is an xdist worker, as in .ci/run
    (LOST_WORK, 2, "-n1"),
    (NO_WORKERS, 0, "-n1"),
], ids=["batched-one-process", "batched-xdist", "lost-work-xdist", "scheduler-only-xdist"])
def test_sigkill_of_pytest_during_a_dask_test_leaves_no_process_behind(test, workers, xdist, tmp_path):
    marker = uuid.uuid4().hex
    env = dict(os.environ, **{MARKER: marker})
    log = open(tmp_path / "pytest.log", "w")
    proc = _start([sys.executable, "-m", "pytest", "-q", xdist, "-p", "no:cacheprovider", "-m", "slow or not slow",
                   f"--basetemp={tmp_path / 'base'}", test], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        start = time.monotonic()
        while True:
            alive = _marked(marker)
            if len(_dask(alive, "scheduler")) == 1 and len(_dask(alive, "worker")) == workers:
                break
            assert proc.poll() is None, f"pytest ended before the Dask processes were up:\n" \
                                        f"{(tmp_path / 'pytest.log').read_text()[-3000:]}"
            assert time.monotonic() - start < HANG, "no Dask processes"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)  # pytest alone: its children are on their own now
        proc.wait(timeout=HANG)
        killed = time.monotonic()
        while (survivors := _marked(marker)) and time.monotonic() - killed < DEATH:
            time.sleep(0.05)
        assert not survivors, f"alive {DEATH} s after pytest was killed: {survivors}"
        print(f"{test} {xdist}: gone {time.monotonic() - killed:.2f} s after pytest's SIGKILL:", alive)
    finally:
        for pid in _marked(marker):  # never leave one behind, even when the test fails
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        log.close()
