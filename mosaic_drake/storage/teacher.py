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

A teacher may also be a ``.csv`` file (read by :func:`load_teacher` with the csv module, written by
:func:`save_teacher_csv`): a header row, then one row per sample. The columns, in any order, are

* ``t``: the sample times [s], strictly increasing (required);
* the plant's state names as its :class:`~mosaic_drake.plants.base.PlantSpec` declares them, e.g. for the
  acrobot ``theta1, theta2, theta1dot, theta2dot`` (all required);
* optional ``u`` (plants with one input) or ``u_1 … u_nu``: the torque from each sample on, read into
  ``Teacher.u`` (one input only: ``Teacher.u`` is (n,));
* optional ``lam_1 … lam_m``: the teacher's own responsibilities, read into ``Teacher.lam`` (numbered
  from 1 without gaps).

Any other column is refused by name (a misspelt state name must not be silently dropped), as are a
missing state column, a duplicated column, a short or long row, an empty or non-numeric cell, NaN or
inf, and a ``t`` that does not strictly increase; blank lines and lines starting with ``#`` are skipped.

A teacher may be sampled on any grid: :func:`resample_to_tick` puts it on the learner's tick.
"""

from __future__ import annotations

import array
import csv
import io
import json
import math
import os
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from ..core.errors import TEACHER_STATE_RANGE, InvalidParameterError, MosaicError, check_positive, limit
from ..plants import PLANTS, PlantSpec, plant_spec
from .files import atomic_write, path_kind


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
    if lam is not None and np.any(np.abs(lam.sum(axis=1) - 1.0) > 1e-6):
        row = int(np.argmax(np.abs(lam.sum(axis=1) - 1.0) > 1e-6))
        fail(f"'lam' rows must be probability vectors (sum 1); row {row} sums to {lam[row].sum():g}.")
    if n > limit("max_teacher_samples"):
        fail(f"has {n} samples; the limit is {limit('max_teacher_samples')} (MOSAIC_DRAKE_MAX_TEACHER_SAMPLES).")
    if np.any(np.abs(x) > TEACHER_STATE_RANGE):
        fail(f"'x' holds states beyond ±{TEACHER_STATE_RANGE:g}.")
    if log_lam is not None and (log_lam.ndim != 2 or log_lam.shape[0] != n or log_lam.shape[1] < 1
                                or (lam is not None and log_lam.shape != lam.shape)):
        fail(f"'log_lam' must have shape ({n}, modules) like 'lam', got {log_lam.shape}.")
    if log_lam is not None and np.any(log_lam > 1e-9):
        fail("'log_lam' holds log-responsibilities above 0.")
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0))
        fail(f"'t' must strictly increase, but t[{k + 1}] = {float(t[k + 1])!r} follows t[{k}] = {float(t[k])!r}.")


class TeacherResolutionWarning(UserWarning):
    """A teacher is sampled coarser than the tick (but not so coarse that it is refused)."""


def _as_plant(plant) -> Optional[PlantSpec]:
    return None if plant is None else plant_spec(plant)


def _plant_of_header(header: list, fail) -> PlantSpec:
    """The registered plant a CSV header is for: of the plants whose state names it holds, the one with
    the most of them (a cart-pole's header holds the pendulum's two names too); when it holds no plant's
    names in full, the one that shares the most with it (so that the parser names the missing columns).
    Refused when no plant shares a name with it, or the best are tied."""
    names = set(header)

    def fit(spec):
        shared = len(set(spec.state_names) & names)
        return (shared == len(spec.state_names), shared)

    ranked = sorted(PLANTS.values(), key=fit, reverse=True)
    if ranked and fit(ranked[0])[1] > 0 and (len(ranked) == 1 or fit(ranked[1]) != fit(ranked[0])):
        return ranked[0]
    known = "; ".join(f"{spec.name}: {', '.join(spec.state_names)}" for spec in PLANTS.values())
    fail(f"the plant cannot be told from its header {header}; give plant (the known plants' state "
         f"columns: {known}).")


def load_teacher(path, plant=None) -> Teacher:
    """Reads a teacher ``.npz`` or ``.csv`` (by its suffix; see the module docstring for both formats).

    Args:
        path: the file.
        plant: a :class:`~mosaic_drake.plants.base.PlantSpec` or a plant's name: a CSV's state columns
            are that plant's ``state_names``. Without it, a CSV's plant is the registered plant whose
            state names its header holds (refused when none or several fit). An ``.npz`` does not
            need it.

    Raises:
        TeacherFileError: the file is missing or malformed; the message names the file and the problem.
        InvalidParameterError: ``plant`` is no known plant.
    """
    path = Path(path)
    spec = _as_plant(plant)
    if not path.is_file():
        raise TeacherFileError(f"Teacher {path}: {_not_a_file(path)}")
    most = limit("max_teacher_bytes")
    size = path.stat().st_size
    if size > most:
        raise TeacherFileError(f"Teacher {path}: is {size} bytes; the limit is {most} (MOSAIC_DRAKE_MAX_TEACHER_BYTES).")
    with open(path, "rb") as f:
        magic = f.read(4)
    if magic != b"PK\x03\x04":
        if path.suffix.lower() == ".csv":
            return _load_csv(path, spec)
        if path.suffix.lower() == ".npz":
            raise TeacherFileError(f"Teacher {path}: not an .npz archive (expected a zip of .npy arrays).")
        raise TeacherFileError(
            f"Teacher {path}: not an .npz archive (a zip of .npy arrays) nor a .csv file (by its suffix).")
    _check_archive(path, most)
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
                config = _parse_config_json(path, text)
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


#: The arrays a teacher archive may hold (see the module docstring); any other member is refused.
MEMBERS = ("t", "x", "u", "lam", "log_lam", "config")

#: The deepest nesting a teacher's ``config`` JSON may have (a swing-up config has 3 levels).
MAX_CONFIG_DEPTH = 32


def _not_a_file(path: Path) -> str:
    """Why ``path`` (not a regular file) cannot be read as a teacher, in words."""
    try:
        kind = path_kind(path)
    except FileNotFoundError:
        return "no such file."
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})."
    return f"is {kind}; a teacher is read from a regular file."


def _parse_config_json(path: Path, text: str) -> dict:
    """The teacher's ``config`` member: a JSON object, its nesting checked before it is parsed (a
    recursive parser would exhaust the stack on ``[[[[…``)."""
    import re

    depth = deepest = 0
    for match in re.finditer(r'"(?:[^"\\]|\\.)*"|[\[\]{}]', text):
        token = match.group()
        if token in "[{":
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > MAX_CONFIG_DEPTH:
                    raise TeacherFileError(
                        f"Teacher {path}: 'config' is nested more than {MAX_CONFIG_DEPTH} levels deep.")
        elif token in "]}":
            depth -= 1
    config = json.loads(text)
    if not isinstance(config, dict):
        raise TeacherFileError(f"Teacher {path}: 'config' must be a JSON object.")
    return config


def _check_archive(path: Path, most: int) -> None:
    """Before anything is inflated: the members are :data:`MEMBERS`, each once (a misspelt or unknown
    one is refused by name, so that nothing is silently dropped, and a second ``x`` is not silently
    preferred), and each an .npy array whose header declares a numeric shape that, with every other
    member's, fits in ``most`` bytes (and no member's own size says more)."""
    try:
        with zipfile.ZipFile(path) as archive:
            members = archive.infolist()
            names = [m.filename for m in members]
            twice = sorted({n for n in names if names.count(n) > 1})
            if twice:
                raise TeacherFileError(f"Teacher {path}: member(s) {twice} appear more than once in the archive.")
            known = {f"{name}.npy" for name in MEMBERS}
            for name in names:
                if name not in known:
                    base = name[:-4] if name.endswith(".npy") else name
                    close = [m for m in MEMBERS if m.lower() == base.lower().replace("-", "_")]
                    hint = f" (did you mean {close[0]!r}?)" if close else ""
                    raise TeacherFileError(
                        f"Teacher {path}: unknown member {name!r}{hint}; a teacher archive holds the arrays "
                        f"{', '.join(MEMBERS)} (t and x required).")
            if sum(m.file_size for m in members) > most:
                raise TeacherFileError(
                    f"Teacher {path}: its arrays would take {sum(m.file_size for m in members)} bytes "
                    f"uncompressed; the limit is {most} (MOSAIC_DRAKE_MAX_TEACHER_BYTES).")
            for member in members:
                if not member.filename.endswith(".npy"):
                    raise TeacherFileError(f"Teacher {path}: member {member.filename!r} is not an .npy array.")
                with archive.open(member) as f:
                    version = np.lib.format.read_magic(f)
                    read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                                   else np.lib.format.read_array_header_2_0)
                    shape, _, dtype = read_header(f, max_header_size=100_000)
                need = float(np.prod(shape, dtype=float)) * dtype.itemsize
                if need > member.file_size:
                    raise TeacherFileError(
                        f"Teacher {path}: member {member.filename!r} declares shape {shape} "
                        f"({need:.3g} bytes) but holds {member.file_size} bytes.")
    except TeacherFileError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise TeacherFileError(f"Teacher {path}: not an .npz archive of .npy arrays ({exc}).") from exc


def teacher_path(path) -> Path:
    """The file :func:`save_teacher` writes for ``path``: ``path`` itself when it ends in ``.npz`` (in any
    case: ``A.NPZ`` is written as ``A.NPZ``), else ``path`` with ``.npz`` appended. Check an output
    against others by this path, not the one given."""
    if path is None or str(path).strip() == "":
        raise InvalidParameterError("path", "path must name a file, got an empty path.")
    path = Path(path)
    return path if path.suffix.lower() == ".npz" else Path(f"{path}.npz")


def save_teacher(path, teacher: Teacher) -> Path:
    """Writes ``teacher`` to :func:`teacher_path` of ``path`` (.npz), atomically (a temporary file, then
    a rename)."""
    path = teacher_path(path)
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
    """A :class:`Teacher`, loading it when given the path of a teacher file (a CSV's columns are
    ``plant``'s state names, or those of the plant its header names without one); with ``plant`` (a
    :class:`~mosaic_drake.plants.base.PlantSpec`), checked to hold that plant's states. Not resampled:
    see :func:`resample_to_tick`."""
    if isinstance(teacher, (str, os.PathLike)):
        teacher = load_teacher(teacher, plant=plant)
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


#: The largest teacher CSV read unless told otherwise [bytes].
MAX_CSV_BYTES = 200 * 2**20  # besides MOSAIC_DRAKE_MAX_TEACHER_BYTES


#: The longest line of a teacher CSV [bytes]: a row of numbers is far shorter. Lines are read with
#: this bound, so a file of one huge line costs no more than it.
MAX_CSV_LINE = 64 * 2**10


def _csv_lines(f, fail):
    """(line number, cells) of each line of binary file ``f`` that is not blank or a ``#`` comment;
    every line is read bounded by :data:`MAX_CSV_LINE` and decoded as UTF-8 (a BOM is skipped)."""
    number = 0
    while True:
        raw = f.readline(MAX_CSV_LINE + 1)
        if not raw:
            return
        number += 1
        if len(raw) > MAX_CSV_LINE:
            fail(f"line {number} is longer than {MAX_CSV_LINE} bytes; a teacher CSV holds one sample of "
                 "numbers per line.")
        if number == 1 and raw.startswith(b"\xef\xbb\xbf"):
            raw = raw[3:]
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            fail(f"not UTF-8 text (line {number}: {exc.reason}).")
        try:
            row = next(csv.reader([text]), [])
        except csv.Error as exc:
            fail(f"not a CSV file (line {number}: {exc}).")
        if row and any(cell.strip() for cell in row) and not row[0].lstrip().startswith("#"):
            yield number, row


def _load_csv(path: Path, spec: Optional[PlantSpec], max_bytes: int = MAX_CSV_BYTES) -> Teacher:
    def fail(problem):
        raise TeacherFileError(f"Teacher {path}: {problem}")

    size = path.stat().st_size
    if size > max_bytes:
        fail(f"is {size} bytes; the limit for a teacher CSV is {max_bytes} (MAX_CSV_BYTES).")
    most = limit("max_teacher_samples")
    with open(path, "rb") as f:
        if _more_lines_than(f, most + 1):  # the header and more than `most` samples
            fail(f"has more than {most} samples; the limit is {most} (MOSAIC_DRAKE_MAX_TEACHER_SAMPLES).")
        f.seek(0)
        return _parse_csv(path, spec, f, fail, most)


def _more_lines_than(f, most: int, chunk: int = MAX_CSV_LINE) -> bool:
    """Whether binary file ``f`` has more than ``most`` lines that can hold a row, counted a chunk at a
    time and no further than the count: a refusal of a huge CSV reads (and parses) no more than it must.

    A line counts unless, stripped of blanks, commas and quotes, it is empty or starts with ``#``: every
    line :func:`_csv_lines` yields counts, so this never finds more rows than the parser would. A line
    longer than :data:`MAX_CSV_LINE` ends the count (the parser refuses it), so memory stays bounded."""
    count, rest = 0, b""
    while True:
        block = f.read(chunk)
        if not block:
            lines = [rest]
        else:
            lines = (rest + block).split(b"\n")
            rest = lines.pop()
        count += sum(1 for line in lines if (text := line.strip(b' \t\r\n,"')) and not text.startswith(b"#"))
        if count > most:
            return True
        if not block or len(rest) > MAX_CSV_LINE:  # a line too long to hold: the parser says so
            return False


def _parse_csv(path: Path, spec: Optional[PlantSpec], f, fail, most: int) -> Teacher:
    lines = _csv_lines(f, fail)
    first = next(lines, None)
    if first is None:
        names = "the plant's state names" if spec is None else ", ".join(spec.state_names)
        fail(f"is empty; a teacher CSV needs a header row (t, {names}).")
    header_line, header = first
    header = [name.strip() for name in header]
    if spec is None:
        spec = _plant_of_header(header, fail)
    required = ["t", *spec.state_names]
    expected = ", ".join(required)
    duplicated = sorted({name for name in header if header.count(name) > 1})
    if duplicated:
        fail(f"column(s) {duplicated} appear more than once in the header (line {header_line}).")
    missing = [name for name in required if name not in header]
    if missing:
        fail(f"missing column(s) {missing}; a {spec.name} teacher CSV has the columns {expected} "
             f"(then optional u, lam_1, lam_2, ...); it has {header}.")
    u_names = ["u"] if spec.num_inputs == 1 else [f"u_{i + 1}" for i in range(spec.num_inputs)]
    lam_names = sorted((name for name in header if name.startswith("lam_") and name[4:].isdigit()),
                       key=lambda name: int(name[4:]))
    unknown = [name for name in header if name not in required and name not in u_names and name not in lam_names]
    if unknown:
        fail(f"unknown column(s) {unknown}; a {spec.name} teacher CSV has the columns {expected} "
             f"(then optional u, lam_1, lam_2, ...).")
    if lam_names and [int(name[4:]) for name in lam_names] != list(range(1, len(lam_names) + 1)):
        fail(f"the responsibility columns must be lam_1 ... lam_m without gaps, got {lam_names}.")
    present_u = [name for name in u_names if name in header]
    if present_u and len(present_u) != len(u_names):
        fail(f"has {present_u} but not all of {u_names}.")
    # The rows are parsed as they are read, into 8 bytes a number: the text is never held whole.
    flat, numbers = array.array("d"), array.array("q")
    for number, row in lines:
        if len(numbers) >= most:
            fail(f"has more than {most} samples; the limit is {most} (MOSAIC_DRAKE_MAX_TEACHER_SAMPLES).")
        if len(row) != len(header):
            fail(f"line {number} has {len(row)} cells; the header has {len(header)}.")
        for c, cell in enumerate(row):
            try:
                if "_" in cell:  # float() reads '0.0_1' as 0.01: a digit separator is no CSV number
                    raise ValueError(cell)
                value = float(cell)
            except ValueError:
                fail(f"line {number}, column {header[c]!r}: {cell.strip()!r} is not a number.")
            if not math.isfinite(value):
                fail(f"line {number}, column {header[c]!r} holds {cell.strip()} (NaN or inf).")
            flat.append(value)
        numbers.append(number)
    if len(numbers) < 2:
        fail(f"holds {len(numbers)} sample row(s); a teacher needs at least 2.")
    values = np.frombuffer(flat, dtype=float).reshape(len(numbers), len(header)).copy()
    column = {name: values[:, header.index(name)] for name in header}
    t = column["t"]
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0))
        fail(f"'t' must strictly increase, but t = {float(t[k + 1])!r} on line {numbers[k + 1]} follows "
             f"t = {float(t[k])!r} on line {numbers[k]}.")
    x = np.column_stack([column[name] for name in spec.state_names])
    u = column["u"] if spec.num_inputs == 1 and "u" in column else None
    lam = np.column_stack([column[name] for name in lam_names]) if lam_names else None
    return Teacher(t=t, x=x, u=u, lam=lam, source=str(path))


def save_teacher_csv(path, teacher: Teacher, plant=None) -> Path:
    """Writes ``teacher`` to ``path`` as a teacher CSV (t, ``plant``'s state names, then ``u`` and
    ``lam_1 … lam_m`` when it has them), atomically; every number round-trips exactly (``repr``).
    Without ``plant``, the plant its config records (a run's teacher has one). ``config`` and
    ``log_lam`` are not written (a CSV carries the movement, not its provenance)."""
    if plant is None:
        plant = (teacher.config or {}).get("plant") if isinstance(teacher, Teacher) else None
        if not isinstance(plant, str):
            raise InvalidParameterError(
                "plant", "plant must be given: the teacher's config records no plant, and a teacher CSV's "
                "columns are a plant's state names.")
    spec = _as_plant(plant)
    if teacher.x.shape[1] != spec.num_states:
        raise TeacherFileError(
            f"Teacher {teacher.source}: holds {teacher.x.shape[1]} states per sample; the {spec.name} has "
            f"{spec.num_states} ({', '.join(spec.state_names)}).")
    header = ["t", *spec.state_names]
    columns = [teacher.t[:, None], teacher.x]
    if teacher.u is not None and spec.num_inputs == 1:
        header.append("u")
        columns.append(teacher.u[:, None])
    if teacher.lam is not None:
        header += [f"lam_{i + 1}" for i in range(teacher.lam.shape[1])]
        columns.append(teacher.lam)
    table = np.hstack(columns).astype(float)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    writer.writerows([[repr(v) for v in row] for row in table.tolist()])
    return atomic_write(Path(path), out.getvalue())


def resample_to_tick(teacher: Teacher, dt: float, *, warn_ratio: float = 2.0, max_ratio: float = 10.0) -> Teacher:
    """``teacher`` on the tick: its states at t_0 + k·dt for k = 0 … floor(duration/dt).

    The states are interpolated linearly between samples; angles as given (a recorded angle is
    continuous, not wrapped, so interpolating across ±π is not an issue here). ``u`` and ``lam`` are
    carried by a zero-order hold (the sample at or before each tick, as the teacher applied them);
    ``log_lam`` likewise; ``config`` and ``source`` are kept. A teacher already on the tick comes back
    as it is.

    How coarse a teacher may be is judged by its median sample spacing h against the tick: h/dt above
    ``max_ratio`` (10) is refused, since linear interpolation then invents the motion between samples;
    above ``warn_ratio`` (2) it is resampled with a :class:`TeacherResolutionWarning`; both name the
    ratio. A finer teacher is subsampled silently. So is each gap between two samples: one wider than
    ``max_ratio`` ticks is refused (naming where it is: interpolation across it would invent the motion),
    one wider than ``warn_ratio`` ticks warned about.

    Raises:
        TeacherFileError: too coarse, or shorter than one tick.
        InvalidParameterError: ``dt`` or the ratios are not positive and finite.
    """
    if not isinstance(teacher, Teacher):
        raise InvalidParameterError("teacher", f"teacher must be a Teacher, got {type(teacher).__name__}.")
    dt = check_positive("dt", dt)
    warn_ratio = check_positive("warn_ratio", warn_ratio)
    max_ratio = check_positive("max_ratio", max_ratio)
    spacing = float(np.median(np.diff(teacher.t)))
    ratio = spacing / dt
    described = f"sampled every {spacing:.4g} s, {ratio:.3g}× the tick {dt:g} s"
    if ratio > max_ratio * (1 + 1e-9):
        raise TeacherFileError(
            f"Teacher {teacher.source}: {described}; the limit is {max_ratio:g}× (resample it finer first).")
    if ratio > warn_ratio * (1 + 1e-9):
        warnings.warn(f"Teacher {teacher.source}: {described}; it is interpolated linearly onto the tick "
                      f"(sampling within {warn_ratio:g}× the tick is silent).", TeacherResolutionWarning,
                      stacklevel=2)
    steps = np.diff(teacher.t)
    widest = int(np.argmax(steps))
    gap = float(steps[widest])
    if gap > max_ratio * dt * (1 + 1e-9):
        raise TeacherFileError(
            f"Teacher {teacher.source}: has a gap of {gap:.4g} s ({gap / dt:.3g} ticks of {dt:g} s) between "
            f"t = {float(teacher.t[widest]):.6g} s and t = {float(teacher.t[widest + 1]):.6g} s (samples "
            f"{widest} and {widest + 1}); interpolating across it would invent the motion, so a gap may be "
            f"at most {max_ratio:g} ticks: split the recording at the gap, or fill it.")
    if gap > warn_ratio * dt * (1 + 1e-9) and ratio <= warn_ratio * (1 + 1e-9):
        warnings.warn(f"Teacher {teacher.source}: has a gap of {gap:.4g} s ({gap / dt:.3g} ticks) after "
                      f"t = {float(teacher.t[widest]):.6g} s; it is interpolated linearly across it.",
                      TeacherResolutionWarning, stacklevel=2)
    ticks = int(np.floor(teacher.duration / dt + 1e-9)) + 1
    if ticks < 2:
        raise TeacherFileError(
            f"Teacher {teacher.source}: lasts {teacher.duration:.4g} s, less than one tick of {dt:g} s.")
    t0 = float(teacher.t[0])
    grid = t0 + dt * np.arange(ticks)
    if teacher.t.size == ticks and np.allclose(teacher.t, grid, rtol=0.0, atol=1e-9 * dt):
        return teacher
    x = np.column_stack([np.interp(grid, teacher.t, teacher.x[:, i]) for i in range(teacher.x.shape[1])])
    hold = np.clip(np.searchsorted(teacher.t, grid + 1e-9 * dt, side="right") - 1, 0, teacher.t.size - 1)

    def held(values):
        return None if values is None else np.array(values[hold])

    return Teacher(t=grid, x=x, u=held(teacher.u), lam=held(teacher.lam), log_lam=held(teacher.log_lam),
                   config=teacher.config, source=teacher.source)
