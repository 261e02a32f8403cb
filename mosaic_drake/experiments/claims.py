"""A claim of a reproduction is one declaration: what it checks, the paper's sentence behind it, the
cells of trials it reads, and how it scores them (:class:`Claim`).

:func:`register_claim` adds a claim to :data:`REGISTRY`; :func:`~mosaic_drake.experiments.study.run_reading`
runs the union of the registered claims' cells (each once, however many claims read it) and scores every
claim on them, in the order they were registered. A *cell* (:class:`Cell`) is a group of trials of one
learner: its torque cost R, its start, and the teacher it imitates (none: alone). The paper's claims are
declared in :mod:`mosaic_drake.experiments.paper_claims`; a new claim is one more declaration, in any file::

    from mosaic_drake.experiments.claims import Cell, Claim, register_claim

    register_claim(Claim(
        id="rescued-at-0.01", checks="imitating the R = 0.001 teacher, R = 0.01 succeeds most of the time",
        cells=(Cell(R=0.01, teacher_R=0.001),),
        score=lambda evidence: {"holds": evidence.rate(Cell(R=0.01, teacher_R=0.001))["rate"] > 0.5}))

:data:`CLAIMS`, :data:`LOOSE_CLAIMS` and :data:`PAPER_SENTENCES` are live views of the registry: the
scored claims (id → what it checks), the ones reported but not scored, and the paper's sentences.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Optional

from ..core.errors import InvalidParameterError, check_positive
from ..storage.teacher import Teacher
from .sweep import summarize

@dataclass(frozen=True)
class Cell:
    """A group of trials a claim reads: learners of torque cost ``R`` from ``start`` (None: the plant's
    imitation start, else its default start), imitating the study's teacher of torque cost
    ``teacher_R`` (run from the plant's default start), or alone (None)."""

    R: float
    start: Optional[tuple] = None
    teacher_R: Optional[float] = None

    def __post_init__(self):
        check_positive("R", self.R)
        if self.teacher_R is not None:
            check_positive("teacher_R", self.teacher_R)
        if self.start is not None and (not isinstance(self.start, tuple) or
                                       not all(isinstance(v, (int, float)) for v in self.start)):
            raise InvalidParameterError("start", f"start must be None or a tuple of numbers, got {self.start!r}.")

    @property
    def imitation(self) -> bool:
        return self.teacher_R is not None

    def on(self, spec, default: Optional[tuple] = None) -> "Cell":
        """This cell with its start made explicit for the plant ``spec`` (a
        :class:`~mosaic_drake.plants.base.PlantSpec`): its own, else ``default``, else the plant's
        imitation start, else its default start."""
        start = self.start if self.start is not None else default
        start = tuple(float(v) for v in (spec.learner_initial_state if start is None else start))
        if len(start) != spec.num_states:
            raise InvalidParameterError("start", f"a cell's start needs the {spec.name}'s {spec.num_states} "
                                                 f"states, got {start!r}.")
        return self if start == self.start else replace(self, start=start)

    def label(self) -> str:
        """e.g. ``R=0.002 from 0.2618`` or ``R=0.01 from 0.2618 imitating R=0.001``."""
        imitating = f" imitating R={self.teacher_R:g}" if self.imitation else ""
        where = "the imitation start" if self.start is None else f"{self.start[0]:.4g}"
        return f"R={self.R:g} from {where}{imitating}"


def two_proportion_z(a: dict, b: dict) -> float:
    """The two-proportion z of cell a's rate over cell b's (dicts with ``successes``, ``trials``, ``rate``)."""
    p = (a["successes"] + b["successes"]) / (a["trials"] + b["trials"])
    if p in (0.0, 1.0):
        return 0.0
    return (a["rate"] - b["rate"]) / math.sqrt(p * (1 - p) * (1 / a["trials"] + 1 / b["trials"]))


class Evidence:
    """What a claim scores: the trials of every cell run, the teachers, the trials per cell."""

    def __init__(self, results: dict, teachers: dict, trials: int, resolve: Optional[Callable] = None):
        self._results, self._teachers, self.trials = results, teachers, trials
        self._resolve = resolve or (lambda cell: cell)  # a claim's cell → the cell that was run

    def results(self, cell: Cell) -> list:
        """The cell's trials (:class:`~mosaic_drake.experiments.batch.BatchResult`, seed order)."""
        cell = self._resolve(cell)
        if cell not in self._results:
            raise InvalidParameterError("cell", f"{cell.label()} was not run: a claim reads only the cells it declares.")
        return self._results[cell]

    def rate(self, cell: Cell) -> dict:
        """The cell's successes, rate, Wilson interval (``ci``), mean first entry into the goal region
        (``mean_time``) and mean settle time."""
        summary = summarize(cell.R, cell.imitation, self.results(cell))
        return {"successes": summary.successes, "trials": summary.trials, "rate": summary.success_rate,
                "ci": [summary.ci_low, summary.ci_high], "mean_time": summary.mean_time,
                "mean_settle_time": summary.mean_settle_time}

    def teacher(self, R: float) -> Teacher:
        """The study's teacher of torque cost ``R`` (a cell of some claim imitates it)."""
        if R not in self._teachers:
            raise InvalidParameterError("R", f"no cell imitates an R = {R:g} teacher, so none was run.")
        return self._teachers[R]


@dataclass(frozen=True)
class Claim:
    """One claim: ``id``; ``checks``, what it checks in words; ``cells``, the cells it reads; ``score``,
    a function of the :class:`Evidence` returning ``{"holds": bool, ...}`` (the other entries are its
    numbers, JSON-ready, written into the study's results; an optional ``margin`` in [0, 1] says how
    close a claim that does not hold came, the search's tie-break); ``sentence``, the paper's words behind it;
    ``scored``: whether it counts in a reading's score (a looser variant is reported, not scored);
    ``plant``: the plant whose study scores it, by the name its spec goes by (a shipped plant's name,
    ``"module:NAME"`` for a plant from outside the package; None: any plant's)."""

    id: str
    checks: str
    cells: tuple
    score: Callable[[Evidence], dict]
    sentence: str = ""
    scored: bool = True
    plant: Optional[str] = None

    def __post_init__(self):
        if not isinstance(self.id, str) or not self.id or any(c.isspace() for c in self.id):
            raise InvalidParameterError("id", f"a claim's id must be a non-empty word, got {self.id!r}.")
        if not isinstance(self.cells, tuple) or not self.cells or not all(isinstance(c, Cell) for c in self.cells):
            raise InvalidParameterError("cells", f"claim {self.id!r}: cells must be a non-empty tuple of Cell, "
                                                 f"got {self.cells!r}.")
        if not callable(self.score):
            raise InvalidParameterError("score", f"claim {self.id!r}: score must be callable.")
        if self.plant is not None and (not isinstance(self.plant, str) or not self.plant):
            raise InvalidParameterError("plant", f"claim {self.id!r}: plant must be None or a plant's name, "
                                                 f"got {self.plant!r}.")

    def applies_to(self, plant: str) -> bool:
        """Whether a study of ``plant`` scores this claim."""
        return self.plant is None or self.plant == plant


#: The registered claims by id, in the order they were registered.
REGISTRY: dict[str, Claim] = {}


def register_claim(claim: Claim) -> Claim:
    """Adds ``claim`` to :data:`REGISTRY` (every study scores it from then on) and returns it.

    Raises:
        InvalidParameterError: ``claim`` is no :class:`Claim`, or its id is taken.
    """
    if not isinstance(claim, Claim):
        raise InvalidParameterError("claim", f"claim must be a Claim, got {type(claim).__name__}.")
    if claim.id in REGISTRY:
        raise InvalidParameterError("claim", f"a claim {claim.id!r} is already registered.")
    REGISTRY[claim.id] = claim
    return claim


def unregister_claim(claim_id: str) -> Claim:
    """Removes the claim ``claim_id`` from :data:`REGISTRY` and returns it."""
    if claim_id not in REGISTRY:
        raise InvalidParameterError("claim_id", f"no claim {claim_id!r} is registered.")
    return REGISTRY.pop(claim_id)


class _View(Mapping):
    """A live view of the registry: id → one field, for the claims ``keep`` selects."""

    def __init__(self, keep: Callable[[Claim], bool], field: str):
        self._keep, self._field = keep, field

    def _selected(self) -> dict:
        return {i: getattr(c, self._field) for i, c in REGISTRY.items() if self._keep(c)}

    def __getitem__(self, key):
        return self._selected()[key]

    def __iter__(self):
        return iter(self._selected())

    def __len__(self):
        return len(self._selected())

    def __repr__(self):
        return repr(self._selected())


#: The scored claims: id → what it checks.
CLAIMS: Mapping = _View(lambda c: c.scored, "checks")
#: The claims reported beside them and not scored (looser variants): id → what it checks.
LOOSE_CLAIMS: Mapping = _View(lambda c: not c.scored, "checks")
#: id → the paper's sentence, for the claims that quote one.
PAPER_SENTENCES: Mapping = _View(lambda c: bool(c.sentence), "sentence")


def claim_ids(readings, scored: bool = True) -> list:
    """The ids of the claims scored (``scored``) or only reported in ``readings`` (results of
    :func:`~mosaic_drake.experiments.study.run_reading`), in the order the readings list them: what a
    report of those readings tabulates, whatever is registered now."""
    return list(dict.fromkeys(c["id"] for r in readings for c in r["claims"] if c.get("scored", True) == scored))


def claim_text(claim_id: str) -> str:
    """What the claim ``claim_id`` checks, in words (its id when it is not registered in this process)."""
    return REGISTRY[claim_id].checks if claim_id in REGISTRY else claim_id
