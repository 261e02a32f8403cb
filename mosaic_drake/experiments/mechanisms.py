"""The mechanism under a reading, as a figure: the runs of the paper's Figs. 6 and 7 under it.

A reading's result says which claims hold; its figure shows how (:func:`figure_mechanisms`): one
representative run of each of the runs the paper draws, under the reading, each as a panel of θ1 and
θ2 above and the responsibilities λ below against t, its symbol sequence in its title:

* Fig. 6: the learners alone of torque cost ``FIG6_R`` (0.0009, 0.001, 0.002) from the teachers' start
  (θ1 = π/6), with noise seed ``settings.seed``;
* Fig. 7: the R = 0.002 teacher the study selected for the reading (its seed is the result's
  ``teachers["0.002"]["seed"]``, from the reading's teacher start), the R = 0.002 learner alone from
  θ1 = π/12, and the same learner imitating that teacher: it observes the teacher with its own modules
  (σ_obs and ε the observer's) and takes the settings' prior of the observation (the package's default:
  λ_obs at the same t, dashed), as the study's cell does.

Each run is one swing-up on the per-trial engine
(:class:`~mosaic_drake.experiments.swingup.SwingUpRunner`), so its states and λ are logged, of the
config :func:`~mosaic_drake.experiments.study.swingup_config` makes of the reading, with the batched
engine's noise draws (``noise_source="numpy"``): the teacher is the study's own teacher run, and each
learner is the trial of seed ``settings.seed`` of the study's cell, as far as the two engines agree.
The per-trial engine breaks the λ ↔ u loop at the midpoint; under a reading with another loop break
the figure says so.

:func:`write_mechanism_figures` writes the figure of each top reading of a reading search
(:func:`~mosaic_drake.experiments.search.run_search`) into the search's folder as ``top_<rank>.png``
(:data:`FIGURE_NAME`). The figures are derived output: one of them is rewritten by the next search,
but a file at one of their paths that is not such a figure (one without :data:`FIGURE_MARK` in its
PNG text) is never overwritten. Only the acrobot's paper claims define these runs; for another plant
no figure is written.

Matplotlib is imported only when a figure is drawn.
"""

from __future__ import annotations

import io
import math
import os
import struct
import textwrap
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import numpy as np

from ..core.errors import InvalidParameterError, MosaicError, check_int
from ..storage.files import atomic_write, output_lock, path_kind
from ..storage.teacher import Teacher
from ..plants import plant_spec
from . import paper_claims
from .config import ObserveConfig
from .imitate import imitation_prior
from .observe import observe
from .study import LITERAL, Reading, StudySettings, swingup_config
from .swingup import SwingUpResult, SwingUpRunner

#: A top reading's figure in the search's folder, by its 1-based rank.
FIGURE_NAME = "top_{rank}.png"
#: The PNG text entry (key, value) that marks a file as one of these figures (and so as rewritable).
FIGURE_MARK = ("mosaic_drake", "mechanism figure of a reading search")
#: How much of an existing file is read to find its PNG text [bytes].
_HEAD_BYTES = 1 << 20
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: The longest line of the figure's title, and the most of a note a panel without a run shows [characters].
_LINE_CHARS, _NOTE_CHARS = 170, 480

if TYPE_CHECKING:
    from matplotlib.figure import Figure


@dataclass(frozen=True)
class MechanismRun:
    """One panel's run: ``figure`` (``"Fig. 6"`` or ``"Fig. 7"``) and ``label`` (which run of it),
    ``result`` (the swing-up, or None when it could not run, ``note`` saying why), ``seed`` (its noise
    seed) and ``observed`` (for the imitating learner: the λ_obs it imitated, drawn dashed)."""

    label: str
    figure: str
    result: Optional[SwingUpResult]
    seed: Optional[int] = None
    observed: Optional[np.ndarray] = None
    note: str = ""


def reading_name(params: dict) -> str:
    """A reading in words: its fields that differ from the literal reading's (``"literal"``: none)."""
    return ", ".join(f"{k}={v}" for k, v in params.items() if v != getattr(LITERAL, k, object())) or "literal"


def _angle(value: float) -> str:
    """θ [rad] in words: ``π/6`` where it is π/k, else its value."""
    for k in range(1, 13):
        if math.isclose(value, math.pi / k, rel_tol=1e-9):
            return "π" if k == 1 else f"π/{k}"
    return f"{value:.4g} rad"


