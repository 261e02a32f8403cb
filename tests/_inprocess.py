"""Runs the CLI's ``main`` and Python-API calls inside the test process, with the guards a child had.

A child process gave each hostile case a clean slate, an address-space limit and a timeout; this
gives an in-process case the same, so that a case costs what it does and not a pydrake import:

* a watchdog (SIGALRM) that turns a hang in Python code or in an interruptible system call into a
  failing case (:class:`Hung`), not a stuck suite;
* an address-space limit (the soft RLIMIT_AS, lowered for the call and put back) that turns a memory
  blow-up into a MemoryError, not a dead machine;
* the standard streams captured at the file-descriptor level, so whatever a child would have printed
  (Python, Python's warnings under the interpreter's default filters, C++ logging) is what the case
  sees, in the encoding a child's pipes had;
* a check that nothing leaked out of the call: the working directory, the environment, the SIGTERM
  and SIGINT handlers, sys.stdout and sys.stderr are what they were before.

It also measures work, for the cases whose point is "refused before reading it all":
:func:`bytes_read` (the kernel's count of bytes this process read) and :class:`InflateMeter` (bytes
inflated by zlib, with a budget past which inflation is stopped).

And, for cases that need a process of their own but not an interpreter start of their own,
:func:`serve` (run as a script): one interpreter, started with the environment under test, forks a
child per command.
"""

from __future__ import annotations

import contextlib
import io
import os
import resource
import signal
import sys
import tempfile
import traceback
import warnings
import zlib

#: Bytes of address space a call may add to the test process (what a child's RLIMIT_AS allowed).
MEMORY_BUDGET = 4 * 2**30


class Hung(BaseException):
    """The watchdog fired: the call ran past its timeout (a BaseException so no ``except`` eats it)."""


class OverBudget(BaseException):
    """A call inflated more than its budget (a BaseException so no ``except`` eats it)."""


def _address_space() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")


@contextlib.contextmanager
def guarded(timeout: float, memory: int = MEMORY_BUDGET):
    """A watchdog of ``timeout`` seconds (it only catches hangs), an address-space limit of ``memory``
    bytes beyond what the process holds now, and a check that nothing leaked out of the block."""
    cwd, env = os.getcwd(), dict(os.environ)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    streams = sys.stdout, sys.stderr

    def on_alarm(signum, frame):
        raise Hung(f"ran over {timeout} s and was stopped")

    previous_alarm = signal.signal(signal.SIGALRM, on_alarm)
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    want = _address_space() + memory
    for limit in (soft, hard):
        if limit != resource.RLIM_INFINITY:
            want = min(want, limit)
    resource.setrlimit(resource.RLIMIT_AS, (want, hard))
    signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous_alarm)
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
        leaks = []
        if os.getcwd() != cwd:
            leaks.append(f"the working directory ({os.getcwd()})")
            os.chdir(cwd)
        if dict(os.environ) != env:
            changed = sorted(k for k in set(env) | set(os.environ) if env.get(k) != os.environ.get(k))
            leaks.append(f"the environment ({changed})")
            os.environ.clear()
            os.environ.update(env)
        for s, handler in handlers.items():
            if signal.getsignal(s) != handler:
                leaks.append(f"the {signal.Signals(s).name} handler")
                signal.signal(s, handler)
        if (sys.stdout, sys.stderr) != streams:
            leaks.append("sys.stdout/sys.stderr")
            sys.stdout, sys.stderr = streams
        if leaks and sys.exc_info()[0] is None:
            raise AssertionError("the call changed the test process: " + ", ".join(leaks))


def _print_warning(message, category, filename, lineno, file=None, line=None):
    sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


@contextlib.contextmanager
def _interpreter_warnings():
    """Warnings as a fresh interpreter shows them (its default filters), printed on sys.stderr."""
    with warnings.catch_warnings():
        warnings.resetwarnings()
        warnings.filterwarnings("default", category=DeprecationWarning, module="__main__", append=True)
        for category in (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning):
            warnings.simplefilter("ignore", category, append=True)
        warnings.showwarning = _print_warning
        yield


