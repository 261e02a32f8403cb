"""Figures in the paper's style, drawn with matplotlib's ``Figure`` API (no display, no pyplot state).

Each ``figure_*`` function returns a matplotlib ``Figure``; :func:`save_figure` writes one as PNG
atomically. The markers of the dominant module are the paper's: × module 1, □ 2, + 3, ○ 4.
"""

import io
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..core.symbols import dominant_modules
from ..storage.files import atomic_write
from ..plants import PlantSpec, plant_spec
from .style import MODULE_MARKERS, module_color


def _wrap_from(a, low):
    """Angles into [low, low + 2π)."""
    return low + np.mod(np.asarray(a) - low, 2 * np.pi)


def save_figure(fig: Figure, path) -> Path:
    """Writes ``fig`` as a PNG at ``path`` (a temporary file, then a rename)."""
    return atomic_write(path, figure_png(fig))


def figure_png(fig: Figure) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    return buffer.getvalue()


def plot_phase(ax, x, lam, *, plant: PlantSpec | str, every: int = 4, title: str = "") -> None:
    """θ1–θ2 trajectory marked by the dominant module (Figs. 6–7, left column).

    For a plant with one angle (the pendulum, the cart-pole) the phase portrait θ–θ̇ of that angle.
    """
    plant = plant_spec(plant)
    dominant = dominant_modules(lam)
    one_joint = len(plant.angle_indices) < 2
    a = plant.angle_indices[0]
    th1 = _wrap_from(x[:, a], -np.pi / 2)
    th2 = x[:, a + plant.num_positions] if one_joint else _wrap_from(x[:, plant.angle_indices[1]], -np.pi / 2)
    for i in range(1, lam.shape[1] + 1):
        k = np.flatnonzero(dominant == i)[::every]
        if k.size:
            marker = MODULE_MARKERS[(i - 1) % len(MODULE_MARKERS)]
            ax.scatter(th1[k], th2[k], s=14, marker=marker, color=module_color(i),
                       facecolors="none" if marker in "so" else None, label=f"module {i}", linewidths=0.8)
    ticks = [-np.pi / 2, 0, np.pi / 2, np.pi, 3 * np.pi / 2]
    labels = ["−π/2", "0", "π/2", "π", "3π/2"]
    ax.set_xticks(ticks, labels)
    ax.set_xlim(-np.pi / 2, 3 * np.pi / 2)
    if one_joint:
        ax.set_xlabel(f"{plant.state_symbols[a]} [rad]")
        ax.set_ylabel(f"{plant.state_symbols[a + plant.num_positions]} [rad/s]")
    else:
        ax.set_yticks(ticks, labels)
        ax.set_ylim(-np.pi / 2, 3 * np.pi / 2)
        ax.set_xlabel(f"{plant.state_symbols[plant.angle_indices[0]]} [rad]")
        ax.set_ylabel(f"{plant.state_symbols[plant.angle_indices[1]]} [rad]")
    ax.set_title(title or "trajectory, marked by the dominant module")
    ax.legend(loc="upper right", fontsize=7, markerscale=1.2)


def _darker(rgb, factor: float = 0.55):
    return tuple(factor * c for c in rgb)


def plot_responsibility(ax, t, lam, *, title: str = "", prior=None) -> None:
    """λ_i(t) (Figs. 6–7, right column) as areas stacked in the modules' order, module 1 at the bottom:
    at each t the column from 0 to 1 is shared among the modules in proportion to their λ_i, so no
    module hides another (λ sums to 1). ``prior`` adds λ̂_i dashed, each as its own line from 0 in a
    darker shade of the module's colour."""
    lam = np.asarray(lam, dtype=float)
    t = np.asarray(t, dtype=float)
    n = lam.shape[1]
    m = min(len(t), len(lam))
    if m:
        ax.stackplot(t[:m], lam[:m].T, colors=[module_color(i + 1) for i in range(n)],
                     labels=[f"λ{i + 1}" for i in range(n)], linewidth=0.0, antialiased=False)
    if prior is not None:
        prior = np.asarray(prior, dtype=float)
        k = min(len(t), len(prior))
        for i in range(n):
            ax.plot(t[:k], prior[:k, i], color=_darker(module_color(i + 1)), lw=0.8, ls="--")
    ax.set_ylim(0.0, 1.0)
    if m:
        ax.set_xlim(t[0], t[m - 1])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("responsibility λ (stacked)")
    ax.set_title(title or "responsibility signal, stacked" + (" (dashed: prior λ̂)" if prior is not None else ""))
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7)  # outside: it covers no spell


