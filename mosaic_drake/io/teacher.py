"""Teacher files: a recorded movement to observe and imitate (Sec. 2.2, 3.3).

A teacher is an ``.npz`` archive with the arrays

==========  ===========  =====================================================
array       shape        meaning
==========  ===========  =====================================================
``t``       (n,)         sample times [s], strictly increasing
``x``       (n, nx)      states in the plant's order (the acrobot's θ1, θ2, θ̇1, θ̇2 [rad, rad/s])
``u``       (n,)         optional: the torque applied from each sample on [N·m]
``lam``     (n, m)       optional: the teacher's own responsibilities
``log_lam`` (n, m)       optional: their logarithms, finite where ``lam`` underflows to 0
``config``  ()           optional: a JSON string, e.g. the swing-up config
==========  ===========  =====================================================

so a trajectory from anywhere (another controller, motion capture) is just ``t`` and ``x``. Loading
never unpickles (``allow_pickle=False``) and refuses missing arrays, wrong shapes, a ``t`` that does not
strictly increase, and NaN or inf, with a :class:`TeacherFileError` naming the file and the problem.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from ..core.errors import InvalidParameterError, MosaicError
from .files import atomic_write


class TeacherFileError(MosaicError, ValueError):
    """A teacher file is missing, unreadable or malformed; the message names the file."""


@dataclass(frozen=True)
class Teacher:
    """A recorded movement: times ``t`` (n,), states ``x`` (n, nx), optional ``u`` (n,), ``lam`` (n, m)."""

    t: np.ndarray
    x: np.ndarray
    u: Optional[np.ndarray] = None
    lam: Optional[np.ndarray] = None
    config: Optional[dict] = None
    source: str = "<memory>"
    log_lam: Optional[np.ndarray] = None

    def __post_init__(self):
        _validate(self.source, self.t, self.x, self.u, self.lam, self.log_lam)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def state_trajectory(self):
        """x(t) as a first-order hold on the teacher's clock shifted to start at 0, for replay."""
        return PiecewisePolynomial.FirstOrderHold(self.t - self.t[0], self.x.T)

    @classmethod
    def from_result(cls, result) -> "Teacher":
        """A teacher from a :class:`~mosaic_drake.experiments.swingup.SwingUpResult`."""
        u = result.u if result.u_applied is None else result.u_applied
        return cls(t=result.t, x=result.x, u=u, lam=result.lam, log_lam=result.log_lam,
                   config=result.config.to_dict(), source="<swing-up result>")


def _validate(name, t, x, u, lam, log_lam=None) -> None:
    def fail(problem):
        raise TeacherFileError(f"Teacher {name}: {problem}")

    for key, value in (("t", t), ("x", x), ("u", u), ("lam", lam), ("log_lam", log_lam)):
        if value is None:
            continue
        if not isinstance(value, np.ndarray) or value.dtype.kind not in "fiu":
            fail(f"array {key!r} must be numeric, got dtype {getattr(value, 'dtype', type(value))}.")
        if not np.all(np.isfinite(value)):
            fail(f"array {key!r} holds NaN or inf.")
    if t.ndim != 1 or t.size < 2:
        fail(f"'t' must have shape (n,) with n >= 2, got {t.shape}.")
    n = t.size
    if x.ndim != 2 or x.shape[0] != n or x.shape[1] < 1:
        fail(f"'x' must have shape ({n}, states) to match 't', got {x.shape}.")
    if u is not None and u.shape != (n,):
        fail(f"'u' must have shape ({n},), got {u.shape}.")
    if lam is not None and (lam.ndim != 2 or lam.shape[0] != n or lam.shape[1] < 1):
        fail(f"'lam' must have shape ({n}, modules), got {lam.shape}.")
    if lam is not None and np.any(lam < 0):
        fail("'lam' holds negative responsibilities.")
    if log_lam is not None and (log_lam.ndim != 2 or log_lam.shape[0] != n or log_lam.shape[1] < 1
                                or (lam is not None and log_lam.shape != lam.shape)):
        fail(f"'log_lam' must have shape ({n}, modules) like 'lam', got {log_lam.shape}.")
    if log_lam is not None and np.any(log_lam > 1e-9):
        fail("'log_lam' holds log-responsibilities above 0.")
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0))
        fail(f"'t' must strictly increase, but t[{k + 1}] = {t[k + 1]} follows t[{k}] = {t[k]}.")


