"""Figures in the paper's style, drawn with matplotlib's Agg backend (no display needed).

Each ``figure_*`` function returns a matplotlib ``Figure``; :func:`save_figure` writes one as PNG
atomically. The markers of the dominant module are the paper's: × module 1, □ 2, + 3, ○ 4.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
from matplotlib.figure import Figure  # noqa: E402

from .acrobot import PAPER_ACROBOT  # noqa: E402
from .files import atomic_write  # noqa: E402
from .symbols import dominant_modules  # noqa: E402
from .visualization import MODULE_MARKERS, module_color  # noqa: E402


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


def plot_phase(ax, x, lam, *, every: int = 4, title: str = "") -> None:
    """θ1–θ2 trajectory marked by the dominant module (Figs. 6–7, left column).

    For a one-joint plant (x = (θ, θ̇)) the phase portrait θ–θ̇ instead.
    """
    dominant = dominant_modules(lam)
    one_joint = x.shape[1] == 2
    th1 = _wrap_from(x[:, 0], -np.pi / 2)
    th2 = x[:, 1] if one_joint else _wrap_from(x[:, 1], -np.pi / 2)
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
        ax.set_xlabel("θ [rad]")
        ax.set_ylabel("θ̇ [rad/s]")
    else:
        ax.set_yticks(ticks, labels)
        ax.set_ylim(-np.pi / 2, 3 * np.pi / 2)
        ax.set_xlabel("θ1 [rad]")
        ax.set_ylabel("θ2 [rad]")
    ax.set_title(title or "trajectory, marked by the dominant module")
    ax.legend(loc="upper right", fontsize=7, markerscale=1.2)


def plot_responsibility(ax, t, lam, *, title: str = "", prior=None) -> None:
    """λ_i(t) (Figs. 6–7, right column); ``prior`` adds λ̂ dashed."""
    for i in range(lam.shape[1]):
        ax.plot(t, lam[:, i], color=module_color(i + 1), lw=1.0, label=f"λ{i + 1}")
        if prior is not None:
            ax.plot(t[: len(prior)], prior[: len(t), i], color=module_color(i + 1), lw=0.8, ls="--")
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("responsibility λ")
    ax.set_title(title or "responsibility signal" + (" (dashed: prior λ̂)" if prior is not None else ""))
    ax.legend(loc="center right", fontsize=7)


def tip_height(x, params=PAPER_ACROBOT, pendulum_length: float = 0.5) -> np.ndarray:
    """Height of the tip above the pivot [m]: link 2's for the acrobot (−2 hanging, +2 upright), the
    bob's for a one-joint pendulum (x = (θ, θ̇))."""
    if x.shape[1] == 2:
        return -pendulum_length * np.cos(x[:, 0])
    return -params.l1 * np.cos(x[:, 0]) - params.l2 * np.cos(x[:, 0] + x[:, 1])


def plot_tip_and_torque(ax_tip, ax_u, t, x, u) -> None:
    """Tip height and commanded torque over time."""
    height = tip_height(x)
    top = 0.5 if x.shape[1] == 2 else 2.0
    ax_tip.plot(t, height, color="k", lw=1.0)
    ax_tip.axhline(top, color="grey", ls=":", lw=0.8)
    ax_tip.set_xlabel("t [s]")
    ax_tip.set_ylabel("tip height [m]")
    ax_tip.set_title(f"tip height ({top:g} m = upright)")
    ax_u.plot(t, u, color="tab:red", lw=0.8)
    ax_u.set_xlabel("t [s]")
    ax_u.set_ylabel("torque u [N·m]")
    ax_u.set_title(f"torque (peak {np.max(np.abs(u)):.0f} N·m)" if len(u) else "torque")


def figure_swingup(result, *, title: str = "", prior=None) -> Figure:
    """A swing-up: Fig. 6-style panel above, tip height and torque below."""
    fig = Figure(figsize=(11, 8))
    (a, b), (c, d) = fig.subplots(2, 2)
    plot_phase(a, result.x, result.lam)
    plot_responsibility(b, result.t, result.lam, prior=prior)
    plot_tip_and_torque(c, d, result.t, result.x, result.u)
    if result.success:  # show the swing-up, not the long balance after it
        end = min(result.t[-1], result.time_to_goal + 5.0)
        for ax in (b, c, d):
            ax.set_xlim(0.0, end)
    outcome = f"goal at {result.time_to_goal:.2f} s" if result.success else "goal not reached"
    fig.suptitle(title or f"MOSAIC swing-up of the {result.config.plant}, R = {result.config.R:g}: {outcome}; "
                          f"symbols {result.symbols}")
    fig.tight_layout()
    return fig


def figure_observation(teacher, observation) -> Figure:
    """An observation: the teacher's trajectory marked by λ_obs, and λ_obs beside the teacher's own λ."""
    fig = Figure(figsize=(11, 4.2))
    a, b = fig.subplots(1, 2)
    n = len(observation.t)
    plot_phase(a, teacher.x[:n], observation.lam, title="teacher's trajectory, marked by λ_obs")
    plot_responsibility(b, observation.t, observation.lam, title="λ_obs (dashed: the teacher's own λ)",
                        prior=teacher.lam)
    fig.suptitle(f"Observed with R = {observation.config.R:g}: symbols {observation.symbols}"
                 + (f", agreement {100 * observation.agreement:.1f} %" if observation.agreement is not None else ""))
    fig.tight_layout()
    return fig


def figure_imitation(imitation) -> Figure:
    """An imitation (Fig. 7): the learner's swing-up with its prior λ̂ = λ_obs dashed."""
    run = imitation.swingup
    outcome = f"goal at {run.time_to_goal:.2f} s" if run.success else "goal not reached"
    return figure_swingup(
        run, prior=imitation.observation.lam,
        title=f"Imitation, R = {run.config.R:g} from θ1 = {run.config.initial_state[0]:.3f}: {outcome}; "
              f"symbols {run.symbols} (teacher {imitation.teacher_symbols}, recognized "
              f"{imitation.recognized_symbols})",
    )


def figure_fig8(cells) -> Figure:
    """Fig. 8: (a) success rate with Wilson 95 % intervals and (b) mean time to goal, against R.

    ○ with imitation, □ without, as in the paper.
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
            ax_time.plot(*zip(*timed), marker=marker, mfc="none", label=label)
    for ax in (ax_rate, ax_time):
        ax.set_xscale("log")
        ax.set_xlabel("torque cost R")
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
    ax_rate.set_ylabel("success rate")
    ax_rate.set_ylim(-0.05, 1.05)
    ax_rate.set_title("(a) success rate (Wilson 95 %)")
    ax_time.set_ylabel("mean time to goal [s]")
    ax_time.set_title("(b) time to goal of the successes")
    fig.tight_layout()
    return fig