def plot_tip_and_torque(ax_tip, ax_u, t, x, u, plant: PlantSpec) -> None:
    """Tip height (where the plant declares one) and the commanded input over time, named and in the
    unit the plant declares (a torque in N·m; the cart-pole's force in N)."""
    if plant.height is not None:
        ax_tip.plot(t, plant.height(x), color="k", lw=1.0)
        ax_tip.axhline(plant.top, color="grey", ls=":", lw=0.8)
        ax_tip.set_ylabel("tip height [m]")
        ax_tip.set_title(f"tip height ({plant.top:g} m = upright)")
    ax_tip.set_xlabel("t [s]")
    ax_u.plot(t, u, color="tab:red", lw=0.8)
    ax_u.set_xlabel("t [s]")
    name, unit = plant.input_name, plant.input_unit
    ax_u.set_ylabel(f"{name} u [{unit}]")
    ax_u.set_title(f"{name} (peak {np.max(np.abs(u)):.0f} {unit})" if len(u) else name)


#: How long after the settle time a swing-up's time panels go on [s].
SETTLE_MARGIN = 3.0


def goal_outcome(result) -> str:
    """The two times of a swing-up in a few words: "first in the goal at 2.62 s, settled from 10.75 s"."""
    if not result.success:
        return "goal not reached"
    first = f"first in the goal at {result.time_to_goal:.2f} s"
    settle = getattr(result, "settle_time", None)
    return f"{first}, settled from {settle:.2f} s" if settle is not None else f"{first}, never settled there"


def figure_end(result) -> float:
    """Where a swing-up's time panels end: the settle time + :data:`SETTLE_MARGIN`, or the end of the
    run when it did not settle (or settled too late for the margin)."""
    end = float(result.t[-1]) if len(result.t) else 0.0
    settle = getattr(result, "settle_time", None)
    return end if settle is None else min(end, settle + SETTLE_MARGIN)


def figure_swingup(result, *, title: str = "", prior=None) -> Figure:
    """A swing-up: Fig. 6-style panel above, tip height and the input below. The time panels run to the
    settle time + :data:`SETTLE_MARGIN` (the swing-up, not the long balance after it), or to the end of
    the run when it did not settle; dotted lines mark the first entry into the goal region and the
    settle time."""
    fig = Figure(figsize=(11, 8))
    (a, b), (c, d) = fig.subplots(2, 2)
    plant = plant_spec(result.config.plant)
    plot_phase(a, result.x, result.lam, plant=plant)
    plot_responsibility(b, result.t, result.lam, prior=prior)
    plot_tip_and_torque(c, d, result.t, result.x, result.u, plant)
    end = figure_end(result)
    whole = (result.t[-1] + result.config.dt) if len(result.t) else 0.0
    settle = getattr(result, "settle_time", None)
    for ax in (b, c, d):
        if end > 0:
            ax.set_xlim(0.0, end)
        if result.success:
            ax.axvline(result.time_to_goal, color="k", ls=":", lw=0.8)
        if settle is not None:
            ax.axvline(settle, color="k", ls="--", lw=0.8)
        if len(result.t) and end < result.t[-1]:
            ax.set_xlabel(f"t [s] (to the settle time + {SETTLE_MARGIN:g} s of {whole:g} s)")
    fig.suptitle(title or f"MOSAIC swing-up of the {result.config.plant}, R = {result.config.R:g}: "
                          f"{goal_outcome(result)}; symbols {result.symbols}\n"
                          "(dotted: first entry into the goal region; dashed: settled there for good)")
    fig.tight_layout()
    return fig


