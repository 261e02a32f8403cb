"""Local worker processes that never outlive their parent and stop at once when it is interrupted.

:func:`worker_pool` is a ``ProcessPoolExecutor`` (forked where the platform can: workers start in
milliseconds) whose workers ignore Ctrl-C (the parent handles it), ask the kernel to kill them when
the parent dies (Linux ``PR_SET_PDEATHSIG``), and are killed, queued work cancelled, when the block
ends with an exception such as ``KeyboardInterrupt``.
"""

import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
from concurrent.futures import ProcessPoolExecutor

from ..core.errors import InvalidParameterError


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


def _pool_context():
    return multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")


def _worker_start(parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


@contextlib.contextmanager
def worker_pool(workers: int):
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=_pool_context(),
                               initializer=_worker_start, initargs=(os.getpid(),))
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
