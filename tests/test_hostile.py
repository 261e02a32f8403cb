"""A catalogue of hostile inputs: the CLI, the Python API, files, outputs, resources,
numeric extremes, silent nonsense, encodings, the network and --help.

Every case asserts the clean behaviour of the input policy (README, "Inputs, outputs and
resources"): a CLI refusal exits 2 with ONE line on stderr naming the parameter and no traceback; an
API refusal raises InvalidParameterError (or TeacherFileError) naming it; nothing the user had is
changed (bytes, mtime, file type). Where the right answer is a sensible result, that is asserted.

What runs where, and why:

* In the test process (tests/_inprocess.py), so that a case costs its own work and not a pydrake
  import: every CLI refusal (sections 1-3) and the observe runs of section 5, through
  ``mosaic_drake.cli.main(argv)`` in the case's folder, with its exit status and what reaches file
  descriptors 1 and 2 taken as a child's would be (an escaping exception is a traceback and status 1;
  warnings print as a fresh interpreter prints them); every Python-API case (sections 2 and 4) as a
  direct call; --help (section 9: argparse reads COLUMNS each time it formats a page, so the width is
  set per case). Each call runs under a watchdog (a hang fails the case), an address-space limit like
  a child's (a memory blow-up is a MemoryError, not a dead test process) and a check that it left the
  working directory, the environment, the SIGTERM/SIGINT handlers and sys.stdout/stderr as they were.
  Section 2's hostile teachers are read with zlib's inflation metered and capped (InflateMeter), so a
  zip bomb that were not refused would be stopped at 64 MiB, not inflated into the test process.
* In processes of their own, where the process boundary is the point:
  - a closed stdout (section 6), where the exit status of the process is what is checked: an
    interpreter that starts with descriptor 1 closed is a child of its own per case; a stdout pipe
    whose read end goes away before anything is written is a child forked from one server
    (tests/_inprocess.py serve: its own process and exit status, the streams its interpreter start
    made, only the pydrake import shared);
  - a terminal's encoding (section 7): PYTHONIOENCODING and the C locale act when an interpreter
    starts, so one server is started with each environment and each command runs in a child forked
    from it;
  - the network (section 8): the listening sockets a process holds, read from /proc; one child per case.
  Every child has its own session, an address-space limit and a timeout that only catches hangs.

No case is bounded in seconds: "refused before reading it all" is asserted on the work done (bytes
the process read, bytes inflated, memory allocated), each meter shown to see what it measures.
"""

from __future__ import annotations

import contextlib
import gc
import json
import os
import resource
import signal
import stat
import subprocess
import sys
import time
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest
from pydrake.examples import AcrobotPlant
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.framework import DiagramBuilder

from mosaic_drake import (
    ACROBOT_EQUILIBRIA,
    AddAcrobot,
    AddMosaicController,
    AddMosaicModule,
    AddTorqueNoise,
    LearnConfig,
    ObserveConfig,
    SweepConfig,
    SwingUpConfig,
    acrobot_modules,
    build_modules,
    imitate,
    learner_config,
    load_config,
    load_teacher,
    observe,
    responsibility,
    run_sweep,
    save_teacher,
)
from mosaic_drake.experiments.batch import run_batch
from mosaic_drake.storage.teacher import Teacher
from mosaic_drake.systems.batched import BatchTrial

from ._inprocess import Hung, InflateMeter, OverBudget, bytes_read, call_api, run_main

PY = sys.executable
#: Timeouts only turn a hang into a failing case; they bound nothing a busy machine could exceed.
WORK_TIMEOUT = 600  # s: for commands that do real work
REFUSAL_TIMEOUT = 300  # s: a refusal comes before any work
MEMORY_LIMIT = 4 * 2**30  # bytes of address space per child: a memory blow-up fails, not the machine
INFLATE_BUDGET = 64 * 2**20  # bytes an in-process teacher case may inflate before it is stopped


# --- helpers -------------------------------------------------------------------------------------

def _limits():
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


class Run:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr

    def __repr__(self):
        return f"<exit {self.returncode}; stderr {self.stderr[-600:]!r}; stdout {self.stdout[-300:]!r}>"


def run(argv, cwd, *, env=None, timeout=REFUSAL_TIMEOUT, stdout=subprocess.PIPE, prefix=None) -> Run:
    """Runs ``argv`` in a child, in its own session with a memory limit; on timeout kills that session
    and fails. For the cases where the process boundary is the point; the rest use :func:`cli`."""
    full = (prefix or [PY, "-m", "mosaic_drake"]) + [str(a) for a in argv]
    proc = subprocess.Popen(full, cwd=cwd, env=env, stdout=stdout, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=_limits, text=True,
                            errors="replace")
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"hung: {' '.join(full[2:])} ran over {timeout} s and was killed")
    return Run(proc.returncode, out or "", err or "")


def cli(argv, cwd, *, timeout=REFUSAL_TIMEOUT):
    """``mosaic-drake argv`` in ``cwd``, in this process (see tests/_inprocess.py): its exit status,
    stdout and stderr as a child's would be. A hang or an inflation over budget fails the case."""
    try:
        return run_main(argv, cwd, timeout=timeout)
    except (Hung, OverBudget) as exc:
        pytest.fail(f"mosaic-drake {' '.join(map(str, argv))}: {exc!r}")


def api(function, cwd: Path, timeout=REFUSAL_TIMEOUT) -> dict:
    """``function()`` in ``cwd``, in this process: ``{"ok": True, "value"}`` or the exception's
    ``type``, ``kinds`` (its classes' names), ``parameter`` and ``message``."""
    try:
        return call_api(function, cwd, timeout=timeout)
    except (Hung, OverBudget) as exc:
        pytest.fail(f"{getattr(function, '__qualname__', function)}: {exc!r}")


def lines(text):
    return [line for line in text.splitlines() if line.strip()]


def _names(stderr, words):
    low = stderr.lower()
    for word in words:
        options = word if isinstance(word, tuple) else (word,)
        assert any(o.lower() in low for o in options), f"stderr does not name {options}: {stderr!r}"


def assert_refused(r, *words):
    assert "Traceback" not in r.stderr, r
    assert r.returncode == 2, r
    assert len(lines(r.stderr)) == 1, f"want one line on stderr: {r}"
    assert r.stdout == "", f"a refusal prints nothing on stdout (nothing ran): {r}"
    _names(r.stderr, words)


def snapshot(root: Path) -> dict:
    """Every entry under ``root``: its type, mtime and (regular files) bytes."""
    state = {}
    for p in sorted(root.rglob("*")):
        st = os.lstat(p)
        kind = stat.S_IFMT(st.st_mode)
        data = p.read_bytes() if stat.S_ISREG(st.st_mode) else None
        state[str(p.relative_to(root))] = (kind, st.st_mtime_ns, data)
    return state


def assert_unchanged(before: dict, after: dict, *, allow_new=False):
    for name, (kind, mtime, data) in before.items():
        assert name in after, f"{name} was removed"
        k2, m2, d2 = after[name]
        assert k2 == kind, f"{name} changed type {stat.filemode(kind)} -> {stat.filemode(k2)}"
        assert d2 == data, f"{name} was rewritten"
        assert m2 == mtime, f"{name} was touched"
    if not allow_new:
        assert set(after) == set(before), f"new files: {sorted(set(after) - set(before))}"


# --- shared inputs -------------------------------------------------------------------------------

@pytest.fixture(scope="session")
def teacher_file(tmp_path_factory):
    """A successful swing-up saved as a teacher (t, x, u, lam, config), made once."""
    folder = tmp_path_factory.mktemp("teacher")
    r = cli(["swingup", "--duration", "15", "--save", "t.npz", "--json"], folder, timeout=WORK_TIMEOUT)
    assert r.returncode == 0 and json.loads(r.stdout)["success"], r
    return folder / "t.npz"


def _fill_work(folder: Path, teacher_file: Path) -> Path:
    (folder / "t.npz").write_bytes(teacher_file.read_bytes())
    with np.load(teacher_file) as a:
        rows = np.column_stack([a["t"], a["x"]])
    (folder / "t.csv").write_text("t,theta1,theta2,theta1dot,theta2dot\n"
                                  + "\n".join(",".join(repr(float(v)) for v in row) for row in rows[:300]) + "\n")
    (folder / "s.yaml").write_text("R: 0.002\nduration: 1\n")
    (folder / "d").mkdir()
    (folder / "f.txt").write_text("keep me\n")
    return folder


@pytest.fixture
def work(tmp_path, teacher_file):
    """tmp_path holding t.npz (the teacher), t.csv, s.yaml, a folder d/ and a regular file f.txt."""
    return _fill_work(tmp_path, teacher_file)


def _npz_bytes(**arrays):
    import io
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _small_teacher(n=200, dt=0.01, lam=None):
    t = np.arange(n) * dt
    x = np.column_stack([np.pi / 6 + 0.1 * np.sin(t), 0.1 * np.cos(t), np.zeros(n), np.zeros(n)])
    out = dict(t=t, x=x)
    if lam is not None:
        out["lam"] = lam
    return out


def _npy_header(shape, dtype="<f8"):
    header = "{'descr': '%s', 'fortran_order': False, 'shape': %r, }" % (dtype, tuple(shape))
    header = header + " " * (63 - (len(header) + 10) % 64) + "\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode()


