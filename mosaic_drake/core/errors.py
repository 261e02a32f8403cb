"""Typed errors and the one place input checks live.

Every check raises an error that names the offending parameter and says what was expected, so a
misuse reads as one full sentence (cf. python-control's ``control/exception.py`` and ``_check_shape``).

Every error of the package (:class:`MosaicError` and its subclasses, here and elsewhere) pickles and
unpickles as itself, with its message and attributes (``parameter``, ...): a refusal raised in a worker
process or on a Dask worker reaches the caller as the same error.

This module is the first the package imports. When the process is the ``mosaic-drake`` command
(``mosaic-drake ...`` or ``python -m mosaic_drake ...``), it first makes Ctrl-C and SIGTERM during the
start-up imports end the command with one line (``mosaic-drake: interrupted``) and status 130 (143)
instead of a traceback; the command's ``main`` replaces that handling with its own as it starts. It also
drops Matplotlib's start-up notice about a config folder it cannot make (a read-only HOME), which the
command's user cannot act on and Matplotlib recovers from.
"""

from __future__ import annotations

import os
import signal
import sys


def _is_the_command() -> bool:
    """Is this process the ``mosaic-drake`` command (its console script or ``python -m``)?"""
    argv = list(getattr(sys, "orig_argv", None) or ())
    for i, word in enumerate(argv[:-1]):
        if word == "-m" and argv[i + 1] in ("mosaic_drake", "mosaic_drake.cli"):
            return True
    return bool(sys.argv) and os.path.basename(sys.argv[0] or "") == "mosaic-drake"


def _interrupted_at_start(signum, frame):  # pragma: no cover - runs in the command's process only
    os.write(2, b"mosaic-drake: interrupted\n")
    os._exit(130 if signum == signal.SIGINT else 143)


def _guard_the_start() -> None:
    """Ctrl-C / SIGTERM while the command imports: one line and status 130 / 143, not a traceback. A
    signal the command was started ignoring stays ignored."""
    try:
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, _interrupted_at_start)
        if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
            signal.signal(signal.SIGTERM, _interrupted_at_start)
    except ValueError:  # not the main thread: nothing to guard
        pass


class _NoConfigFolderNotice:
    """Drops Matplotlib's notice that it cannot make its config folder (a read-only HOME): three lines
    about MPLCONFIGDIR on every command, though it then works in a temporary folder all the same."""

    def filter(self, record) -> bool:
        text = str(record.msg)
        return not (text.startswith("mkdir -p failed for path") or text.endswith("is not a writable directory")
                    or "MPLCONFIGDIR" in text)


def _quiet_matplotlib_start() -> None:
    import logging

    logging.getLogger("matplotlib").addFilter(_NoConfigFolderNotice())


if _is_the_command():
    _guard_the_start()  # before the heavy imports (numpy here, then pydrake)
    _quiet_matplotlib_start()  # before Matplotlib is imported, which picks its folders then

import math  # noqa: E402
from collections.abc import Sequence  # noqa: E402

import numpy as np  # noqa: E402


def _rebuild(kind, args, state):
    """Unpickles a package error without calling its ``__init__`` (whose signature may differ from
    its ``args``): the same type, message (``args``) and attributes."""
    error = kind.__new__(kind, *args)
    error.args = args
    error.__dict__.update(state)
    return error


class MosaicError(Exception):
    """Base class of every error this package raises on purpose.

    It and every subclass pickle as themselves, with their message and attributes, so an error raised
    in a worker process arrives in the parent unchanged.
    """

    def __reduce__(self):
        return (_rebuild, (type(self), self.args, dict(self.__dict__)))


class InvalidParameterError(MosaicError, ValueError):
    """A parameter has the wrong shape, a non-finite value or is out of range.

    Attributes:
        parameter: the name of the offending parameter.
    """

    def __init__(self, parameter: str, message: str):
        super().__init__(message)
        self.parameter = parameter