class Captured:
    stdout = ""
    stderr = ""


@contextlib.contextmanager
def captured_fds():
    """fds 1 and 2 onto temporary files, sys.stdout/sys.stderr new text streams on them (UTF-8, as a
    child's pipes here; stderr with backslashreplace, as Python makes it); the text comes back in the
    yielded :class:`Captured` when the block ends."""
    result = Captured()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    files = {fd: tempfile.TemporaryFile() for fd in (1, 2)}
    old = sys.stdout, sys.stderr
    try:
        for fd, f in files.items():
            os.dup2(f.fileno(), fd)
        sys.stdout = io.TextIOWrapper(io.FileIO(1, "w", closefd=False), encoding="utf-8", errors="strict")
        sys.stderr = io.TextIOWrapper(io.FileIO(2, "w", closefd=False), encoding="utf-8",
                                      errors="backslashreplace", line_buffering=True)
        yield result
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        sys.stdout, sys.stderr = old
        for fd in (1, 2):
            os.dup2(saved[fd], fd)
            os.close(saved[fd])
        texts = []
        for fd in (1, 2):
            files[fd].seek(0)
            texts.append(files[fd].read().decode("utf-8", errors="replace"))
            files[fd].close()
        result.stdout, result.stderr = texts


class Outcome:
    """What a child running the command would have reported: its exit status and its output."""

    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr

    def __repr__(self):
        return f"<exit {self.returncode}; stderr {self.stderr[-600:]!r}; stdout {self.stdout[-300:]!r}>"


def run_main(argv, cwd, *, timeout: float) -> Outcome:
    """``mosaic_drake.cli.main(argv)`` in ``cwd``, as ``python -m mosaic_drake`` would run it: the exit
    status is what it returns (or its SystemExit's code); an exception escaping it is printed as the
    interpreter would (a traceback on stderr) with status 1. Hung and OverBudget fail the case."""
    from mosaic_drake.cli import main

    here = os.getcwd()
    os.chdir(cwd)  # before the guard, which then sees whether main left the directory it was given
    try:
        with guarded(timeout), captured_fds() as out:
            try:
                with _interpreter_warnings():
                    status = main([str(a) for a in argv])
            except SystemExit as exc:
                code = exc.code
                status = code if isinstance(code, int) else (0 if code is None else 1)
            except (Hung, OverBudget):
                raise
            except BaseException:
                traceback.print_exc(file=sys.stderr)
                status = 1
    finally:
        os.chdir(here)
    return Outcome(0 if status is None else status, out.stdout, out.stderr)


def call_api(function, cwd, *, timeout: float) -> dict:
    """``function()`` in ``cwd``; the outcome as the old subprocess snippet reported it:
    ``{"ok": True, "value": ...}`` or ``{"ok": False, "type", "kinds", "parameter", "message"}``.
    Its warnings are dropped (the snippet's went to a stderr nobody read)."""
    here = os.getcwd()
    os.chdir(cwd)
    try:
        with guarded(timeout):
            try:
                with warnings.catch_warnings(record=True):
                    warnings.simplefilter("always")
                    value = function()
                result = {"ok": True, "value": value}
            except (Hung, OverBudget):
                raise
            except BaseException as exc:
                result = {"ok": False, "type": type(exc).__name__,
                          "kinds": [k.__name__ for k in type(exc).__mro__],
                          "parameter": getattr(exc, "parameter", None), "message": str(exc)}
    finally:
        os.chdir(here)
    return result


def bytes_read() -> int:
    """The bytes this process has read through read(2) and its kin (Linux's /proc/self/io rchar)."""
    with open("/proc/self/io") as f:
        for line in f:
            if line.startswith("rchar:"):
                return int(line.split()[1])
    raise RuntimeError("no rchar in /proc/self/io")


class _CountingDecompressor:
    def __init__(self, meter, inner):
        self._meter, self._inner = meter, inner

    def decompress(self, *args, **kwargs):
        return self._meter.add(self._inner.decompress(*args, **kwargs))

    def flush(self, *args, **kwargs):
        return self._meter.add(self._inner.flush(*args, **kwargs))

    def __getattr__(self, name):
        return getattr(self._inner, name)


