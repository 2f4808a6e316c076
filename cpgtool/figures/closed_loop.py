"""Figures of a closed-loop run: tracking error and torque against the limits for any robot,
and those its robot kind adds (for a walker: :mod:`cpgtool.walking.figures.closed_loop_figures`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cpgtool.closed_loop.result import ClosedLoopResult
from cpgtool.figures.style import new_figure, save_figure, wrapped
from cpgtool.library.robot_kinds import kind_hook

#: at most this many points per line (the 1 kHz record is thinned evenly for drawing)
MAX_POINTS = 6000


def thin_rows(n: int) -> np.ndarray:
    return np.arange(0, n, max(1, int(np.ceil(n / MAX_POINTS))))


def _ratio_floor(peaks: np.ndarray) -> float:
    """The bottom of the log axis of |torque| / limit: below the smallest joint's peak, so
    that a joint that hardly works is a line of its own, not one of several at zero."""
    positive = peaks[peaks > 0]
    return float(np.clip(0.3 * positive.min(), 1e-6, 1e-2)) if positive.size else 1e-3


def switch_marks(ax, res: ClosedLoopResult) -> None:
    """Switch lines and the failure time, each labelled once (for the legend)."""
    t = res.rollout.t
    label: str | None = "switch"
    for seg in res.run.trajectory.segments[1:]:
        if t.size and t[0] <= seg.start <= t[-1]:
            ax.axvline(seg.start, color="tab:blue", lw=0.5, alpha=0.6, label=label)
            label = None
    if res.rollout.failure_time is not None:
        ax.axvline(res.rollout.failure_time, color="tab:red", lw=1.2, ls="--", label="failure")


def tracking_figure(res: ClosedLoopResult, stem) -> list[Path]:
    """Tracking error and |torque| / limit per joint against time."""
    t = res.rollout.t
    k = thin_rows(t.size)
    floating = "base_x_m" in res.table  # a floating base (a walker): its x against the reference
    fig, axes = new_figure(
        3 if floating else 2, 1, figsize=(10, 7.0 if floating else 5.2), sharex=True
    )
    for ax in axes:
        switch_marks(ax, res)
    if not floating:
        flange = 1e3 * res.extras["flange"][k]
        shown = np.where(flange > 0, flange, np.nan)  # log axis: an exact 0 (the start) left out
        axes[0].plot(t[k], shown, color="k", label="flange error")
        axes[0].axhline(
            1e3 * res.settings.max_flange_error,
            color="tab:red",
            lw=0.8,
            ls=":",
            label="limit of the verdict",
        )
        axes[0].set_ylabel("flange error (mm)")
        axes[0].set_yscale("log")
    else:
        err = res.table[[c for c in res.table.columns if c.endswith("_error_rad")]].to_numpy()
        axes[0].plot(t[k], np.abs(err[k]).max(axis=1), color="k", label="max joint error")
        axes[0].set_ylabel("max |joint error| (rad)")
        dx = res.table["base_x_m"].to_numpy() - res.table["ref_base_x_m"].to_numpy()
        axes[1].plot(t[k], 1e3 * dx[k], color="tab:green", lw=0.9, label="hip x - reference")
        axes[1].set_ylabel("hip x - reference (mm)")
    ratio = res.extras["ratio"]
    peaks = ratio.max(axis=0) if ratio.shape[0] else np.zeros(ratio.shape[1])
    floor = _ratio_floor(peaks)
    for j, name in enumerate(res.extras["names"]):
        axes[-1].plot(
            t[k],
            np.maximum(ratio[k, j], floor),
            lw=0.8,
            label=f"{name} (peak {100 * peaks[j]:.2g} %)",
        )
    axes[-1].axhline(1.0, color="tab:red", lw=0.8, ls=":", label="torque limit")
    axes[-1].set_yscale("log")
    axes[-1].set_ylim(floor, 2.0)
    axes[-1].set_ylabel(f"|torque| / limit\n(log, floored at {floor:.0e})")
    for ax in axes:  # outside the axes: nothing drawn is hidden behind a legend
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(wrapped(res.verdict, fig, 7), fontsize=7)
    fig.tight_layout()
    return save_figure(fig, stem)


def closed_loop_figures(res: ClosedLoopResult, out: str | Path) -> list[Path]:
    """The tracking figure, and the figures the library's robot kind adds (its
    ``closed_loop_figures`` hook: for a walker balance and snapshots)."""
    out = Path(out)
    paths = tracking_figure(res, out / "fig_closed_loop_tracking")
    own = kind_hook(res.run.schedule.library.kind, "closed_loop_figures")
    return paths + (own(res, out) if own is not None else [])