def figure_observation(teacher, observation) -> Figure:
    """An observation: the teacher's trajectory marked by λ_obs, and λ_obs beside the teacher's own λ."""
    fig = Figure(figsize=(11, 4.2))
    a, b = fig.subplots(1, 2)
    n = len(observation.t)
    plot_phase(a, teacher.x[:n], observation.lam, plant=observation.config.plant,
               title="teacher's trajectory, marked by λ_obs")
    plot_responsibility(b, observation.t, observation.lam, title="λ_obs (dashed: the teacher's own λ)",
                        prior=teacher.lam)
    fig.suptitle(f"Observed with R = {observation.config.R:g}: symbols {observation.symbols}"
                 + (f", agreement {100 * observation.agreement:.1f} %" if observation.agreement is not None else ""))
    fig.tight_layout()
    return fig


def figure_imitation(imitation) -> Figure:
    """An imitation (Fig. 7): the learner's swing-up with its prior λ̂ = λ_obs dashed."""
    run = imitation.swingup
    return figure_swingup(
        run, prior=imitation.observation.lam,
        title=f"Imitation, R = {run.config.R:g} from x0 = {[round(v, 3) for v in run.config.initial_state]}: "
              f"{goal_outcome(run)}\nsymbols {run.symbols} (teacher {imitation.teacher_symbols}, recognized "
              f"{imitation.recognized_symbols}); dotted: first entry, dashed: settled",
    )


def figure_fig8(cells) -> Figure:
    """Fig. 8: (a) success rate with Wilson 95 % intervals and (b) mean time to goal, against R.

    ○ with imitation, □ without, as in the paper. Panel (b), the paper's "average goal reaching time",
    draws the mean *first entry* into the goal region of the successes (solid, ``mean_time``): the
    paper counts a success when the swing-up region is reached, so a success's time is when it is
    reached. The mean *settle time* (from when the trials that settled stay inside to the end of the
    run, ``mean_settle_time``) is drawn dashed beside it.
    """
    fig = Figure(figsize=(10, 4))
    ax_rate, ax_time = fig.subplots(1, 2)
    for imitation, marker, label in ((True, "o", "with imitation"), (False, "s", "without imitation")):
        rows = sorted((c for c in cells if c.imitation == imitation), key=lambda c: c.R)
        R = [c.R for c in rows]
        rate = [c.success_rate for c in rows]
        err = [[max(0.0, c.success_rate - c.ci_low) for c in rows],
               [max(0.0, c.ci_high - c.success_rate) for c in rows]]
        ax_rate.errorbar(R, rate, yerr=err, marker=marker, mfc="none", capsize=3, label=label)
        timed = [(c.R, c.mean_time) for c in rows if c.mean_time is not None]
        if timed:
            line, = ax_time.plot(*zip(*timed), marker=marker, mfc="none", label=f"{label}: first entry")
            settled = [(c.R, c.mean_settle_time) for c in rows if getattr(c, "mean_settle_time", None) is not None]
            if settled:
                ax_time.plot(*zip(*settled), marker=marker, mfc="none", ls="--", color=line.get_color(),
                             alpha=0.6, label=f"{label}: settled")
    for ax in (ax_rate, ax_time):
        ax.set_xscale("log")
        ax.set_xlabel("torque cost R")
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best", framealpha=0.8)
    ax_rate.set_ylabel("success rate")
    ax_rate.set_ylim(-0.05, 1.05)
    ax_rate.set_title("(a) success rate (Wilson 95 %)")
    ax_time.set_ylabel("mean time [s]")
    ax_time.set_title("(b) mean time to goal: first entry, settled (dashed)")
    fig.tight_layout()
    return fig