class InflateMeter:
    """Counts the bytes zlib inflates in this process while installed (``zlib.decompressobj``, which
    zipfile's deflate reader uses, and ``zlib.decompress``); past ``budget`` it raises OverBudget, so
    a bomb that is not refused is stopped before it takes the test process down."""

    def __init__(self, monkeypatch, budget: int):
        self.inflated, self.budget = 0, budget
        real_obj, real_one = zlib.decompressobj, zlib.decompress
        monkeypatch.setattr(zlib, "decompressobj", lambda *a, **k: _CountingDecompressor(self, real_obj(*a, **k)))
        monkeypatch.setattr(zlib, "decompress", lambda *a, **k: self.add(real_one(*a, **k)))

    def add(self, data):
        self.inflated += len(data)
        if self.inflated > self.budget:
            raise OverBudget(f"inflated {self.inflated} bytes, over the budget of {self.budget}")
        return data


# --- children forked from one interpreter start ---------------------------------------------------
#
# For the cases that need a process of their own but not an interpreter start of their own: a server
# started once (with the environment the cases are about: PYTHONIOENCODING, the C locale) imports
# mosaic_drake.cli, as ``python -m mosaic_drake`` does before it calls main, and forks one child per
# command. Each child is its own process (its own exit status, state and file descriptors, fd 1 a
# file or a pipe whose reader is gone) whose sys.stdout and sys.stderr are the ones that interpreter
# start made; only the pydrake import is shared. Run as ``python tests/_inprocess.py JOBS RESULTS``.

def _child(job, main) -> None:
    """In a forked child: ``sys.exit(main(argv))`` in the job's folder, its fds 1 and 2 onto the job's
    files. Never returns."""
    status = 1
    try:
        os.setsid()  # so the server can kill what it starts, too
        os.chdir(job["cwd"])
        for fd, name in ((1, job["stdout"]), (2, job["stderr"])):
            if name is None:  # a pipe whose read end is closed before anything is written
                reader, target = os.pipe()
                os.close(reader)
            else:
                target = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(target, fd)
            os.close(target)
        try:
            status = main(job["argv"])
        except SystemExit as exc:
            status = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        except BaseException:
            traceback.print_exc()
            status = 1
        try:  # what the interpreter does at exit
            sys.stdout.flush()
        except BaseException:
            traceback.print_exc()
            status = 120
        sys.stderr.flush()
    finally:
        os._exit(status if isinstance(status, int) else 1)


def _wait(pid: int, timeout: float):
    """The child's exit status as subprocess reports it (-N for signal N), or None if it hung."""
    import time

    deadline = time.monotonic() + timeout  # only catches a hang
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        if time.monotonic() > deadline:
            with contextlib.suppress(OSError):
                os.killpg(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return None
        time.sleep(0.01)


def serve(jobs_path: str, results_path: str) -> None:
    """Runs each job of the JSON list at ``jobs_path`` ({argv, cwd, stdout, stderr, timeout}; stdout
    None: a pipe whose read end is closed) in a child
    forked from this interpreter; writes their exit statuses (None: hung) and the encoding this
    interpreter's start gave sys.stdout to ``results_path``."""
    import json
    import stat

    # The children's sys.stdout is made here, once: on a pipe, as a child of the test had it (a text
    # stream made on a seekable file would try to seek on the pipe a child's fd 1 may become).
    if not stat.S_ISFIFO(os.fstat(1).st_mode):
        raise SystemExit("serve: start it with its stdout a pipe")
    from mosaic_drake.cli import main

    with open(jobs_path) as f:
        jobs = json.load(f)
    statuses = []
    for job in jobs:
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            _child(job, main)
        statuses.append(_wait(pid, job["timeout"]))
    with open(results_path, "w") as f:
        json.dump({"statuses": statuses, "stdout_encoding": sys.stdout.encoding}, f)


if __name__ == "__main__":
    del sys.path[0]  # this folder; ``python -m mosaic_drake`` would have the case's folder there
    serve(sys.argv[1], sys.argv[2])