def load_teacher(path) -> Teacher:
    """Reads a teacher ``.npz``; raises :class:`TeacherFileError` naming the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise TeacherFileError(f"Teacher {path}: no such file.")
    with open(path, "rb") as f:
        if f.read(4) != b"PK\x03\x04":
            raise TeacherFileError(f"Teacher {path}: not an .npz archive (expected a zip of .npy arrays).")
    try:
        with np.load(path, allow_pickle=False) as archive:
            names = set(archive.files)
            missing = {"t", "x"} - names
            if missing:
                raise TeacherFileError(
                    f"Teacher {path}: missing array(s) {sorted(missing)}; it has {sorted(names)}."
                )
            arrays = {k: archive[k] for k in ("t", "x", "u", "lam", "log_lam") if k in names}
            config = None
            if "config" in names:
                raw = archive["config"]
                if raw.dtype.kind not in "US" or raw.shape != ():
                    raise TeacherFileError(f"Teacher {path}: 'config' must be a JSON string.")
                text = raw.item().decode() if raw.dtype.kind == "S" else str(raw)
                config = json.loads(text)
                if not isinstance(config, dict):
                    raise TeacherFileError(f"Teacher {path}: 'config' must be a JSON object.")
    except TeacherFileError:
        raise
    except json.JSONDecodeError as exc:
        raise TeacherFileError(f"Teacher {path}: 'config' is not valid JSON ({exc}).") from exc
    except UnicodeDecodeError as exc:
        raise TeacherFileError(f"Teacher {path}: 'config' is not UTF-8 text ({exc}).") from exc
    except ValueError as exc:
        if "pickle" in str(exc):  # np.load refuses object arrays without pickle
            raise TeacherFileError(
                f"Teacher {path}: holds an array that needs pickle to load, which is refused: {exc}"
            ) from exc
        raise TeacherFileError(f"Teacher {path}: an array is corrupt ({exc}).") from exc
    except (OSError, zipfile.BadZipFile, EOFError) as exc:
        raise TeacherFileError(f"Teacher {path}: not an .npz archive ({exc}).") from exc
    return Teacher(
        t=arrays["t"].astype(float) if arrays["t"].dtype.kind in "iu" else arrays["t"],
        x=arrays["x"],
        u=arrays.get("u"),
        lam=arrays.get("lam"),
        log_lam=arrays.get("log_lam"),
        config=config,
        source=str(path),
    )


def save_teacher(path, teacher: Teacher) -> Path:
    """Writes ``teacher`` to ``path`` (.npz), atomically (a temporary file, then a rename)."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
    arrays = {"t": teacher.t, "x": teacher.x}
    if teacher.u is not None:
        arrays["u"] = teacher.u
    if teacher.lam is not None:
        arrays["lam"] = teacher.lam
    if teacher.log_lam is not None:
        arrays["log_lam"] = teacher.log_lam
    if teacher.config is not None:
        arrays["config"] = np.array(json.dumps(teacher.config))
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return atomic_write(path, buffer.getvalue())


def as_teacher(teacher, plant=None) -> Teacher:
    """A :class:`Teacher`, loading it when given the path of a teacher file; with ``plant`` (a
    :class:`~mosaic_drake.plants.base.PlantSpec`), checked to hold that plant's states."""
    if isinstance(teacher, (str, os.PathLike)):
        teacher = load_teacher(teacher)
    if not isinstance(teacher, Teacher):
        raise InvalidParameterError(
            "teacher", f"teacher must be a Teacher or the path of a teacher file, got {type(teacher).__name__}.")
    recorded = (teacher.config or {}).get("plant")
    if plant is not None and isinstance(recorded, str) and recorded != plant.name:
        raise TeacherFileError(
            f"Teacher {teacher.source}: was recorded on the {recorded}, not the {plant.name}; observe it "
            f"with that plant's modules (--plant {recorded}).")
    if plant is not None and teacher.x.shape[1] != plant.num_states:
        raise TeacherFileError(
            f"Teacher {teacher.source}: holds {teacher.x.shape[1]} states per sample; the {plant.name} has "
            f"{plant.num_states} ({', '.join(plant.state_names)}).")
    return teacher