def _make_bomb(path: Path, rows: int):
    """A compressed npz whose x.npy member expands to rows·4·8 bytes (zeros), written in chunks."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        z.writestr("t.npy", _npz_member(np.arange(2.0)))
        with z.open("x.npy", "w", force_zip64=True) as f:
            f.write(_npy_header((rows, 4)))
            chunk = bytes(2**24)
            left = rows * 32
            while left > 0:
                f.write(chunk[:min(left, len(chunk))])
                left -= len(chunk)


def _npz_member(array):
    import io
    b = io.BytesIO()
    np.save(b, array)
    return b.getvalue()


def _declared_size_lie(path: Path):
    """A small stored npz whose central directory says x.npy is ~4 GB uncompressed."""
    data = _npz_bytes(**_small_teacher(10))
    path.write_bytes(data)
    raw = bytearray(data)
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("x.npy")
    # the central directory entry's "uncompressed size" field (offset 24 from its signature)
    cd = raw.find(b"PK\x01\x02", 0)
    while cd >= 0:
        name_len = int.from_bytes(raw[cd + 28:cd + 30], "little")
        name = bytes(raw[cd + 46:cd + 46 + name_len])
        if name == info.filename.encode():
            raw[cd + 24:cd + 28] = (0xFFFFFFF0).to_bytes(4, "little")
        cd = raw.find(b"PK\x01\x02", cd + 4)
    # and the local header's (offset 22)
    raw[info.header_offset + 22:info.header_offset + 26] = (0xFFFFFFF0).to_bytes(4, "little")
    path.write_bytes(bytes(raw))


@pytest.fixture(scope="session")
def big_files(tmp_path_factory):
    """The expensive hostile files, made once: a >1 GB zip bomb and a CSV of 10⁷ rows."""
    folder = tmp_path_factory.mktemp("big")
    _make_bomb(folder / "bomb.npz", 2**25 + 2**21)  # 1.13 GB of zeros, ~5 MB on disk
    _write_counting_csv(folder / "rows.csv", 10**7)
    return folder


def _write_counting_csv(path: Path, rows: int) -> None:
    """The teacher header, then the rows f"{i},0,0,0,0" for i = 0 … rows-1, their digits made with numpy
    a block at a time (numbers of one length, at most 10⁶ of them), not formatted one by one."""
    suffix = np.frombuffer(b",0,0,0,0\n", dtype=np.uint8)
    with open(path, "wb") as f:
        f.write(b"t,theta1,theta2,theta1dot,theta2dot\n")
        lo = 0
        while lo < rows:
            digits = len(str(lo))
            hi = min(rows, 10**digits, lo + 10**6)
            numbers = np.arange(lo, hi, dtype=np.int64)
            block = np.empty((hi - lo, digits + suffix.size), dtype=np.uint8)
            for k in range(digits):
                block[:, digits - 1 - k] = 48 + (numbers // 10**k) % 10
            block[:, digits:] = suffix
            f.write(block.tobytes())
            lo = hi


def hostile_file(kind: str, folder: Path, big: Path | None = None) -> Path:
    """Writes the hostile teacher file ``kind`` into ``folder``; returns its path."""
    p = folder / ("h.csv" if kind.startswith("csv") else "h.npz")
    if kind == "random-bytes":
        p.write_bytes(os.urandom(4096))
    elif kind == "empty":
        p.write_bytes(b"")
    elif kind == "truncated":
        data = _npz_bytes(**_small_teacher())
        p.write_bytes(data[: len(data) // 2])
    elif kind == "zip-not-npy":
        with zipfile.ZipFile(p, "w") as z:
            z.writestr("t.npy", b"hello")
            z.writestr("x.npy", b"world")
    elif kind == "pickled-object":
        arrays = _small_teacher()
        x = np.empty(arrays["x"].shape, dtype=object)
        x[...] = 0.0
        np.savez(p, t=arrays["t"], x=x)
    elif kind == "huge-declared-shape":
        with zipfile.ZipFile(p, "w") as z:
            z.writestr("t.npy", _npz_member(np.arange(2.0)))
            z.writestr("x.npy", _npy_header((10**12, 4)) + bytes(64))
    elif kind == "declared-size-lie":
        _declared_size_lie(p)
    elif kind == "zip-bomb":
        p = big / "bomb.npz"
    elif kind == "csv-10M-rows":
        p = big / "rows.csv"
    elif kind == "nan":
        arrays = _small_teacher()
        arrays["x"][5, 0] = np.nan
        np.savez(p, **arrays)
    elif kind == "t-decreasing":
        arrays = _small_teacher()
        arrays["t"][10] = 0.0
        np.savez(p, **arrays)
    elif kind == "missing-x":
        np.savez(p, t=np.arange(10.0))
    elif kind == "complex-x":
        arrays = _small_teacher()
        np.savez(p, t=arrays["t"], x=arrays["x"].astype(complex))
    elif kind == "spans-1e6-s":
        t = np.linspace(0.0, 1e6, 10)
        np.savez(p, t=t, x=np.tile([np.pi / 6, 0, 0, 0], (10, 1)))
    elif kind == "x-1e300":
        arrays = _small_teacher()
        arrays["x"][50:, 2] = 1e300
        np.savez(p, **arrays)
    elif kind == "csv-nan":
        p.write_text("t,theta1,theta2,theta1dot,theta2dot\n0,0,0,0,0\n0.01,nan,0,0,0\n")
    elif kind == "csv-binary":
        p.write_bytes(b"\xff\xfe\x00\x01" * 1000)
    elif kind == "csv-spans-1e6-s":
        p.write_text("t,theta1,theta2,theta1dot,theta2dot\n"
                     + "".join(f"{float(v)!r},0.5,0,0,0\n" for v in np.linspace(0, 1e6, 10)))
    elif kind == "directory":
        p.mkdir()
    else:
        raise AssertionError(kind)
    return p


FILE_KINDS = ["random-bytes", "empty", "truncated", "zip-not-npy", "pickled-object", "huge-declared-shape",
              "declared-size-lie", "zip-bomb", "csv-10M-rows", "nan", "t-decreasing", "missing-x",
              "complex-x", "spans-1e6-s", "csv-nan", "csv-binary", "csv-spans-1e6-s", "directory"]
#: what the refusal must also say, beyond the file's name: every phrase
FILE_WORDS = {"random-bytes": ["not an .npz archive (expected a zip of .npy arrays)"],
              "empty": ["not an .npz archive (expected a zip of .npy arrays)"],
              "truncated": ["not an .npz archive of .npy arrays"],
              "zip-not-npy": ["not an .npz archive of .npy arrays"],
              "pickled-object": ["needs pickle to load, which is refused"],
              "huge-declared-shape": ["member 'x.npy' declares shape (1000000000000, 4)"],
              "declared-size-lie": ["bytes uncompressed; the limit is", "MOSAIC_DRAKE_MAX_TEACHER_BYTES"],
              "zip-bomb": ["1140850960 bytes uncompressed; the limit is", "MOSAIC_DRAKE_MAX_TEACHER_BYTES"],
              "csv-10M-rows": ["more than 2000000 samples", "MOSAIC_DRAKE_MAX_TEACHER_SAMPLES"],
              "nan": ["array 'x' holds NaN or inf"],
              "t-decreasing": ["'t' must strictly increase"],
              "missing-x": ["missing array(s) ['x']"],
              "complex-x": ["array 'x' must be numeric"],
              "spans-1e6-s": ["spans 1e+06 s", "MOSAIC_DRAKE_MAX_TICKS"],
              "csv-nan": ["line 3, column 'theta1' holds nan (NaN or inf)"],
              "csv-binary": ["not UTF-8 text"],
              "csv-spans-1e6-s": ["spans 1e+06 s", "MOSAIC_DRAKE_MAX_TICKS"],
              "directory": ["is a folder"]}
assert set(FILE_WORDS) == set(FILE_KINDS)


# --- 1. the CLI: refusals ------------------------------------------------------------------------

CLI_REFUSALS = [
    # numeric extremes
    ("swingup-R-1e308", ["swingup", "--R", "1e308"], ["R must lie in", "1e+308"]),
    ("swingup-R-1e-300", ["swingup", "--R", "1e-300"], ["R must lie in", "1e-300"]),
    ("swingup-R-negative", ["swingup", "--R", "-1"], ["R must be finite and > 0", "-1.0"]),
    ("swingup-R-nan", ["swingup", "--R", "nan"], ["argument --R: expected a finite number", "'nan'"]),
    ("swingup-R-inf", ["swingup", "--R", "inf"], ["argument --R: expected a finite number", "'inf'"]),
    ("swingup-sigma-1e-300", ["swingup", "--sigma", "1e-300"], ["sigma"]),
    ("swingup-sigma-1e300", ["swingup", "--sigma", "1e300"], ["sigma"]),
    ("swingup-sigma-0", ["swingup", "--sigma", "0"], ["sigma"]),
    ("swingup-epsilon-1e300", ["swingup", "--epsilon", "1e300"], ["epsilon"]),
    ("swingup-epsilon-negative", ["swingup", "--epsilon", "-1"], ["epsilon"]),
    ("swingup-theta1-1e20", ["swingup", "--theta1", "1e20"],
     ["initial_state entries must lie within ±1000", "theta1"]),
    # "--theta1 -inf" would be refused as a flag without its value: "=" hands the value over
    ("swingup-theta1-minus-inf", ["swingup", "--theta1=-inf"],
     ["argument --theta1: expected a finite number", "'-inf'"]),
    ("swingup-theta1-nan", ["swingup", "--theta1", "nan"], ["argument --theta1: expected a finite number", "'nan'"]),
    ("swingup-theta2-of-a-pendulum", ["swingup", "--plant", "pendulum", "--theta2", "1"],
     ["--theta2 is the acrobot's", "one joint"]),
    ("swingup-initial-state-1e20", ["swingup", "--initial-state", "1e20,0,0,0"],
     ["initial_state entries must lie within ±1000", "theta1"]),
    ("swingup-initial-state-short", ["swingup", "--initial-state", "0,0,0"], ["initial"]),
    ("swingup-torque-limit-0", ["swingup", "--torque-limit", "0"], ["torque"]),
    ("swingup-seed-negative", ["swingup", "--seed", "-1"], ["seed"]),
    ("swingup-seed-2**40", ["swingup", "--seed", str(2**40)], ["seed"]),
    ("swingup-seed-float", ["swingup", "--seed", "1.5"], ["seed"]),
    ("swingup-unknown-flag", ["swingup", "--bogus"], ["--bogus"]),
    ("no-command", [], ["arguments are required: command"]),
    ("unknown-command", ["frobnicate"], ["invalid choice: 'frobnicate'"]),
    # resources
    ("swingup-duration-1e9", ["swingup", "--duration", "1e9"], ["duration"]),
    ("swingup-duration-0", ["swingup", "--duration", "0"], ["duration"]),
    ("swingup-config-dt-1e-9", ["swingup", "--config", "{tmp}/dt.yaml"], ["dt.yaml", "dt must lie in"]),
    ("swingup-config-duration-1e9", ["swingup", "--config", "{tmp}/long.yaml"], ["duration"]),
    ("swingup-config-R-1e308", ["swingup", "--config", "{tmp}/R.yaml"], ["R.yaml", "R must lie in"]),
    ("swingup-config-unknown-key", ["swingup", "--config", "{tmp}/unknown.yaml"], ["bogus_key"]),
    ("swingup-config-python-tag", ["swingup", "--config", "{tmp}/tag.yaml"], ["config"]),
    ("swingup-config-missing", ["swingup", "--config", "{tmp}/nope.yaml"], ["config"]),
    ("swingup-config-is-folder", ["swingup", "--config", "{tmp}/d"], ["config"]),
    ("learn-duration-1e9", ["learn", "--duration", "1e9"], ["duration"]),
    ("learn-episodes-1e9", ["learn", "--episodes", str(10**9)], ["episodes"]),
    ("learn-episodes-0", ["learn", "--episodes", "0"], ["episodes"]),
    ("learn-perturb-1e300", ["learn", "--perturb", "1e300"], ["perturb"]),
    ("learn-both-torque-limits", ["learn", "--torque-limit", "5", "--no-torque-limit"], ["torque-limit"]),
    ("sweep-workers-10000", ["sweep", "--workers", "10000", "--no-progress"], ["workers"]),
    ("sweep-workers-negative", ["sweep", "--workers", "-1", "--no-progress"], ["workers"]),
    ("sweep-trials-1e9", ["sweep", "--trials", str(10**9), "--no-progress"], ["trials"]),
    ("sweep-trials-0", ["sweep", "--trials", "0", "--no-progress"], ["trials"]),
    ("sweep-batch-size-negative", ["sweep", "--batch-size", "-1", "--no-progress"], ["batch"]),
    ("sweep-config-duration-1e9", ["sweep", "--config", "{tmp}/long.yaml", "--no-progress"], ["duration"]),
    ("sweep-R-values-1e308", ["sweep", "--R-values", "1e308", "--no-progress"], ["R_values must lie in"]),
    ("sweep-R-values-1e-300", ["sweep", "--R-values", "1e-300", "--no-progress"], ["R_values must lie in"]),
    ("sweep-R-values-negative", ["sweep", "--R-values", "0.01,-2", "--no-progress"],
     ["argument --R-values: expected positive finite numbers", "'0.01,-2'"]),
    ("study-trials-1e9", ["study", "--trials", str(10**9), "--no-progress"], ["trials"]),
    ("study-workers-10000", ["study", "--workers", "10000", "--no-progress"], ["workers"]),
    ("study-trials-0", ["study", "--trials", "0", "--no-progress"], ["trials"]),
    ("modules-R-1e308", ["modules", "--R", "1e308"], ["R must lie in", "(its diagonal)"]),
    ("modules-R-1e-300", ["modules", "--R", "1e-300"], ["R must lie in", "(its diagonal)"]),
    ("modules-R-0", ["modules", "--R", "0"], ["R must be positive definite"]),
    # observe / imitate with a teacher
    ("observe-missing-teacher", ["observe", "{tmp}/nope.npz"], ["nope.npz: no such file"]),
    ("imitate-without-teacher", ["imitate"], ["the following arguments are required: --teacher"]),
    ("observe-R-1e308", ["observe", "t.npz", "--R", "1e308"], ["R must lie in"]),
    ("observe-sigma-1e-300", ["observe", "t.npz", "--sigma", "1e-300"], ["sigma"]),
    ("observe-sigma-1e300", ["observe", "t.npz", "--sigma", "1e300"], ["sigma"]),
    ("observe-epsilon-1e300", ["observe", "t.npz", "--epsilon", "1e300"], ["epsilon"]),
    ("observe-R-nan", ["observe", "t.npz", "--R", "nan"], ["argument --R: expected a finite number"]),
    ("imitate-duration-1e9", ["imitate", "--teacher", "t.npz", "--duration", "1e9"], ["duration"]),
    ("imitate-R-1e308", ["imitate", "--teacher", "t.npz", "--R", "1e308"], ["R must lie in"]),
    ("imitate-sigma-1e-300", ["imitate", "--teacher", "t.npz", "--sigma", "1e-300"], ["sigma"]),
    # silent nonsense
    ("sweep-duplicate-R", ["sweep", "--R-values", "0.001,0.001", "--no-progress"], ["R_values must be distinct"]),
    ("sweep-duplicate-R-spelt-apart", ["sweep", "--R-values", "1e-3,0.0010", "--no-progress"],
     ["R_values must be distinct"]),
    ("swingup-wait-without-meshcat", ["swingup", "--wait"], ["--wait"]),
    ("swingup-json-wait-without-meshcat", ["swingup", "--json", "--wait", "--duration", "1"], ["--wait"]),
    ("imitate-wait-without-meshcat", ["imitate", "--teacher", "t.npz", "--wait"], ["--wait"]),
    ("swingup-meshcat-host-without-meshcat", ["swingup", "--meshcat-host", "0.0.0.0", "--html", "h.html"],
     ["--meshcat-host"]),
    ("imitate-meshcat-host-without-meshcat", ["imitate", "--teacher", "t.npz", "--meshcat-host", "*"],
     ["--meshcat-host"]),
    ("swingup-out-empty", ["swingup", "--out", ""], ["--out"]),
    ("swingup-plot-empty", ["swingup", "--json", "--plot", ""], ["--plot"]),
    ("swingup-html-empty", ["swingup", "--json", "--html", ""], ["--html"]),
    ("swingup-save-empty", ["swingup", "--json", "--save", ""], ["--save"]),
    ("sweep-out-empty", ["sweep", "--out", "", "--no-progress"], ["--out"]),
    ("diagrams-out-empty", ["diagrams", "--out", ""], ["--out"]),
    ("study-out-empty", ["study", "--out", "", "--no-progress"], ["--out"]),
]

CONFIG_FILES = {
    "dt.yaml": "dt: 1.0e-9\nsimulator: {integration_scheme: runge_kutta3, max_step_size: 1.0e-9, "
               "use_error_control: false}\n",
    "long.yaml": "duration: 1.0e+9\n",
    "R.yaml": "R: 1.0e+308\n",
    "unknown.yaml": "bogus_key: 1\n",
    "tag.yaml": "!!python/object/apply:os.system ['touch pwned']\n",
}


@pytest.mark.parametrize("argv, words", [c[1:] for c in CLI_REFUSALS], ids=[c[0] for c in CLI_REFUSALS])
def test_cli_refuses(work, argv, words):
    for name, text in CONFIG_FILES.items():
        (work / name).write_text(text)
    before = snapshot(work)
    r = cli([a.replace("{tmp}", str(work)) for a in argv], work)
    assert_refused(r, *words)
    assert_unchanged(before, snapshot(work))


# --- 2. files: hostile teachers through the CLI and the API -----------------------------------

def _meter_reads(path: Path) -> None:
    """bytes_read() sees what this process reads: reading 1 MiB of ``path`` counts at least 1 MiB."""
    start = bytes_read()
    with open(path, "rb", buffering=0) as f:
        got = len(f.read(2**20))
    assert got == 2**20 and bytes_read() - start >= got, "/proc/self/io rchar does not count reads"


def _refused_before_reading_it_all(path: Path, read: int) -> None:
    """The 10⁷-row CSV is refused at the sample limit (2·10⁶ rows by default): well before its end, its
    lines counted a chunk at a time up to the limit."""
    size = path.stat().st_size
    assert read < size / 2, f"read {read} bytes of the {size}-byte CSV before refusing it"


@contextlib.contextmanager
def _without_cyclic_gc(kind: str):
    """For the 10⁷-row CSV: should the package parse its rows before refusing (it counts the lines
    first, and refuses at the limit without parsing), each row's allocations would count towards a pass
    of the cyclic collector over this test process's whole heap; pausing it changes nothing asserted."""
    paused = kind == "csv-10M-rows" and gc.isenabled()
    if paused:
        gc.disable()
    try:
        yield
    finally:
        if paused:
            gc.enable()