class SimulationFailedError(MosaicError, RuntimeError):
    """A simulation stopped before its end (e.g. its state became non-finite)."""


class IncompleteRunError(MosaicError, RuntimeError):
    """Some of a run's work was lost and could not be run again: its worker process was killed, the
    Dask scheduler went away, the cluster had no worker left, or the task failed on every try. What ran
    is kept (a sweep's rows, a study's readings), nothing lost is counted as a result, and a rerun with
    the same output folder runs only what is missing.

    Attributes:
        what: what the run is made of (``"trials"``, ``"readings"``).
        missing: how many were not run. total: how many the run has.
        reasons: why, one short line per distinct cause.
        result: what ran, when the caller can use it (a sweep's :class:`SweepResult` of the trials that
            ran, the lost ones in its ``not_run``); None otherwise.
    """

    def __init__(self, what: str, missing: int, total: int, reasons=(), result=None):
        reasons = list(dict.fromkeys(reasons))
        why = "; ".join(reasons[:3]) + (f"; and {len(reasons) - 3} more" if len(reasons) > 3 else "")
        super().__init__(f"{missing} of {total} {what} were not run ({why or 'their work was lost'})")
        self.what, self.missing, self.total, self.reasons, self.result = what, missing, total, reasons, result


def shown(value) -> str:
    """``repr(value)`` as the user wrote it: numpy scalars and arrays as plain Python numbers and lists
    (``2.99``, not ``np.float64(2.99)``), and cut to 80 characters."""
    if isinstance(value, np.generic):
        value = value.item()
    elif isinstance(value, np.ndarray):
        value = value.tolist()
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def check_finite_array(
    name: str,
    value,
    shape: Sequence[int | None] | None = None,
) -> np.ndarray:
    """Returns ``value`` as a float array after checking its shape and finiteness.

    Args:
        name: the parameter's name, used in the error message.
        value: anything ``np.asarray`` accepts.
        shape: the expected shape; ``None`` entries match any length.

    Raises:
        InvalidParameterError: wrong shape, a non-numeric entry, NaN or inf.
    """
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(name, f"{name} must be numeric, got {shown(value)}.") from exc
    if shape is not None:
        ok = array.ndim == len(shape) and all(
            want is None or got == want for got, want in zip(array.shape, shape)
        )
        if not ok:
            want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
            raise InvalidParameterError(
                name, f"{name} must have shape {want}, got shape {array.shape}."
            )
    if not np.all(np.isfinite(array)):
        raise InvalidParameterError(name, f"{name} must be finite, got {array.tolist()!r}.")
    return array


