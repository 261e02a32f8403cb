"""Where a run's tasks execute: here, in local worker processes, or on a Dask cluster; and what happens
when a task's work is lost.

:func:`worker_pool` is a ``ProcessPoolExecutor`` (forked where the platform can: workers start in
milliseconds) whose workers ignore Ctrl-C (the parent handles it), ask the kernel to kill them when
the parent dies (Linux ``PR_SET_PDEATHSIG``), and are killed, queued work cancelled, when the block
ends with an exception such as ``KeyboardInterrupt``.

:func:`run_tasks` runs a list of tasks and reports each as it finishes. A task's result counts only if
the task ran:

* a task whose work is lost (its worker process killed, its Dask worker gone, the task raising
  something other than a package error) is run again, up to :func:`retries` more times: on a Dask
  cluster by Dask's own ``retries`` (and its rescheduling of a dead worker's tasks), locally by a new
  worker pool for the lost tasks;
* what is still lost after that (or lost for good: the scheduler gone, a cluster with no worker left
  for :func:`cluster_timeout` seconds) is handed to ``on_lost``, never to ``on_done``: the caller
  records it as not run;
* a package error raised by a task (:class:`~mosaic_drake.core.errors.MosaicError`, e.g. an
  ``InvalidParameterError``) is a refusal, not lost work: it is not retried, the other tasks are
  cancelled and it is raised in the caller as the same error.

A task may say how far it has got with :func:`report_progress` (a fraction of its work): here or in a
local worker process, ``run_tasks``'s ``on_progress`` hears it in the caller's thread (from a worker
over a pipe the pool's workers inherit), so a progress bar moves within a long task. On a Dask cluster
the reports are dropped and progress moves by whole tasks.

:func:`cluster` connects to a Dask scheduler or refuses it in one sentence, within a stated time: the
address must read ``tcp://HOST:PORT`` (or ``tls://``, ``ws://``, ``wss://``; a bare ``HOST:PORT`` is
``tcp://``), must answer as a Dask scheduler within :func:`cluster_timeout` seconds (default 30,
``MOSAIC_DRAKE_CLUSTER_TIMEOUT``), and must have a worker within as long again.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import math
import multiprocessing
import os
import pickle
import queue
import re
import signal
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Callable, Optional, Sequence

from ..core.errors import InvalidParameterError, MosaicError

#: How many more times lost work is tried by default (``MOSAIC_DRAKE_RETRIES`` overrides it).
DEFAULT_RETRIES = 2

#: Seconds a Dask scheduler has to answer, and then to have a worker (``MOSAIC_DRAKE_CLUSTER_TIMEOUT``).
DEFAULT_CLUSTER_TIMEOUT = 30.0

#: The address schemes a scheduler is reached by.
SCHEMES = ("tcp", "tls", "ws", "wss")


def max_workers() -> int:
    """The most worker processes a run may start: 4 per CPU, or ``MOSAIC_DRAKE_MAX_WORKERS``."""
    text = os.environ.get("MOSAIC_DRAKE_MAX_WORKERS")
    if text is not None:
        try:
            return max(1, int(text))
        except ValueError:
            raise InvalidParameterError(
                "MOSAIC_DRAKE_MAX_WORKERS", f"MOSAIC_DRAKE_MAX_WORKERS must be an integer, got {text!r}.") from None
    return 4 * (os.cpu_count() or 1)


def _from_environment(variable: str, default, parse, ok, expected: str):
    """``variable`` parsed by ``parse`` when set (``default`` when not), refused naming it unless ``ok``."""
    text = os.environ.get(variable)
    if text is None:
        return default
    try:
        value = parse(text)
    except ValueError:
        value = None
    if value is None or not ok(value):
        raise InvalidParameterError(variable, f"{variable} must be {expected}, got {text!r}.")
    return value


def retries() -> int:
    """How many more times lost work is tried: 2, or ``MOSAIC_DRAKE_RETRIES`` (an integer >= 0)."""
    return _from_environment("MOSAIC_DRAKE_RETRIES", DEFAULT_RETRIES, int, lambda v: 0 <= v <= 100,
                             "an integer in [0, 100]")


def cluster_timeout() -> float:
    """Seconds a scheduler has to answer (and then to have a worker): 30, or
    ``MOSAIC_DRAKE_CLUSTER_TIMEOUT`` (a number of seconds > 0)."""
    return _from_environment("MOSAIC_DRAKE_CLUSTER_TIMEOUT", DEFAULT_CLUSTER_TIMEOUT, float,
                             lambda v: math.isfinite(v) and 0 < v <= 86400, "a number of seconds in (0, 86400]")


# --- local worker processes --------------------------------------------------------------------

def _pool_context():
    return multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")


#: Where :func:`report_progress` reports: a function of the fraction, or None (nobody listens).
_REPORTER = None
#: In a local worker: the pipe its progress goes to (inherited from the pool), or None.
_PROGRESS_QUEUE = None


def report_progress(fraction: float) -> None:
    """Tells whoever runs the current task (:func:`run_tasks`'s ``on_progress``) that ``fraction`` of it
    is done; nothing when nobody listens (e.g. on a Dask worker). Cheap: call it a hundred times a task."""
    if _REPORTER is not None:
        _REPORTER(float(fraction))


def _call_reporting(function, task, index: int):
    """:func:`_call` in a local worker, its progress reports sent to the parent as (index, fraction)."""
    global _REPORTER
    channel = _PROGRESS_QUEUE
    _REPORTER = None if channel is None else (lambda fraction: channel.put((index, fraction)))
    try:
        return _call(function, task)
    finally:
        _REPORTER = None


def _worker_start(parent: int, progress=None) -> None:
    global _PROGRESS_QUEUE
    _PROGRESS_QUEUE = progress
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


@contextlib.contextmanager
def worker_pool(workers: int, progress=None):
    """``workers`` local worker processes; ``progress``: a queue of the pool's context they inherit
    (where :func:`report_progress` sends their tasks' progress)."""
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=_pool_context(),
                               initializer=_worker_start, initargs=(os.getpid(), progress))
    try:
        yield pool
    except BaseException:
        processes = list((getattr(pool, "_processes", None) or {}).values())
        # The queue's feeder thread may be blocked writing tasks to workers that are about to die; on
        # Python 3.11.2 (Debian's) the executor then joins it forever at exit. Don't join it (it is a
        # daemon thread).
        call_queue = getattr(pool, "_call_queue", None)
        if call_queue is not None:
            call_queue.cancel_join_thread()
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.kill()
        for process in processes:
            process.join(timeout=5)
        raise
    pool.shutdown(wait=True)


# --- running tasks -----------------------------------------------------------------------------

def _one_line(text: str, most: int = 200) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= most else line[:most - 3] + "..."


def _describe(exc: BaseException) -> str:
    if isinstance(exc, BrokenProcessPool):
        return "a worker process died (killed, or out of memory)"
    return _one_line(f"{type(exc).__name__}: {exc}")


def _portable(exc: MosaicError) -> MosaicError:
    """``exc`` if it survives pickling (every package error does), else a plain MosaicError with its
    message."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return MosaicError(str(exc))


def _call(function, task):
    """A task in a local worker (or here): ``("ok", result)``, ``("refused", error)`` for a package
    error, ``("error", why)`` for anything else it raised (lost work, tried again)."""
    try:
        return "ok", function(task)
    except MosaicError as exc:
        return "refused", _portable(exc)
    except Exception as exc:
        return "error", _describe(exc)


def _call_on_dask(function, task):
    """A task on a Dask worker: a package error comes back as ``("refused", error)`` (Dask must not
    retry a refusal); anything else is raised, so Dask's ``retries`` run it again."""
    try:
        return "ok", function(task)
    except MosaicError as exc:
        return "refused", _portable(exc)


def run_tasks(
    tasks: Sequence,
    function: Callable,
    *,
    workers: int = 1,
    client=None,
    on_done: Callable,
    on_lost: Callable,
    on_progress: Optional[Callable] = None,
) -> None:
    """Runs ``function(task)`` for every task: here (``workers == 1``), in ``workers`` local worker
    processes, or on the Dask cluster of ``client`` (see :func:`cluster`).

    ``on_done(task, result)`` is called, in this thread, as each task finishes; ``on_lost(task,
    reason)`` for each task whose work was lost on every try (see the module docstring); each task
    gets exactly one of the two, unless a refusal or an exception of a callback ends the run first.
    ``on_progress(task, fraction)``, in this thread too, as a running task reports how far it has got
    (:func:`report_progress`; a retried task starts again from 0); not on a Dask cluster.

    Raises:
        MosaicError: a task raised it (the same error); the other tasks are cancelled.
    """
    tasks = list(tasks)
    if not tasks:
        return
    if client is not None:
        _run_on_dask(client, tasks, function, on_done, on_lost)
        return
    budget = retries()
    attempts = [0] * len(tasks)
    todo = list(range(len(tasks)))
    global _REPORTER
    while todo:
        lost = []
        if workers <= 1:
            for i in todo:
                if on_progress is not None:
                    _REPORTER = lambda fraction, task=tasks[i]: on_progress(task, fraction)
                try:
                    kind, value = _call(function, tasks[i])
                finally:
                    _REPORTER = None
                if kind == "ok":
                    on_done(tasks[i], value)
                elif kind == "refused":
                    raise value
                else:
                    lost.append((i, value))
        else:
            channel = _pool_context().SimpleQueue() if on_progress is not None else None

            def drain():
                while channel is not None and not channel.empty():
                    index, fraction = channel.get()
                    on_progress(tasks[index], fraction)

            with worker_pool(min(workers, len(todo)), channel) as pool:
                futures = {pool.submit(_call_reporting, function, tasks[i], i): i for i in todo}
                for future in _as_completed(futures, drain):
                    i = futures[future]
                    try:
                        kind, value = future.result()
                    except Exception as exc:  # the worker died, or its answer could not be read
                        kind, value = "error", _describe(exc)
                    if kind == "ok":
                        on_done(tasks[i], value)
                    elif kind == "refused":
                        raise value  # worker_pool cancels the rest and kills the workers
                    else:
                        lost.append((i, value))
        todo = []
        for i, reason in lost:
            attempts[i] += 1
            if attempts[i] > budget:
                on_lost(tasks[i], f"{reason} (tried {attempts[i]} times)" if attempts[i] > 1 else reason)
            else:
                todo.append(i)


def _as_completed(futures, drain, poll: float = 0.1):
    """The futures as they complete, like ``as_completed``; ``drain()`` runs every ``poll`` s while
    they run, and before each is handed out (its progress reports first)."""
    pending = set(futures)
    while pending:
        done, pending = wait(pending, timeout=poll, return_when=FIRST_COMPLETED)
        drain()
        yield from done


def _run_on_dask(client, tasks, function, on_done, on_lost) -> None:
    budget = retries()
    timeout = cluster_timeout()
    address = client.scheduler.address
    finished: queue.Queue = queue.Queue()  # futures as they finish, fail or are cancelled
    futures = {}
    for i, task in enumerate(tasks):
        future = client.submit(_call_on_dask, function, task, pure=False, retries=budget)
        futures[future] = i
        future.add_done_callback(finished.put)
    pending = set(futures)
    last_progress = time.monotonic()
    workerless_since = None
    try:
        while pending:
            done = []
            with contextlib.suppress(queue.Empty):
                done.append(finished.get(timeout=1.0))
                while True:
                    done.append(finished.get_nowait())
            for future in done:
                if future not in pending:
                    continue
                pending.discard(future)
                i = futures[future]
                last_progress = time.monotonic()
                if future.status == "finished":
                    try:
                        kind, value = future.result()
                    except Exception as exc:  # its result could not be fetched: lost
                        on_lost(tasks[i], f"its result was lost: {_describe(exc)}")
                        continue
                    if kind == "refused":
                        raise value
                    on_done(tasks[i], value)
                elif future.status == "cancelled":
                    on_lost(tasks[i], "the connection to the Dask scheduler was lost")
                elif future.status == "error":  # failed on every try (its worker killed, or an error)
                    try:
                        why = _describe(future.exception(timeout=timeout))
                    except Exception as exc:
                        why = _describe(exc)
                    on_lost(tasks[i], f"failed on every try on the cluster: {why}")
                else:
                    on_lost(tasks[i], f"its work was lost on the cluster ({future.status})")
            if not pending or time.monotonic() - last_progress < 2.0:
                continue
            # No task finished for a while: is the scheduler still there, and has it a worker?
            try:
                identity = _probe(address, timeout)
            except InvalidParameterError:
                identity = None
            if identity is None:
                reason = f"the Dask scheduler at {address} stopped answering"
            elif identity.get("n_workers", len(identity.get("workers") or ())) == 0:
                now = time.monotonic()
                workerless_since = workerless_since or now
                if now - workerless_since < timeout:
                    last_progress = now - 1.0  # look again in a second or so
                    continue
                reason = f"the Dask cluster at {address} had no worker for {timeout:g} s"
            else:
                workerless_since = None
                last_progress = time.monotonic() - 1.0
                continue
            for future in pending:
                on_lost(tasks[futures[future]], reason)
            pending = set()
    finally:
        leftover = [f for f in futures if not f.done()]
        if leftover:
            with contextlib.suppress(Exception):
                client.cancel(leftover)


# --- Dask clusters -----------------------------------------------------------------------------

_HOST = re.compile(r"^(?=.{1,253}$)[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*\.?$")


def check_scheduler_address(address, name: str = "scheduler") -> str:
    """``address`` as ``SCHEME://HOST:PORT`` after checking its form (nothing is connected).

    Accepted: ``tcp://``, ``tls://``, ``ws://`` or ``wss://`` (none: ``tcp://``), a host name, an IPv4
    address or a bracketed IPv6 address, and a port in [1, 65535]; nothing after the port.

    Raises:
        InvalidParameterError (``name``): any other form.
    """
    def refuse(why: str):
        raise InvalidParameterError(
            name, f"{name} must read SCHEME://HOST:PORT with SCHEME one of {', '.join(SCHEMES)} (e.g. "
            f"tcp://127.0.0.1:8786), got {address!r}: {why}.")

    if not isinstance(address, str) or not address.strip():
        refuse("an empty address")
    text = address.strip()
    scheme = "tcp"
    if "://" in text:
        scheme, text = text.split("://", 1)
        scheme = scheme.lower()
        if scheme not in SCHEMES:
            refuse(f"{scheme!r} is not a scheduler's scheme")
    if any(c in text for c in "/?#@ \t"):
        refuse("a scheduler's address has no path, query, user or spaces")
    if text.startswith("["):
        host, sep, rest = text[1:].partition("]")
        if not sep or not rest.startswith(":") or not re.fullmatch(r"[0-9A-Fa-f:.]+", host or "-"):
            refuse("a bracketed IPv6 address must read [ADDRESS]:PORT")
        port = rest[1:]
        shown = f"[{host}]"
    else:
        host, sep, port = text.rpartition(":")
        if not sep:
            refuse("no port")
        if not host:
            refuse("no host")
        if not _HOST.match(host):
            refuse(f"{host!r} is not a host name or an IP address")
        shown = host
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        refuse(f"the port must be an integer in [1, 65535], got {port!r}")
    return f"{scheme}://{shown}:{int(port)}"


async def _identity(address: str, timeout: float) -> dict:
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        with contextlib.suppress(Exception):
            await comm.close()


def _probe(address: str, timeout: float) -> dict:
    """The scheduler's identity (``type``, ``n_workers``, ...), asked over a connection of its own
    within ``timeout`` seconds, in a thread of its own (a hard deadline, whatever hangs).

    Raises:
        InvalidParameterError (``scheduler``): no answer in time, a refused connection, or an answer
            that is not a Dask scheduler's.
    """
    outcome: dict = {}

    def ask():
        try:
            outcome["value"] = asyncio.run(asyncio.wait_for(_identity(address, timeout), timeout))
        except BaseException as exc:  # noqa: BLE001 - reported below
            outcome["error"] = exc

    thread = threading.Thread(target=ask, name="mosaic-drake scheduler probe", daemon=True)
    thread.start()
    thread.join(timeout + 2.0)
    if "value" not in outcome:
        error = outcome.get("error")
        if error is None or isinstance(error, (TimeoutError, asyncio.TimeoutError)):
            why = f"no answer as a Dask scheduler within {timeout:g} s (MOSAIC_DRAKE_CLUSTER_TIMEOUT)"
        else:
            why = _describe(error)
        raise InvalidParameterError("scheduler", f"{address}: {why}")
    value = outcome["value"]
    if not isinstance(value, dict) or value.get("type") != "Scheduler":
        raise InvalidParameterError("scheduler", f"{address} answered, but not as a Dask scheduler")
    return value


@contextlib.contextmanager
def cluster(address, *, name: str = "scheduler"):
    """A ``distributed.Client`` of the scheduler at ``address``, with at least one worker, or a refusal.

    The address's form is checked first (:func:`check_scheduler_address`); the scheduler must then
    answer as a Dask scheduler within :func:`cluster_timeout` seconds, and have a worker within as long
    again. The client is closed when the block ends.

    Raises:
        InvalidParameterError (``name``): a malformed address, no dask.distributed, an address that does
            not answer as a scheduler in time, or a scheduler without a worker in time; one sentence.
    """
    address = check_scheduler_address(address, name)
    timeout = cluster_timeout()
    try:
        from distributed import Client
    except ImportError:
        raise InvalidParameterError(
            name, f"{name} needs dask.distributed: pip install -e '.[distributed]'") from None
    try:
        identity = _probe(address, timeout)
    except InvalidParameterError as exc:
        raise InvalidParameterError(name, f"{name} {exc}") from None
    try:
        client = Client(address, timeout=f"{timeout}s", set_as_default=False)
    except Exception as exc:
        raise InvalidParameterError(name, f"{name} {address}: {_describe(exc)}") from None
    try:
        if identity.get("n_workers", 0) == 0:
            try:
                client.wait_for_workers(1, timeout=timeout)
            except Exception:
                raise InvalidParameterError(
                    name, f"{name} {address} is a Dask scheduler with no worker (waited {timeout:g} s, "
                    "MOSAIC_DRAKE_CLUSTER_TIMEOUT); start a worker: dask worker " + address) from None
        yield client
    finally:
        with contextlib.suppress(Exception):
            client.close(timeout=min(timeout, 10.0))