def _refused_before_inflating(meter: InflateMeter) -> None:
    assert meter.inflated <= 2**20, f"inflated {meter.inflated} bytes of a >1 GB bomb before refusing it"


@pytest.mark.parametrize("kind", FILE_KINDS)
def test_cli_refuses_hostile_teacher(work, big_files, kind, monkeypatch):
    path = hostile_file(kind, work, big_files)
    if kind == "csv-10M-rows":
        _meter_reads(path)
    before = snapshot(work)
    meter = InflateMeter(monkeypatch, INFLATE_BUDGET)
    start = bytes_read()
    with _without_cyclic_gc(kind):
        r = cli(["observe", path, "--json"], work)
    read = bytes_read() - start
    assert_refused(r, path.name, *FILE_WORDS[kind])
    assert_unchanged(before, snapshot(work))
    if kind == "csv-10M-rows":
        _refused_before_reading_it_all(path, read)
    if kind == "zip-bomb":
        _refused_before_inflating(meter)


@pytest.mark.parametrize("kind", ["spans-1e6-s", "zip-bomb", "pickled-object"])
def test_cli_imitate_refuses_hostile_teacher(work, big_files, kind, monkeypatch):
    path = hostile_file(kind, work, big_files)
    meter = InflateMeter(monkeypatch, INFLATE_BUDGET)
    r = cli(["imitate", "--teacher", path, "--json"], work)
    assert_refused(r, path.name, *FILE_WORDS[kind])
    if kind == "zip-bomb":
        _refused_before_inflating(meter)