def _check(reading, settings, result) -> None:
    if not isinstance(reading, Reading):
        raise InvalidParameterError("reading", f"reading must be a Reading, got {type(reading).__name__}.")
    if not isinstance(settings, StudySettings):
        raise InvalidParameterError("settings", f"settings must be StudySettings, got {type(settings).__name__}.")
    if settings.plant != paper_claims.PLANT:
        raise InvalidParameterError(
            "settings", f"the mechanism figure shows the runs of the paper's Figs. 6 and 7, which only the "
                        f"{paper_claims.PLANT}'s claims define; settings.plant is {settings.plant!r}.")
    if not isinstance(result, dict):
        raise InvalidParameterError("result", f"result must be a reading's result (a dict), got "
                                              f"{type(result).__name__}.")
    teachers = result.get("teachers", {})
    if not isinstance(teachers, dict):
        raise InvalidParameterError("result", f"result['teachers'] must be a dict, got {type(teachers).__name__}.")


def _teacher_seed(result: dict) -> tuple[Optional[int], str]:
    """(the seed of the R = 0.002 teacher the study selected, "") or (None, why there is none)."""
    info = result.get("teachers", {}).get(f"{paper_claims.FIG7_TEACHER_R:g}")
    if info is None:
        why = result.get("error") or "the result names no teacher"
        return None, f"no R = {paper_claims.FIG7_TEACHER_R:g} teacher under this reading (the study's: {why})"
    seed = info.get("seed") if isinstance(info, dict) else None
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise InvalidParameterError("result", f"result['teachers']['{paper_claims.FIG7_TEACHER_R:g}']['seed'] "
                                              f"must be an int, got {seed!r}.")
    return seed, ""


def _config(reading: Reading, settings: StudySettings, R: float, initial_state=None):
    config = swingup_config(reading, settings, R, initial_state)
    return replace(config, noise_source="numpy") if config.noise else config  # the batched engine's draws


def _observer(learner) -> ObserveConfig:
    """The learner's observer: its config's fields (plant, R, tick, the reading's own) but the
    observer's σ_obs and ε (:class:`~mosaic_drake.experiments.config.ObserveConfig`'s, the paper's)."""
    shared = {f.name: getattr(learner, f.name) for f in fields(ObserveConfig)
              if f.name not in ("sigma", "epsilon") and hasattr(learner, f.name)}
    return ObserveConfig(**shared)


def _run(label: str, figure: str, config, seed: int, prior=None, observed=None) -> MechanismRun:
    try:
        result = SwingUpRunner(config, prior=prior).run(seed=seed)
    except MosaicError as exc:  # this run only: the panel says why
        return MechanismRun(label, figure, None, seed, observed, f"the run failed: {exc}")
    return MechanismRun(label, figure, result, seed, observed)


def mechanism_runs(reading: Reading, settings: StudySettings, result: dict) -> list[MechanismRun]:
    """The six runs of the reading's figure, in its order: Fig. 6's three learners alone, then Fig. 7's
    teacher, learner alone and learner imitating (see the module docstring). A run that cannot be made
    (no teacher under the reading, a failed run) is a :class:`MechanismRun` without a result.

    Raises:
        InvalidParameterError: a bad argument (``reading``, ``settings``, ``result``), or a plant other
            than the acrobot (``settings``).
    """
    _check(reading, settings, result)
    seed = settings.seed
    runs = [_run(f"R = {R:g} alone from θ1 = {_angle(paper_claims.TEACHER_START[0])}", "Fig. 6",
                 _config(reading, settings, R, paper_claims.TEACHER_START), seed) for R in paper_claims.FIG6_R]
    R = paper_claims.FIG7_TEACHER_R
    learner = _config(reading, settings, R, paper_claims.LEARNER_START)
    teacher_seed, why = _teacher_seed(result)
    teacher_config = _config(reading, settings, R)
    teacher_label = f"the R = {R:g} teacher from θ1 = {_angle(teacher_config.initial_state[0])}"
    if teacher_seed is None:
        teacher = MechanismRun(teacher_label, "Fig. 7", None, note=why)
    else:
        teacher = _run(teacher_label, "Fig. 7", teacher_config, teacher_seed)
    runs.append(teacher)
    start = _angle(paper_claims.LEARNER_START[0])
    runs.append(_run(f"R = {R:g} learner alone from θ1 = {start}", "Fig. 7", learner, seed))
    label = f"R = {R:g} learner imitating the teacher from θ1 = {start}"
    if teacher.result is None:
        runs.append(MechanismRun(label, "Fig. 7", None, note=teacher.note or "no teacher run"))
        return runs
    try:
        observation = observe(Teacher.from_result(teacher.result), config=_observer(learner))
        prior = imitation_prior(observation, settings.prior, dt=learner.dt, sigma=learner.sigma,
                                min_symbol_duration=learner.min_symbol_duration)
    except MosaicError as exc:
        runs.append(MechanismRun(label, "Fig. 7", None, seed, note=f"the teacher could not be observed: {exc}"))
        return runs
    runs.append(_run(f"{label} (prior: {settings.prior})", "Fig. 7", learner, seed, prior=prior,
                     observed=observation.lam))
    return runs


