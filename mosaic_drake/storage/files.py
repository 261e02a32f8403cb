"""Output files: one policy for every command, and atomic writes.

An output goes onto a regular file or a new path only (never a device, a FIFO or a folder), never onto
an input of the same command, and never two onto one path (:func:`check_outputs`). It is written
atomically (a temporary file in the same folder, then a rename), so a failed write leaves the previous
file as it was, and a link at its path is replaced, never written through.

A long run that owns an output folder (a sweep's or a study's ``--out``) holds :func:`output_lock` on
it: an exclusive ``flock`` on the folder's lock file, :data:`LOCK_NAME`, which holds the owner's PID. A
second run on the same folder is refused in one sentence naming that PID; the lock goes with the
process, however it ends.
"""

import contextlib
import errno
import fcntl
import os
import stat
import tempfile
import threading
from pathlib import Path

from ..core.errors import InvalidParameterError

#: The lock file a run keeps in the output folder it owns (it holds the owner's PID).
LOCK_NAME = ".mosaic-drake.lock"

_HELD: dict = {}  # real path of a locked folder -> [fd, depth]: this process's locks (reentrant)
_HELD_GUARD = threading.Lock()


def path_kind(path) -> str:
    """What an existing ``path`` that is not a regular file is, in words ("a folder", "a FIFO (named
    pipe)", ...), for the messages that refuse it."""
    mode = os.stat(path).st_mode
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def check_output_path(name: str, path) -> Path:
    """Checks that ``path`` can be written as a regular file; returns it as a Path.

    Refused: an empty name, an existing path that is not a regular file, and a folder that cannot
    take new files (tried by creating and removing a temporary file in the nearest existing folder).
    """
    if path is None or str(path).strip() == "":
        raise InvalidParameterError(name, f"{name} must name a file, got an empty path.")
    target = Path(path)
    if target.exists() and not target.is_file():
        raise InvalidParameterError(name, f"{name} {path} is {path_kind(target)}; give a regular file or a new path.")
    folder = target.parent
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise InvalidParameterError(name, f"{name} {path}: {folder} is not a folder.")
    before = os.stat(folder)
    try:  # a real try (root passes os.access anywhere); the folder's times are put back after it
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".mosaic-write-check.")
        os.close(fd)
        os.unlink(probe)
        os.utime(folder, ns=(before.st_atime_ns, before.st_mtime_ns))
    except OSError as exc:
        raise InvalidParameterError(name, f"{name} {path}: cannot create files under {folder} "
                                    f"({exc.strerror or exc}).") from None
    return target


def check_outputs(outputs: dict, inputs: dict) -> None:
    """``outputs`` {flag: path} must each be writable (:func:`check_output_path`), none on another or
    on one of ``inputs`` {flag: path} (the same file however it is spelled)."""
    seen = {}
    for flag, path in inputs.items():
        if path:
            seen[os.path.realpath(path)] = flag
    for flag, path in outputs.items():
        check_output_path(flag, path)
        real = os.path.realpath(path)
        if real in seen:
            other = seen[real]
            raise InvalidParameterError(
                flag, f"{flag} {path} is the same file as {other}; an output never goes onto an input or "
                "another output.")
        seen[real] = flag


def atomic_write(path, data) -> Path:
    """Writes ``data`` (bytes or str) to ``path`` so that readers never see a partial file.

    The folder is created if needed; the file gets the usual permissions (0666 less the umask). An
    existing ``path`` that is not a regular file is refused, not replaced.
    """
    path = Path(path)
    if path.exists() and not path.is_file():
        raise InvalidParameterError("path", f"{path} is {path_kind(path)}; an output goes onto a regular file or a new path.")
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = data.encode() if isinstance(data, str) else data
    # The temporary name is the file's cut short: a name of 255 bytes (the limit) must not fail on it.
    short = os.fsencode(path.name)[:100].decode(errors="ignore")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{short}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(payload)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _holder(fd: int) -> str:
    try:
        text = os.pread(fd, 64, 0).decode(errors="replace").strip()
    except OSError:
        text = ""
    return f"PID {text}" if text.isdigit() else "PID unknown"


@contextlib.contextmanager
def output_lock(folder, name: str = "--out"):
    """Holds the exclusive lock of output folder ``folder`` (created if new) for the block; yields the
    lock file's path. Reentrant within a process (an inner block on a folder this process holds just
    nests); released when the outermost block ends, or when the process dies.

    Raises:
        InvalidParameterError (``name``): another process holds the folder (its PID is named), or the
            lock file cannot be made (a link, not a regular file, no permission, no lock support).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    key = os.path.realpath(folder)
    with _HELD_GUARD:
        held = _HELD.get(key)
        if held is not None:
            held[1] += 1
    if held is not None:
        try:
            yield folder / LOCK_NAME
        finally:
            with _HELD_GUARD:
                held[1] -= 1
        return
    path = folder / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
    except OSError as exc:
        why = "it is a symbolic link" if exc.errno == errno.ELOOP else (exc.strerror or str(exc))
        raise InvalidParameterError(name, f"{name} {folder}: cannot use its lock file {path} ({why}).") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise InvalidParameterError(name, f"{name} {folder}: its lock file {path} is not a regular file.")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InvalidParameterError(
                name, f"{name} {folder} is in use by another run ({_holder(fd)}, lock file {path}); wait for "
                f"it to end or give another {name}.") from None
        except OSError as exc:
            raise InvalidParameterError(
                name, f"{name} {folder}: cannot lock {path} ({exc.strerror or exc}).") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    except BaseException:
        os.close(fd)
        raise
    entry = [fd, 1]
    with _HELD_GUARD:
        _HELD[key] = entry
    try:
        yield path
    finally:
        with _HELD_GUARD:
            _HELD.pop(key, None)
        try:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)  # for forked children that share the descriptor, too
        finally:
            os.close(fd)