def assert_api_refused(result: dict, parameter: str | None = None, *, kind="InvalidParameterError", says=()):
    """Refused with an error of type ``kind`` exactly: an InvalidParameterError whose ``parameter`` is
    ``parameter``, or another (a TeacherFileError) whose message holds every phrase of ``says``."""
    assert not result["ok"], f"accepted: {result}"
    assert result["type"] == kind, f"wanted {kind}, got {result['type']}: {result['message']}"
    if kind == "InvalidParameterError":
        assert result["parameter"] == parameter, f"parameter {result['parameter']!r}, wanted {parameter!r}: {result}"
    for phrase in [says] if isinstance(says, str) else says:
        assert phrase in result["message"], f"does not say {phrase!r}: {result}"


@pytest.mark.parametrize("kind", FILE_KINDS)
def test_api_load_teacher_refuses(work, big_files, kind, monkeypatch):
    path = hostile_file(kind, work, big_files)
    if kind == "csv-10M-rows":
        _meter_reads(path)
    before = snapshot(work)
    if kind in ("spans-1e6-s", "csv-spans-1e6-s"):  # loading is fine; observing it must not run 10⁸ ticks
        def case():
            return observe(load_teacher(str(path))).duration
    else:
        def case():
            return repr(load_teacher(str(path)))[:80]
    meter = InflateMeter(monkeypatch, INFLATE_BUDGET)
    start = bytes_read()
    with _without_cyclic_gc(kind):
        result = api(case, work)
    read = bytes_read() - start
    assert_api_refused(result, kind="TeacherFileError", says=[str(path), *FILE_WORDS[kind]])
    assert_unchanged(before, snapshot(work))
    if kind == "csv-10M-rows":
        _refused_before_reading_it_all(path, read)
    if kind == "zip-bomb":
        _refused_before_inflating(meter)


def test_zip_bomb_is_refused_before_loading(work, big_files, monkeypatch):
    """The members' declared sizes are checked first: refusing the bomb inflates (next to) none of its
    1.13 GB and allocates a sliver of it. Both meters are shown to see what they measure first."""
    bomb = big_files / "bomb.npz"
    with zipfile.ZipFile(bomb) as z:
        declared = sum(m.file_size for m in z.infolist())
    assert declared > 2**30 and declared > 100 * bomb.stat().st_size
    meter = InflateMeter(monkeypatch, INFLATE_BUDGET)
    with zipfile.ZipFile(bomb) as z, z.open("x.npy") as f:  # the meter sees zipfile inflate
        f.read(2**20)
    assert meter.inflated >= 2**20, meter.inflated
    meter.inflated = 0
    tracemalloc.start()
    try:
        seen = np.ones(2**22)  # tracemalloc sees numpy's arrays: 32 MiB
        assert tracemalloc.get_traced_memory()[1] >= seen.nbytes
        del seen
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        result = api(lambda: load_teacher(bomb).x.shape, work)
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    assert_api_refused(result, kind="TeacherFileError", says=FILE_WORDS["zip-bomb"])
    _refused_before_inflating(meter)
    assert peak < 16 * 2**20, f"refusing the bomb allocated {peak} bytes"


# --- 3. outputs ----------------------------------------------------------------------------------

def _null_device(folder: Path) -> Path:
    """A character device like /dev/null, but in tmp_path (the suite may run as root, which could
    otherwise replace the real /dev/null)."""
    node = folder / "null"
    try:
        os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    except PermissionError:
        return Path("/dev/null")
    return node


OUTPUT_CASES = [
    ("observe-plot-onto-teacher", ["observe", "t.npz", "--plot", "t.npz"], ["--plot"]),
    ("observe-plot-onto-teacher-respelt", ["observe", "t.npz", "--plot", "d/../t.npz"], ["--plot"]),
    ("observe-plot-onto-csv-teacher", ["observe", "t.csv", "--plot", "t.csv"], ["--plot"]),
    ("observe-plot-onto-config", ["observe", "t.npz", "--config", "o.yaml", "--plot", "o.yaml"], ["--plot"]),
    ("imitate-plot-onto-teacher", ["imitate", "--teacher", "t.npz", "--plot", "t.npz"], ["--plot"]),
    ("imitate-html-onto-teacher", ["imitate", "--teacher", "t.npz", "--html", "t.npz"], ["--html"]),
    ("swingup-save-onto-config", ["swingup", "--config", "s.yaml", "--save", "s.yaml"], ["--save"]),
    ("swingup-plot-onto-config", ["swingup", "--config", "s.yaml", "--plot", "s.yaml"], ["--plot"]),
    ("swingup-plot-and-html-one-path", ["swingup", "--plot", "a.png", "--html", "a.png"],
     ["--html a.png is the same file as --plot"]),
    ("swingup-save-and-plot-one-path", ["swingup", "--json", "--save", "a.npz", "--plot", "a.npz"],
     ["--plot a.npz is the same file as --save"]),
    ("swingup-plot-and-out-default-clash", ["swingup", "--out", "d", "--plot", "d/swingup.html"],
     ["--html d/swingup.html is the same file as --plot"]),
    ("swingup-plot-null-device", ["swingup", "--json", "--plot", "{null}"], ["--plot"]),
    ("swingup-html-null-device", ["swingup", "--json", "--html", "{null}"], ["--html"]),
    ("swingup-save-null-device", ["swingup", "--json", "--save", "{null}"], ["--save"]),
    ("swingup-plot-fifo", ["swingup", "--json", "--plot", "fifo"], ["--plot"]),
    ("swingup-html-fifo", ["swingup", "--json", "--html", "fifo"], ["--html"]),
    ("observe-plot-fifo", ["observe", "t.npz", "--plot", "fifo"], ["--plot"]),
    ("swingup-plot-is-folder", ["swingup", "--json", "--plot", "d"], ["--plot d is a folder"]),
    ("swingup-save-is-folder", ["swingup", "--json", "--save", "d"], ["--save"]),
    ("swingup-out-is-file", ["swingup", "--out", "f.txt"], ["--out f.txt is a file"]),
    ("sweep-out-is-file", ["sweep", "--out", "f.txt", "--no-progress"], ["--out", "f.txt is not a folder"]),
    ("diagrams-out-is-file", ["diagrams", "--out", "f.txt"], ["--out"]),
    ("swingup-plot-under-a-file", ["swingup", "--json", "--plot", "f.txt/x.png"], ["--plot"]),
    ("swingup-html-unwritable-folder", ["swingup", "--json", "--html", "/proc/hostile/x.html"], ["--html"]),
    ("swingup-save-unwritable-folder", ["swingup", "--json", "--save", "/proc/hostile/x.npz"], ["--save"]),
]


@pytest.mark.parametrize("argv, words", [c[1:] for c in OUTPUT_CASES], ids=[c[0] for c in OUTPUT_CASES])
def test_outputs_never_destroy(work, argv, words):
    (work / "o.yaml").write_text("R: 0.002\n")
    os.mkfifo(work / "fifo")
    null = _null_device(work)
    null_kind = stat.S_IFMT(os.stat(null).st_mode)
    before = snapshot(work)
    r = cli([a.replace("{null}", str(null)) for a in argv], work)
    assert_refused(r, *words)
    assert_unchanged(before, snapshot(work))
    assert stat.S_IFMT(os.stat(null).st_mode) == null_kind == stat.S_IFCHR