def _broken(values: np.ndarray) -> np.ndarray:
    """``values`` with NaN where a wrapped angle jumps by more than π, so no line crosses the panel."""
    values = np.array(values, dtype=float)
    if values.size > 1:
        values[1:][np.abs(np.diff(values)) > np.pi] = np.nan
    return values


def _panel(fig, slot, run: MechanismRun, end: float) -> None:
    """One run: θ1, θ2 against t above, λ (stacked) below, the label and the symbols in the title."""
    from ..viz import plots  # Matplotlib only when a figure is drawn

    inner = slot.subgridspec(2, 1, hspace=0.08)
    ax_x = fig.add_subplot(inner[0])
    ax_lam = fig.add_subplot(inner[1], sharex=ax_x)
    if run.result is None:
        ax_x.set_title(f"{run.figure}: {run.label}\nno run", fontsize=9)
        note = textwrap.shorten(run.note, _NOTE_CHARS, placeholder=" …")
        ax_x.text(0.5, 0.5, textwrap.fill(note, _LINE_CHARS // 2), ha="center", va="center", fontsize=8,
                  transform=ax_x.transAxes)
        ax_x.set_xticks([])
        ax_x.set_yticks([])
        ax_lam.set_axis_off()
        return
    result = run.result
    spec = plant_spec(result.config.plant)
    for k, (index, style) in enumerate(zip(spec.angle_indices, ("k", "tab:gray"))):
        ax_x.plot(result.t, _broken(plots._wrap_from(result.x[:, index], -np.pi / 2)), color=style, lw=0.9,
                  ls="-" if k == 0 else "--", label=spec.state_symbols[index])
    ticks = [-np.pi / 2, 0, np.pi / 2, np.pi, 3 * np.pi / 2]
    ax_x.set_yticks(ticks, ["−π/2", "0", "π/2", "π", "3π/2"], fontsize=7)
    ax_x.set_ylim(-np.pi / 2, 3 * np.pi / 2)
    ax_x.set_ylabel("angle [rad]", fontsize=8)
    ax_x.legend(loc="upper right", fontsize=7)
    ax_x.tick_params(labelbottom=False)
    plots.plot_responsibility(ax_lam, result.t, result.lam, title="λ", prior=run.observed)
    ax_lam.set_title("")
    ax_lam.get_legend().remove()
    ax_lam.set_ylabel("λ (stacked)", fontsize=8)
    for ax in (ax_x, ax_lam):
        if end > 0:
            ax.set_xlim(0.0, end)
        if result.success:
            ax.axvline(result.time_to_goal, color="k", ls=":", lw=0.8)
    seed = f", seed {run.seed}" if run.seed is not None else ""
    outcome = f"symbols {result.symbols}; {plots.goal_outcome(result)}"
    if len(outcome) > 75:  # a long sequence: the outcome on a line of its own, inside the panel's width
        outcome = f"symbols {result.symbols};\n{plots.goal_outcome(result)}"
    ax_x.set_title(f"{run.figure}: {run.label}{seed}\n{outcome}", fontsize=9)


def figure_mechanisms(reading: Reading, settings: StudySettings, result: dict, *, runs=None) -> "Figure":
    """The reading's mechanism figure: Fig. 6's runs in the left column, Fig. 7's in the right, each a
    panel of θ1, θ2 and λ against t with its symbol sequence in its title (the dashed lines of the
    imitating learner are the λ_obs it imitated; the dotted line, the first entry into the goal region).
    ``runs``: the runs to draw (default: :func:`mechanism_runs` of the arguments).

    Raises:
        InvalidParameterError: as :func:`mechanism_runs`.
    """
    _check(reading, settings, result)
    runs = mechanism_runs(reading, settings, result) if runs is None else list(runs)
    if len(runs) != 6 or not all(isinstance(r, MechanismRun) for r in runs):
        raise InvalidParameterError("runs", "runs must be the six MechanismRuns of mechanism_runs.")
    from matplotlib.figure import Figure  # Matplotlib only when a figure is drawn

    from ..viz import plots

    ends = [plots.figure_end(r.result) for r in runs if r.result is not None]
    end = max(ends, default=0.0)
    loop = (f"; the runs break the λ ↔ u loop at the midpoint (the per-trial engine's), the reading at "
            f"{reading.loop_break!r}" if reading.loop_break != "midpoint" else "")
    title = (f"Mechanisms under the reading {reading_name(asdict(reading))} ({settings.plant})\n"
             f"left: Fig. 6's runs; right: Fig. 7's. Each: θ1, θ2 (above) and λ, stacked (below), against t "
             f"(dotted: the first entry into the goal region; dashed: the λ_obs imitated); one run each{loop}")
    title = "\n".join(textwrap.fill(line, _LINE_CHARS) for line in title.split("\n"))
    fig = Figure(figsize=(14, 13))
    fig.suptitle(title, fontsize=10, y=0.995, va="top")
    top = 0.99 - 0.016 * (title.count("\n") + 1) - 0.04  # below the title and the panels' two-line titles
    outer = fig.add_gridspec(3, 2, left=0.06, right=0.98, top=top, bottom=0.07, hspace=0.42, wspace=0.14)
    for k, run in enumerate(runs):
        _panel(fig, outer[k % 3, k // 3], run, end)
    n = next((r.result.lam.shape[1] for r in runs if r.result is not None), 0)
    if n:
        from matplotlib.patches import Patch

        from ..viz.style import module_color

        fig.legend([Patch(color=module_color(i)) for i in range(1, n + 1)], [f"λ{i}" for i in range(1, n + 1)],
                   loc="lower center", ncol=n, fontsize=9, frameon=False)
    return fig


def figure_png(fig) -> bytes:
    """``fig`` as PNG bytes, marked as a mechanism figure (:data:`FIGURE_MARK`)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, metadata={FIGURE_MARK[0]: FIGURE_MARK[1]})
    return buffer.getvalue()


def png_text(path) -> dict:
    """The text entries (``tEXt``) of the PNG at ``path`` before its image data; {} for a file that is
    not a PNG."""
    with open(path, "rb") as f:
        data = f.read(_HEAD_BYTES)
    if not data.startswith(_PNG_SIGNATURE):
        return {}
    found, pos = {}, len(_PNG_SIGNATURE)
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if kind in (b"IDAT", b"IEND"):
            break
        if kind == b"tEXt":
            key, _, value = data[pos + 8:pos + 8 + length].partition(b"\0")
            found[key.decode("latin-1")] = value.decode("latin-1")
        pos += 12 + length
    return found


def is_mechanism_figure(path) -> bool:
    """Is ``path`` a regular file written by :func:`write_mechanism_figures` (marked :data:`FIGURE_MARK`)?"""
    try:
        return os.path.isfile(path) and png_text(path).get(FIGURE_MARK[0]) == FIGURE_MARK[1]
    except OSError:
        return False


def figure_paths(out_dir, count: int, name: str = "out_dir") -> list[Path]:
    """The paths of ``count`` top readings' figures in ``out_dir``, after checking that each is new or
    one of these figures (which may be rewritten).

    Raises:
        InvalidParameterError (``name``): a path holds something else (a user's file, a folder, a link
            to either); it is left as it is.
    """
    count = check_int("count", count, minimum=0, maximum=100_000)
    paths = [Path(out_dir) / FIGURE_NAME.format(rank=rank) for rank in range(1, count + 1)]
    for path in paths:
        if os.path.lexists(path) and not is_mechanism_figure(path):
            what = path_kind(path) if os.path.exists(path) and not os.path.isfile(path) else \
                "a file that is not a mechanism figure of a reading search"
            raise InvalidParameterError(
                name, f"{name} {out_dir}: {path.name} is {what}; it is never overwritten: move it, or give "
                      f"another {name}.")
    return paths


def write_mechanism_figures(search: dict, out_dir) -> list[Path]:
    """Draws the mechanism figure of each of the search's top readings (``search["top"]``, as
    :func:`~mosaic_drake.experiments.search.run_search` returns them, under its ``settings``) and writes
    them into ``out_dir`` as ``top_1.png``, ``top_2.png``, … in rank order; returns their paths. A
    search of a plant other than the acrobot gets none ([]). Each is written atomically, under the
    folder's lock (:func:`~mosaic_drake.storage.files.output_lock`).

    Raises:
        InvalidParameterError: a malformed ``search``; a path of ``out_dir`` holding something other
            than one of these figures (``out_dir``; checked before any is drawn).
    """
    if not isinstance(search, dict) or not isinstance(search.get("top"), list) \
            or not isinstance(search.get("settings"), dict):
        raise InvalidParameterError("search", "search must be a reading search as run_search returns it "
                                              "(with its 'settings' and 'top').")
    try:
        settings = StudySettings(**search["settings"])
        readings = [Reading(**r["params"]) for r in search["top"]]
    except (TypeError, KeyError, InvalidParameterError) as exc:
        raise InvalidParameterError("search", f"search's settings or top readings do not parse ({exc}).") from None
    if settings.plant != paper_claims.PLANT:
        return []
    with output_lock(out_dir, "out_dir"):
        paths = figure_paths(out_dir, len(readings))
        for path, reading, result in zip(paths, readings, search["top"]):
            atomic_write(path, figure_png(figure_mechanisms(reading, settings, result)))
    return paths