def check_int(name: str, value, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """Returns ``value`` as an int after checking it is an integer (not a bool) within the bounds."""
    ok = not isinstance(value, bool) and isinstance(value, (int, np.integer, float, np.floating))
    if ok and isinstance(value, (float, np.floating)):
        ok = math.isfinite(value) and float(value).is_integer()
    if ok:
        value = int(value)
        ok = (minimum is None or value >= minimum) and (maximum is None or value <= maximum)
    if not ok:
        bounds = []
        if minimum is not None:
            bounds.append(f">= {minimum}")
        if maximum is not None:
            bounds.append(f"<= {maximum}")
        expected = "an integer" + (" " + " and ".join(bounds) if bounds else "")
        raise InvalidParameterError(name, f"{name} must be {expected}, got {shown(value)}.")
    return value


#: Drake's random generators take 32-bit seeds; larger ones would alias smaller ones.
MAX_SEED = 2**32 - 1


def check_seed(name: str, value) -> int:
    """A noise seed: an integer in [0, 2³² − 1]."""
    return check_int(name, value, minimum=0, maximum=MAX_SEED)


def check_positive(name: str, value, *, allow_zero: bool = False) -> float:
    """Returns ``value`` as a float after checking it is finite and positive (or >= 0)."""
    try:
        number = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(name, f"{name} must be a number, got {shown(value)}.") from exc
    bad = not math.isfinite(number) or (number < 0 if allow_zero else number <= 0)
    if bad:
        expected = "finite and >= 0" if allow_zero else "finite and > 0"
        raise InvalidParameterError(name, f"{name} must be {expected}, got {shown(value)}.")
    return number


def check_symmetric(name: str, matrix: np.ndarray, *, tol: float = 1e-10) -> None:
    """Raises unless ``matrix`` is symmetric to a relative tolerance."""
    scale = max(1.0, float(np.max(np.abs(matrix))) if matrix.size else 1.0)
    if not np.allclose(matrix, matrix.T, atol=tol * scale, rtol=0.0):
        raise InvalidParameterError(name, f"{name} must be symmetric, got {matrix.tolist()!r}.")


#: Resource limits with their defaults; each is overridable on purpose through the environment
#: variable ``MOSAIC_DRAKE_<NAME>`` (e.g. ``MOSAIC_DRAKE_MAX_TICKS=5000000``).
LIMITS = {
    "max_ticks": 1_000_000,  # ticks per run and per teacher (10⁴ s at dt = 0.01 s)
    "max_trials": 10_000_000,  # trials per sweep or study
    "max_episodes": 10_000,  # learning episodes
    "max_teacher_bytes": 512 * 2**20,  # a teacher file, and its arrays once uncompressed
    "max_teacher_samples": 2_000_000,  # samples (rows) of a teacher
}


def limit(name: str) -> int:
    """The resource limit ``name`` (see :data:`LIMITS`), from the environment when set there."""
    variable = f"MOSAIC_DRAKE_{name.upper()}"
    text = os.environ.get(variable)
    if text is None:
        return LIMITS[name]
    try:
        number = float(text)
        value = int(number)
    except (ValueError, OverflowError):  # not a number; inf
        raise InvalidParameterError(variable, f"{variable} must be an integer, got {text!r}.") from None
    if number != value:
        raise InvalidParameterError(variable, f"{variable} must be an integer, got {text!r}.")
    if value < 1:
        raise InvalidParameterError(variable, f"{variable} must be at least 1, got {value}.")
    return value


def check_range(name: str, value, low: float, high: float, *, unit: str = "") -> float:
    """Returns ``value`` as a float after checking low <= value <= high (and finite)."""
    number = check_positive(name, value, allow_zero=low <= 0.0) if low >= 0 else _finite(name, value)
    if not low <= number <= high:
        raise InvalidParameterError(
            name, f"{name} must lie in [{low:g}, {high:g}]{unit}, got {shown(value)}.")
    return number


def _finite(name: str, value) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(name, f"{name} must be a number, got {shown(value)}.") from None
    if not math.isfinite(number):
        raise InvalidParameterError(name, f"{name} must be finite, got {shown(value)}.")
    return number


#: Sane ranges of the method's parameters: beyond them the arithmetic is meaningless (σ = 1e-300 is a
#: division by zero, an angle of 1e20 rad has no digits left below 2π).
SIGMA_RANGE = (1e-3, 1e3)
EPSILON_RANGE = (0.0, 1e3)  # s
DT_RANGE = (1e-4, 1.0)  # s
STATE_RANGE = 1e3  # |x_j| of a start
TEACHER_STATE_RANGE = 1e6  # |x_j| of a teacher's sample


def check_ticks(name: str, duration: float, dt: float) -> int:
    """The ticks of a run of ``duration`` s at tick ``dt``, within :func:`limit` ("max_ticks")."""
    ticks = duration / dt
    most = limit("max_ticks")
    if ticks > most:
        raise InvalidParameterError(
            name, f"{name} of {duration:g} s at dt = {dt:g} s is {ticks:.3g} ticks; at most {most} "
            f"(MOSAIC_DRAKE_MAX_TICKS) are allowed.")
    return int(round(ticks))