def test_a_refused_output_leaves_the_previous_file(work):
    """An existing plot survives a run whose other output cannot be written."""
    (work / "a.png").write_bytes(b"previous")
    before = snapshot(work)
    r = cli(["swingup", "--duration", "1", "--plot", "a.png", "--html", "/proc/hostile/x.html"], work)
    assert_refused(r, "--html")
    assert_unchanged(before, snapshot(work))


# --- 4. the Python API ---------------------------------------------------------------------------

def _mods():
    return acrobot_modules(0.002)


def _acrobot():
    builder = DiagramBuilder()
    return builder, AddAcrobot(builder)


def _controller(**kwargs):
    builder, plant = _acrobot()
    kwargs.setdefault("modules", _mods())
    return AddMosaicController(builder, plant_state=plant.get_output_port(), plant_torque=plant.get_input_port(),
                               **kwargs)


def _noise(std):
    builder, plant = _acrobot()
    return AddTorqueNoise(builder, torque_input=plant.get_input_port(), std=std)


def _trial(**kwargs):
    return BatchTrial(**{"modules": tuple(_mods()), "x0": (0.5, 0, 0, 0), "seed": 0, **kwargs})


def _long_teacher(theta1):
    return Teacher(t=np.linspace(0, 1e6, 10), x=np.tile([theta1, 0, 0, 0], (10, 1)))


def _onto_fifo(tmp):
    os.mkfifo(tmp / "p.npz")
    return save_teacher(str(tmp / "p.npz"), Teacher(t=np.arange(3.0), x=np.zeros((3, 4))))


def teacher_file_error(*says):
    """An API case's expectation: refused with a TeacherFileError whose message holds every phrase."""
    return ("TeacherFileError", says)


#: (id, the call given the case's folder, the parameter its InvalidParameterError names, or a
#: teacher_file_error). Each runs in the case's folder, so that a YAML tag that ran ``touch pwned``
#: would leave a file there.
API_CASES = [
    ("SwingUpConfig-R-1e308", lambda tmp: SwingUpConfig(R=1e308), "R"),
    ("SwingUpConfig-R-1e-300", lambda tmp: SwingUpConfig(R=1e-300), "R"),
    ("SwingUpConfig-sigma-1e-300", lambda tmp: SwingUpConfig(sigma=1e-300), "sigma"),
    ("SwingUpConfig-sigma-1e300", lambda tmp: SwingUpConfig(sigma=1e300), "sigma"),
    ("SwingUpConfig-epsilon-1e300", lambda tmp: SwingUpConfig(epsilon=1e300), "epsilon"),
    ("SwingUpConfig-duration-1e9", lambda tmp: SwingUpConfig(duration=1e9), "duration"),
    ("SwingUpConfig-dt-1e-9", lambda tmp: SwingUpConfig(dt=1e-9, simulator=SimulatorConfig(
        integration_scheme="runge_kutta3", max_step_size=1e-9, use_error_control=False)), "dt"),
    ("SwingUpConfig-theta1-1e20", lambda tmp: SwingUpConfig(initial_state=[1e20, 0, 0, 0]), "initial_state"),
    ("SwingUpConfig-R-string", lambda tmp: SwingUpConfig(R="0.002; rm -rf"), "R"),
    ("ObserveConfig-R-1e308", lambda tmp: ObserveConfig(R=1e308), "R"),
    ("ObserveConfig-sigma-1e-300", lambda tmp: ObserveConfig(sigma=1e-300), "sigma"),
    ("ObserveConfig-sigma-1e300", lambda tmp: ObserveConfig(sigma=1e300), "sigma"),
    ("ObserveConfig-epsilon-1e300", lambda tmp: ObserveConfig(epsilon=1e300), "epsilon"),
    ("SweepConfig-duplicate-R", lambda tmp: SweepConfig(R_values=[0.001, 0.001]), "R_values"),
    ("SweepConfig-workers-10000", lambda tmp: SweepConfig(workers=10000), "workers"),
    ("SweepConfig-trials-1e9", lambda tmp: SweepConfig(trials=10**9), "trials"),
    ("SweepConfig-R-1e308", lambda tmp: SweepConfig(R_values=[1e308]), "R_values"),
    ("SweepConfig-duration-1e9", lambda tmp: SweepConfig(duration=1e9), "duration"),
    ("LearnConfig-episodes-1e9", lambda tmp: LearnConfig(episodes=10**9), "episodes"),
    ("LearnConfig-duration-1e9", lambda tmp: LearnConfig(duration=1e9), "duration"),
    ("LearnConfig-perturb-1e300", lambda tmp: LearnConfig(perturb=1e300), "perturb"),
    ("load_config-tiny-dt",
     lambda tmp: load_config(SwingUpConfig, data="dt: 1.0e-9\nsimulator: {max_step_size: 1.0e-9}"), "dt"),
    ("load_config-R-nan", lambda tmp: load_config(SwingUpConfig, data="R: .nan"), "R"),
    ("load_config-duration-1e9", lambda tmp: load_config(SwingUpConfig, data="duration: 1.0e+9"), "duration"),
    ("load_config-python-tag",
     lambda tmp: load_config(SwingUpConfig, data="!!python/object/apply:os.system ['touch pwned']"), "config"),
    ("load_config-malformed", lambda tmp: load_config(SwingUpConfig, data="R: ["), "config"),
    ("observe-long-teacher", lambda tmp: observe(_long_teacher(0.5)),
     teacher_file_error("spans 1e+06 s", "MOSAIC_DRAKE_MAX_TICKS")),
    ("imitate-long-teacher", lambda tmp: imitate(_long_teacher(3.14)),
     teacher_file_error("spans 1e+06 s", "MOSAIC_DRAKE_MAX_TICKS")),
    ("imitate-config-duration-1e9", lambda tmp: imitate(str(tmp / "t.npz"), config=learner_config(duration=1e9)),
     "duration"),
    ("run_sweep-trials-1e9", lambda tmp: run_sweep(SweepConfig(trials=10**9), progress=False), "trials"),
    ("run_sweep-workers-10000", lambda tmp: run_sweep(SweepConfig(workers=10000, trials=1), progress=False),
     "workers"),
    ("build_modules-R-1e308", lambda tmp: len(build_modules(AcrobotPlant(), ACROBOT_EQUILIBRIA, [np.eye(4)] * 4,
                                                            1e308)), "R"),
    ("build_modules-R-1e-300", lambda tmp: len(build_modules(AcrobotPlant(), ACROBOT_EQUILIBRIA, [np.eye(4)] * 4,
                                                             1e-300)), "R"),
    ("build_modules-points-nan", lambda tmp: len(build_modules(AcrobotPlant(), [[np.nan, 0, 0, 0]], [np.eye(4)],
                                                               0.002)), "operating_points"),
    # σ outside [1e-3, 1e3] is refused, not divided by (2σ² would underflow to 0 or overflow)
    ("responsibility-sigma-1e-10", lambda tmp: responsibility([0.0, 1.0], 1e-10), "sigma"),
    ("responsibility-sigma-1e-300", lambda tmp: responsibility([0.0, 1.0], 1e-300), "sigma"),
    ("responsibility-sigma-1e300", lambda tmp: responsibility([0.0, 1.0], 1e300), "sigma"),
    ("AddMosaicController-sigma-1e-300", lambda tmp: _controller(sigma=1e-300), "sigma"),
    ("AddMosaicController-sigma-1e300", lambda tmp: _controller(sigma=1e300), "sigma"),
    ("AddMosaicController-epsilon-1e300", lambda tmp: _controller(epsilon=1e300), "epsilon"),
    ("AddMosaicController-no-modules", lambda tmp: _controller(modules=[]), "modules"),
    ("AddMosaicController-dt-nan", lambda tmp: _controller(dt=float("nan")), "dt"),
    ("AddMosaicModule-dt-0", lambda tmp: AddMosaicModule(DiagramBuilder(), _mods()[0], dt=0.0), "dt"),
    ("AddMosaicModule-mode-bogus", lambda tmp: AddMosaicModule(DiagramBuilder(), _mods()[0], dt=0.01, mode="bogus"),
     "mode"),
    ("AddTorqueNoise-std-negative", lambda tmp: _noise(-1.0), "std"),
    ("AddTorqueNoise-std-1e300", lambda tmp: _noise(1e300), "std"),
    ("run_batch-duration-1e9", lambda tmp: run_batch([_trial()], plant="acrobot", duration=1e9), "duration"),
    ("run_batch-dt-1e-9", lambda tmp: run_batch([_trial()], dt=1e-9, plant="acrobot", duration=1.0), "dt"),
    ("run_batch-sigma-1e-300", lambda tmp: run_batch([_trial(sigma=1e-300)], plant="acrobot", duration=0.5), "sigma"),
    ("run_batch-x0-1e20", lambda tmp: run_batch([_trial(x0=(1e20, 0, 0, 0))], plant="acrobot", duration=0.5), "x0"),
    ("run_batch-no-trials", lambda tmp: run_batch([], plant="acrobot", duration=0.5), "trials"),
    ("save_teacher-empty-path", lambda tmp: save_teacher("", Teacher(t=np.arange(3.0), x=np.zeros((3, 4)))),
     "path"),
    # A regression that opened the FIFO to write would block: the watchdog turns that into a failure.
    ("save_teacher-onto-fifo", _onto_fifo, "path"),
    ("load_teacher-plant-bogus", lambda tmp: load_teacher(str(tmp / "t.npz"), plant="bogus"), "plant"),
]


