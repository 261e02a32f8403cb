"""Figures in the paper's style, drawn with matplotlib's Agg backend (no display needed)."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _png(fig) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    return buffer.getvalue()


def plot_fig8(cells) -> bytes:
    """Fig. 8: (a) success rate with Wilson 95 % intervals and (b) mean time to goal, against R.

    ○ with imitation, □ without, as in the paper. Returns the PNG's bytes.
    """
    fig, (ax_rate, ax_time) = plt.subplots(1, 2, figsize=(10, 4))
    for imitation, marker, label in ((True, "o", "with imitation"), (False, "s", "without imitation")):
        rows = sorted((c for c in cells if c.imitation == imitation), key=lambda c: c.R)
        R = [c.R for c in rows]
        rate = [c.success_rate for c in rows]
        err = [[c.success_rate - c.ci_low for c in rows], [c.ci_high - c.success_rate for c in rows]]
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
    return _png(fig)
