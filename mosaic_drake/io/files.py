"""Output files: one policy for every command, and atomic writes.

An output goes onto a regular file or a new path only (never a device, a FIFO or a folder), never onto
an input of the same command, and never two onto one path (:func:`check_outputs`). It is written
atomically (a temporary file in the same folder, then a rename), so a failed write leaves the previous
file as it was.
"""

import os
import stat
import tempfile
from pathlib import Path

from ..core.errors import InvalidParameterError


def _kind(path: Path) -> str:
    mode = os.stat(path).st_mode
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket")):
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
        raise InvalidParameterError(name, f"{name} {path} is {_kind(target)}; give a regular file or a new path.")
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
        raise InvalidParameterError("path", f"{path} is {_kind(path)}; an output goes onto a regular file or a new path.")
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = data.encode() if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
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