@pytest.mark.parametrize("case, expected", [c[1:] for c in API_CASES], ids=[c[0] for c in API_CASES])
def test_api_refuses(work, case, expected):
    before = snapshot(work)
    result = api(lambda: case(work), work)
    if isinstance(expected, str):
        assert_api_refused(result, expected)
    else:
        kind, says = expected
        assert_api_refused(result, kind=kind, says=says)
    after = snapshot(work)
    after.pop("p.npz", None)  # the FIFO this case made itself
    assert_unchanged(before, after)
    if "p.npz" in os.listdir(work):
        assert stat.S_ISFIFO(os.lstat(work / "p.npz").st_mode), "save_teacher replaced the FIFO"


SENSIBLE_API = [  # (id, call, the probability vector it must give)
    ("responsibility-errors-1e308-is-a-probability", lambda: responsibility([1e308, 1e308, 0.0], 1e-3),
     [0.0, 0.0, 1.0]),
    ("responsibility-errors-1e308-tied-is-a-probability", lambda: responsibility([1e308, 1e308], 1e-3), [0.5, 0.5]),
    ("responsibility-errors-1e300-tied-is-a-probability", lambda: responsibility([1e300, 1e300], 1e-3), [0.5, 0.5]),
    ("responsibility-prior-1e308-is-a-probability",  # λ̂ normalized first: [0.5, 0.5] times exp(−E/2)
     lambda: responsibility([0.0, 1.0], 1.0, prior=[1e308, 1e308]), [1 / (1 + np.exp(-0.5)), 1 / (1 + np.exp(0.5))]),
    ("responsibility-prior-zero-excludes", lambda: responsibility([1e300, 0.0, 5.0], 1e-3, prior=[1.0, 0.0, 1.0]),
     [0.0, 0.0, 1.0]),
]


@pytest.mark.parametrize("case, expected", [c[1:] for c in SENSIBLE_API], ids=[c[0] for c in SENSIBLE_API])
def test_api_gives_a_probability_at_the_extremes(work, case, expected):
    """Extreme but valid errors and priors give the right finite probability vector, never NaN."""
    result = api(lambda: [float(v) for v in case()], work)
    assert result["ok"], result
    lam = np.array(result["value"])
    assert np.all(np.isfinite(lam)) and np.all(lam >= 0) and abs(lam.sum() - 1) < 1e-12, lam
    np.testing.assert_allclose(lam, expected, rtol=1e-12, atol=1e-300)


# --- 5. silent nonsense: results that must not be made up ---------------------------------------

@pytest.mark.parametrize("lam, sum_of_row_0", [("rows-sum-to-5", "5"), ("rows-sum-to-0.1", "0.1"), ("ones", "4")])
def test_a_lam_that_is_no_probability_is_refused(work, lam, sum_of_row_0):
    """No agreement is made up for a λ that is no probability: the teacher is refused."""
    n = 300
    arrays = _small_teacher(n)
    base = np.zeros((n, 4))
    base[:, 0] = 1.0
    arrays["lam"] = {"rows-sum-to-5": 5 * base, "rows-sum-to-0.1": 0.1 * base, "ones": np.ones((n, 4))}[lam]
    np.savez(work / "bad.npz", **arrays)
    before = snapshot(work)
    r = cli(["observe", "bad.npz", "--json"], work, timeout=WORK_TIMEOUT)
    assert_refused(r, "bad.npz", "'lam' rows must be probability vectors (sum 1)", f"row 0 sums to {sum_of_row_0}.")
    assert_unchanged(before, snapshot(work))


def test_a_teacher_of_huge_states_is_refused(work):
    """No NaN is made up from states of 1e300: the teacher is refused."""
    path = hostile_file("x-1e300", work)
    before = snapshot(work)
    r = cli(["observe", path, "--json"], work, timeout=WORK_TIMEOUT)
    assert_refused(r, path.name, "'x' holds states beyond ±1e+06")
    assert_unchanged(before, snapshot(work))


# --- children forked from one interpreter start (sections 6 and 7) ----------------------------

@pytest.fixture(scope="module")
def forked(tmp_path_factory, teacher_file):
    """``get(key, cases, env, work=True, broken_pipe=False)`` -> (the encoding that interpreter start
    gave sys.stdout, {name: Run}): each (name, argv) of ``cases`` run in its own child forked from one
    server started with ``env`` (tests/_inprocess.py, serve), in a folder of its own (a work folder,
    or empty), its stdout a file or (broken_pipe) a pipe whose read end is closed. Run once per key."""
    done = {}

    def get(key, cases, env, *, work=True, broken_pipe=False):
        if key not in done:
            root = tmp_path_factory.mktemp("forked")
            jobs = []
            for name, argv in cases:
                folder = root / name
                folder.mkdir()
                if work:
                    _fill_work(folder, teacher_file)
                jobs.append({"argv": argv, "cwd": str(folder),
                             "stdout": None if broken_pipe else str(root / f"{name}.out"),
                             "stderr": str(root / f"{name}.err"), "timeout": WORK_TIMEOUT})
            (root / "jobs.json").write_text(json.dumps(jobs))
            server = run([Path(__file__).with_name("_inprocess.py"), root / "jobs.json", root / "results.json"],
                         root, env=env, timeout=WORK_TIMEOUT * (len(jobs) + 1), prefix=[PY])
            assert server.returncode == 0, server
            results = json.loads((root / "results.json").read_text())
            done[key] = results["stdout_encoding"], {
                name: Run(status, "" if broken_pipe else (root / f"{name}.out").read_text(errors="replace"),
                          (root / f"{name}.err").read_text(errors="replace"))
                for (name, _), status in zip(cases, results["statuses"])}
        return done[key]

    return get


# --- 6. a closed stdout ---------------------------------------------------------------------------

CLOSED_STDOUT_CASES = [("modules-json", ["modules", "--json"]),
                       ("swingup-json", ["swingup", "--duration", "1", "--json"]),
                       ("modules-text", ["modules"])]


@pytest.mark.parametrize("name, argv", CLOSED_STDOUT_CASES, ids=[c[0] for c in CLOSED_STDOUT_CASES])
@pytest.mark.parametrize("how", ["fd-closed", "pipe-read-end-closed"])
def test_closed_stdout_is_not_success(tmp_path, forked, name, argv, how):
    if how == "fd-closed":  # the interpreter starts without a descriptor 1: a child of its own
        r = run(argv, tmp_path, stdout=None, timeout=WORK_TIMEOUT,
                prefix=["sh", "-c", 'exec "$@" >&-', "sh", PY, "-m", "mosaic_drake"])
    else:  # stdout a pipe whose read end is gone before anything is written: a forked child
        r = forked("broken-pipe", CLOSED_STDOUT_CASES, dict(os.environ), work=False, broken_pipe=True)[1][name]
        assert r.returncode is not None, f"hung: {r}"
    assert r.returncode != 0, f"success reported with nowhere to write: {r}"
    assert "Traceback" not in r.stderr, r
    assert len(lines(r.stderr)) <= 1, r


# --- 7. encodings ---------------------------------------------------------------------------------

def _c_env(ioencoding):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONIOENCODING", "PYTHONUTF8")}
    env.update(LANG="C", LC_ALL="C")
    if ioencoding:
        env["PYTHONIOENCODING"] = ioencoding
    return env


ENCODING_CASES = [
    ("swingup", ["swingup", "--duration", "1", "--out", "o"], 0),
    ("swingup-help", ["swingup", "--help"], 0),
    ("sweep-help", ["sweep", "--help"], 0),
    ("learn-help", ["learn", "--help"], 0),
    ("observe", ["observe", "t.npz"], 0),
    ("modules", ["modules"], 0),
    ("learn", ["learn", "--episodes", "1", "--duration", "1"], 0),
    ("refusal", ["swingup", "--R", "-1"], 2),
]
ENCODINGS = {"PYTHONIOENCODING=ascii": "ascii", "C-locale": None}


@pytest.mark.parametrize("encoding", list(ENCODINGS))
@pytest.mark.parametrize("name, status", [(c[0], c[2]) for c in ENCODING_CASES], ids=[c[0] for c in ENCODING_CASES])
def test_non_utf8_terminal(forked, name, status, encoding):
    # PYTHONIOENCODING and the locale act when an interpreter starts: one is started with them, and each
    # command runs in a child forked from it, in a work folder of its own.
    stdout_encoding, runs = forked(encoding, [c[:2] for c in ENCODING_CASES], _c_env(ENCODINGS[encoding]))
    if ENCODINGS[encoding]:  # the environment took effect
        assert stdout_encoding == ENCODINGS[encoding]
    r = runs[name]
    assert r.returncode is not None, f"hung: {r}"
    assert "UnicodeEncodeError" not in r.stderr and "Traceback" not in r.stderr, r
    assert r.returncode == status, r
    if status == 2:
        assert len(lines(r.stderr)) == 1, r


# --- 8. the network -------------------------------------------------------------------------------

def _listening(pid: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp) of LISTEN sockets held by ``pid``."""
    inodes = set()
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    except OSError:
        return []
    if not inodes:  # no socket at all: none listening (and no need to read the tables)
        return []
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            parts = row.split()
            if len(parts) > 9 and parts[3] == "0A" and parts[9] in inodes:
                found.append(parts[1])
    return found


def _watch_ports(argv, cwd):
    proc = subprocess.Popen([PY, "-m", "mosaic_drake", *argv], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True, preexec_fn=_limits)
    seen = set()
    deadline = time.monotonic() + WORK_TIMEOUT  # catches a hang; bounds nothing else
    while proc.poll() is None:
        seen.update(_listening(proc.pid))
        if time.monotonic() > deadline:
            os.killpg(proc.pid, signal.SIGKILL)
            pytest.fail("hung")
        time.sleep(0.02)
    out, err = proc.communicate()
    return proc.returncode, seen, err.decode(errors="replace")


@pytest.mark.parametrize("argv", [
    ["swingup", "--duration", "3", "--html", "x.html", "--json"],
    ["swingup", "--duration", "3"],
    ["imitate", "--teacher", "t.npz", "--duration", "3", "--html", "x.html"],
], ids=["swingup-html", "swingup-default-outputs", "imitate-html"])
def test_no_port_without_a_live_viewer(work, argv):
    # A recording is written without a server: no listening socket at all, and nothing said about one.
    status, seen, err = _watch_ports(argv, work)
    assert status == 0, err
    assert not seen, f"a recording opened a port: {sorted(seen)}"
    assert "listening" not in err.lower()


def test_live_viewer_binds_localhost_only(work):
    status, seen, err = _watch_ports(["swingup", "--duration", "2", "--meshcat", "--json"], work)
    assert status == 0, err
    assert seen, "no listening socket seen for --meshcat"
    loopback = ("0100007F", "00000000000000000000000001000000", "0000000000000000FFFF00000100007F")
    assert all(addr.split(":")[0] in loopback for addr in seen), f"listens beyond localhost: {sorted(seen)}"


# --- 9. --help shows every default ---------------------------------------------------------------

#: options that have no default to show (a file to read or write)
NO_DEFAULT = {"-h", "--help", "--config", "--plot", "--html", "--save", "--teacher"}


def _options(help_text: str) -> dict:
    """{option: its help text} from an argparse --help page."""
    entries, current = {}, None
    section = False
    for line in help_text.splitlines():
        if line.rstrip().endswith(":") and not line.startswith(" "):
            section = line.startswith("options") or line.startswith("optional arguments")
            current = None
            continue
        if not section:
            continue
        stripped = line.strip()
        if line.startswith("  -") and not line.startswith("        "):
            head, _, rest = stripped.partition("  ")
            flag = head.split(",")[-1].split()[0]
            takes_value = len(head.split(",")[-1].split()) > 1
            current = flag
            entries[flag] = [takes_value, rest.strip()]
        elif current:
            entries[current][1] += " " + stripped
    return entries


@pytest.mark.parametrize("command", ["swingup", "observe", "imitate", "sweep", "learn", "modules", "diagrams",
                                     "study"])
def test_help_shows_every_default(tmp_path, command, monkeypatch):
    # In this process: argparse takes the width from COLUMNS each time it formats a page.
    monkeypatch.setenv("COLUMNS", "200")
    r = cli([command, "--help"], tmp_path)
    assert r.returncode == 0, r
    options = _options(r.stdout)
    assert options, r.stdout
    missing = [flag for flag, (takes_value, text) in options.items()
               if takes_value and flag not in NO_DEFAULT and "default" not in text.lower()]
    assert not missing, f"{command} --help shows no default for {missing}"


# --- 10. second pass: configs, teachers, outputs, messages, studies -----------------------------
# Each class of the second pass of hardening, one or more representative cases, in this process.

from mosaic_drake.core.errors import InvalidParameterError, check_positive  # noqa: E402
from mosaic_drake.experiments.config import MAX_CONFIG_BYTES  # noqa: E402
from mosaic_drake.storage.teacher import MAX_CSV_LINE, teacher_path  # noqa: E402
from mosaic_drake.plants import plant_spec  # noqa: E402
from mosaic_drake.systems.wiring import check_modules_fit  # noqa: E402

SECOND_PASS_CONFIGS = [
    # (case id, command, file name, YAML, words the one line must hold: the field and the file)
    ("duplicate-key", "swingup", "dup.yaml", "R: 0.001\nduration: 1\nR: 0.002\n", ["R", "twice", "dup.yaml"]),
    ("duplicate-nested-key", "swingup", "dupn.yaml", "success:\n  angle: 0.3\n  angle: 0.2\n",
     ["success.angle", "dupn.yaml"]),
    ("unknown-nested-key", "swingup", "stai.yaml", "success: {stai: 3}\n", ["stai", "success", "stai.yaml"]),
    ("wrong-type-initial-state", "swingup", "ty.yaml", "initial_state: hello\n", ["initial_state", "ty.yaml"]),
    ("wrong-type-R-values", "sweep", "rv.yaml", "R_values: 3\n", ["R_values", "rv.yaml"]),
    ("wrong-type-step", "swingup", "st.yaml", "simulator: {max_step_size: fast}\n",
     ["simulator.max_step_size", "st.yaml"]),
    ("wrong-type-simulator", "swingup", "sim.yaml", "simulator: 3\n", ["simulator", "sim.yaml"]),
    ("not-a-mapping", "swingup", "list.yaml", "- 1\n- 2\n", ["list.yaml", "mapping"]),
    ("steps-over-the-tick-limit", "swingup", "tiny.yaml", "simulator: {max_step_size: 1.0e-8}\n",
     ["simulator.max_step_size", "steps"]),
    ("stay-over-the-tick-limit", "swingup", "stay.yaml", "success: {stay: 1.0e+9}\n", ["success.stay"]),
    ("teacher-candidates-unbounded", "sweep", "tc.yaml", "teacher_candidates: 100000000\n",
     ["teacher_candidates"]),
    ("billion-laughs", "swingup", "lol.yaml",
     "".join(f"{chr(97 + k)}: &{chr(97 + k)} [" + ",".join([f"*{chr(96 + k)}" if k else "1"] * 9) + "]\n"
             for k in range(7)), ["lol.yaml", "aliases"]),
    ("long-line", "swingup", "line.yaml", "R: 0.002\n# " + "x" * 20_000 + "\n", ["line.yaml", "line 2"]),
    ("binary", "swingup", "bin.yaml", None, ["bin.yaml", "UTF-8"]),
]


@pytest.mark.parametrize("command, name, text, words", [c[1:] for c in SECOND_PASS_CONFIGS],
                         ids=[c[0] for c in SECOND_PASS_CONFIGS])
def test_configs_refuse_by_field_and_file(work, command, name, text, words):
    """A config's duplicate key, unknown key, wrong type, and a setting that would not finish: one line
    naming the field and the file, nothing run."""
    if text is None:
        (work / name).write_bytes(b"\xff\xfe\x00R: 1\n")
    else:
        (work / name).write_text(text)
    before = snapshot(work)
    r = cli([command, "--config", name, *(["--no-progress"] if command == "sweep" else [])], work)
    assert_refused(r, *words)
    assert_unchanged(before, snapshot(work))


def test_a_huge_config_is_refused_having_read_no_more_than_the_limit(work):
    """A 16 MiB YAML: refused after reading at most the limit (1 MiB) of it, and allocating less than
    the file's size (the bytes-read and allocation meters are shown to measure first)."""
    path = work / "huge.yaml"
    size = 16 * 2**20
    with open(path, "wb") as f:
        f.write(b"R: 0.002\nrest: [" + b"1," * (size // 2) + b"1]\n")
    start = bytes_read()
    path.read_bytes()
    assert bytes_read() - start >= size  # the meter sees this process read
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        start = bytes_read()
        r = cli(["swingup", "--config", "huge.yaml"], work)
        read = bytes_read() - start
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    assert_refused(r, "huge.yaml", str(MAX_CONFIG_BYTES))
    assert read <= MAX_CONFIG_BYTES + 2**20, f"read {read} bytes of a {size}-byte config"
    assert peak < size / 2, f"refusing it allocated {peak} bytes"


def test_an_environment_limit_of_inf_is_refused_in_one_line(work, monkeypatch):
    monkeypatch.setenv("MOSAIC_DRAKE_MAX_TICKS", "inf")
    assert_refused(cli(["swingup", "--duration", "1"], work), "MOSAIC_DRAKE_MAX_TICKS")


def _teacher_arrays(work):
    with np.load(work / "t.npz") as a:
        return {k: a[k] for k in a.files}


def _archive(path, members):
    """An .npz of ``members`` [(name, array)], names as given (twice, if given twice)."""
    import warnings as _warnings
    with zipfile.ZipFile(path, "w") as z, _warnings.catch_warnings():
        _warnings.simplefilter("ignore")  # zipfile warns of a duplicate name: that is the case
        for name, array in members:
            z.writestr(f"{name}.npy", _npz_member(array))


def _second_pass_teacher(kind, work) -> Path:
    arrays = _teacher_arrays(work)
    p = work / ("h.csv" if kind.startswith("csv") else "h.npz")
    if kind == "two-x":
        _archive(p, [("t", arrays["t"]), ("x", arrays["x"]), ("x", np.zeros_like(arrays["x"]))])
    elif kind == "misspelt-lam":
        _archive(p, [(("Lam" if k == "lam" else k), v) for k, v in arrays.items()])
    elif kind == "unknown-member":
        _archive(p, [*arrays.items(), ("extra", np.zeros(3))])
    elif kind == "gap-100-s":
        t = arrays["t"].copy()
        t[150:] += 100.0
        _archive(p, [("t", t), ("x", arrays["x"])])
    elif kind == "config-nested-1e5":
        _archive(p, [("t", arrays["t"]), ("x", arrays["x"]), ("config", np.array("[" * 10**5 + "]" * 10**5))])
    elif kind == "fifo":
        os.mkfifo(p)
    elif kind == "csv-digit-separator":
        p.write_text("t,theta1,theta2,theta1dot,theta2dot\n0,0,0,0,0\n0.0_1,0,0,0,0\n0.02,0,0,0,0\n")
    elif kind == "csv-one-long-line":
        with open(p, "wb") as f:
            f.write(b"t,theta1,theta2,theta1dot,theta2dot\n" + b"0," * (4 * 2**20) + b"0\n")
    return p


SECOND_PASS_TEACHERS = {
    "two-x": ["x.npy", "more than once"],
    "misspelt-lam": ["Lam", "lam"],
    "unknown-member": ["extra"],
    "gap-100-s": ["gap", "100"],
    "config-nested-1e5": ["config", "nested"],
    "fifo": ["FIFO"],
    "csv-digit-separator": ["0.0_1", "line 3"],
    "csv-one-long-line": ["line 2", "longer"],
}


@pytest.mark.parametrize("kind", list(SECOND_PASS_TEACHERS))
def test_teachers_that_would_be_read_wrong_are_refused_by_name(work, kind):
    """A second x, a misspelt or unknown member, a 100 s gap, a config nested 10⁵ deep, a FIFO, a
    digit separator, a 8 MiB line: one line naming the file and the problem, never a silent choice."""
    path = _second_pass_teacher(kind, work)
    before = snapshot(work)
    start = bytes_read()
    r = cli(["observe", path.name, "--json"], work)
    read = bytes_read() - start
    assert_refused(r, path.name, *SECOND_PASS_TEACHERS[kind])
    assert_unchanged(before, snapshot(work))
    if kind == "csv-one-long-line":
        assert read <= MAX_CSV_LINE + 2**20, f"read {read} bytes of a {path.stat().st_size}-byte line"


def test_a_long_csv_line_is_refused_in_bounded_memory(work):
    path = _second_pass_teacher("csv-one-long-line", work)
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        result = api(lambda: load_teacher(path), work)
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    assert_api_refused(result, kind="TeacherFileError", says="line 2 is longer than 65536 bytes")
    assert peak < path.stat().st_size / 8, f"refusing a {path.stat().st_size}-byte line allocated {peak} bytes"


def test_an_output_is_checked_as_the_file_it_becomes(work):
    """--save A.NPZ --plot A.NPZ.npz: two files (A.NPZ the teacher, A.NPZ.npz the PNG), not a teacher
    overwritten by a picture; the API writes what teacher_path says."""
    r = cli(["swingup", "--duration", "1", "--save", "A.NPZ", "--plot", "A.NPZ.npz", "--json"], work)
    assert r.returncode == 0, r
    assert load_teacher(work / "A.NPZ").t.size == 100
    assert (work / "A.NPZ.npz").read_bytes()[:4] == b"\x89PNG"
    teacher = Teacher(t=np.arange(3.0), x=np.zeros((3, 4)))
    for given, written in (("b.NPZ", "b.NPZ"), ("c", "c.npz"), ("d.npy", "d.npy.npz"), ("e.npz", "e.npz")):
        assert teacher_path(work / given) == work / written
        assert save_teacher(work / given, teacher) == work / written and (work / written).is_file()


def test_a_255_byte_file_name_is_written(work):
    name = "p" * 251 + ".png"
    assert len(name.encode()) == 255
    r = cli(["swingup", "--duration", "1", "--plot", name, "--json"], work)
    assert r.returncode == 0, r
    assert (work / name).read_bytes()[:4] == b"\x89PNG"
    assert not [p for p in os.listdir(work) if p.endswith(".tmp")]


def test_messages_show_numbers_not_numpy_reprs(work):
    with pytest.raises(InvalidParameterError) as caught:
        check_positive("duration", np.float64(-2.99))
    assert caught.value.parameter == "duration"
    assert "-2.99" in str(caught.value) and "np." not in str(caught.value)
    (work / "dec.csv").write_text("t,theta1,theta2,theta1dot,theta2dot\n0,0,0,0,0\n2.99,0,0,0,0\n1.5,0,0,0,0\n")
    r = cli(["observe", "dec.csv"], work)
    assert_refused(r, "dec.csv", "2.99", "1.5")
    assert "np." not in r.stderr


def test_modules_of_another_plant_do_not_fit():
    """The cart-pole's modules have the acrobot's sizes (4 states, 1 input) but wrap another angle:
    refused naming modules and the plant; the pendulum's by their size; the acrobot's own fit."""
    acrobot = plant_spec("acrobot")
    cartpole, pendulum = plant_spec("cartpole"), plant_spec("pendulum")
    for other, word in ((cartpole.modules(cartpole.default_R), "angles"),
                        (pendulum.modules(pendulum.default_R), "states")):
        with pytest.raises(InvalidParameterError) as caught:
            check_modules_fit(tuple(other), acrobot)
        assert caught.value.parameter == "modules"
        assert "acrobot" in str(caught.value) and word in str(caught.value)
    own = tuple(acrobot.modules(0.002))
    assert check_modules_fit(own, acrobot) == own


def test_a_truncated_stored_reading_is_run_again_through_the_cli(work, monkeypatch):
    """The study's store (see tests/experiments/test_study.py for every kind of damage): a truncated reading file is
    run again, said so, and study.json is the clean run's."""
    from mosaic_drake.experiments import study as study_module

    from .experiments.test_study import _stand_in_reading

    monkeypatch.setattr(study_module, "run_reading", _stand_in_reading)
    argv = ["study", "--trials", "2", "--workers", "1", "--no-progress", "--out", "s"]
    assert cli(argv, work).returncode == 0
    truth = (work / "s" / "study.json").read_bytes()
    victim = sorted((work / "s" / "readings").glob("*.json"))[3]
    victim.write_bytes(victim.read_bytes()[:50])
    r = cli(argv, work)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r
    assert victim.name in r.stderr
    assert (work / "s" / "study.json").read_bytes() == truth


def test_a_read_only_home_prints_no_matplotlib_warning(tmp_path):
    """Matplotlib warns (three lines) when it cannot make its config folder; the command prints only its
    own lines. A process of its own: Matplotlib picks its folder when it is first imported."""
    env = {k: v for k, v in os.environ.items() if k not in ("MPLCONFIGDIR", "XDG_CONFIG_HOME", "XDG_CACHE_HOME")}
    env["HOME"] = "/proc"  # a folder nobody can create anything in, root included
    r = run(["swingup", "--duration", "1", "--plot", "p.png", "--json"], tmp_path, env=env, timeout=WORK_TIMEOUT)
    assert r.returncode == 0, r
    assert "matplotlib" not in r.stderr.lower(), r
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"


# --- after the lead applies /tmp/helper21-*.patch: the cases those patches fix ----------------------

def test_an_observer_or_diagram_of_another_plants_modules_is_refused(work):
    """observe and MakeSwingUpDiagram check the modules fit the config's plant (the cart-pole's have the
    acrobot's sizes: they were accepted and returned symbols)."""
    from mosaic_drake.experiments.swingup import MakeSwingUpDiagram

    cartpole = plant_spec("cartpole")
    others = cartpole.modules(cartpole.default_R)
    for case in (lambda: observe(str(work / "t.npz"), modules=others),
                 lambda: MakeSwingUpDiagram(SwingUpConfig(duration=1), others)):
        assert_api_refused(api(case, work), "modules")


def test_run_batch_without_a_success_region_is_refused_by_name(work):
    assert_api_refused(api(lambda: run_batch([_trial()], plant="acrobot", duration=0.5, success=None), work), "success")


def test_a_stay_longer_than_the_run_is_never_shown():
    """A 1 s run inside the region at every tick does not 'stay' for 3 s (the batched engine agrees)."""
    from mosaic_drake.experiments.swingup import SwingUpRunner

    goal = plant_spec("acrobot").goal
    config = SwingUpConfig(duration=1, noise=False, initial_state=list(goal))
    result = SwingUpRunner(config).run()
    assert result.success and not result.stays


def test_diagrams_without_graphviz_write_nothing(work, monkeypatch):
    monkeypatch.setenv("PATH", str(work / "d"))  # no dot there
    before = snapshot(work)
    r = cli(["diagrams", "--out", "pictures"], work)
    assert_refused(r, "Graphviz")
    assert_unchanged(before, snapshot(work))
