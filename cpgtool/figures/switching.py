"""The same switch made instantaneously and blended, side by side: acceleration, jerk and the
panels a robot kind adds (for a walking robot, the zero moment point's margin and the peak
joint torque: its ``switching_panels`` hook)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from cpgtool.figures.style import new_figure, save_figure, wrapped
from cpgtool.runs.simulation import SimulationResult

#: a robot kind's panels of a run: (y label, one value per output sample, a line at zero)
Panels = Callable[[SimulationResult], list[tuple[str, np.ndarray, bool]]]


def _window(result: SimulationResult, t0: float, t1: float) -> np.ndarray:
    return np.flatnonzero((result.t >= t0) & (result.t <= t1))


def switching_figure(
    instant: SimulationResult,
    smooth: SimulationResult,
    segment: int,
    stem: str | Path,
    panels: Panels | None = None,
) -> list[Path]:
    """Around the switch into ``segment`` of both runs (the same schedule with blend 0 and
    with blends, or through a transition step: its window is marked): max_j |yddot_j|,
    max_j |jerk_j| (finite differences of the output grid), and the ``panels`` of each run
    (for the biped the zero moment point's margin, eq. 21, and max_j |torque_j|)."""
    seg = smooth.trajectory.segments[segment]
    window = seg.motion.transition
    end = seg.start + window.window if window is not None else seg.blend_end
    t0, t1 = seg.start - 1.0, end + 2.0
    smooth_label = (
        f"transition step {window.window:g} s" if window is not None else f"blend {seg.blend:g} s"
    )
    runs = (
        ("instantaneous", instant, dict(color="tab:red", lw=0.9)),
        (smooth_label, smooth, dict(color="k", lw=1.1)),
    )
    extra = [panels(result) if panels else [] for _, result, _ in runs]
    rows = 2 + len(extra[0])
    fig, axes = new_figure(rows, 1, figsize=(8, 2.1 * rows + 0.6), sharex=True)
    for (label, result, style), added in zip(runs, extra, strict=True):
        k = _window(result, t0, t1)
        t = result.t[k]
        acc = result.trajectory.yddot[k]
        axes[0].plot(t, np.abs(acc).max(axis=1), label=label, **style)
        jerk = np.abs(np.diff(acc, axis=0)) / np.diff(t)[:, None]
        axes[1].plot(t[1:], jerk.max(axis=1), **style)
        for ax, (_, values, _) in zip(axes[2:], added, strict=True):
            ax.plot(t, values[k], **style)
    limits = [
        r.schedule.gains.a_max for r in (instant, smooth) if r.schedule.gains.a_max is not None
    ]
    if limits:  # the bounded-acceleration model: its limit (the smallest joint's)
        axes[0].axhline(float(np.min(limits[0])), color="tab:green", lw=0.8, ls="--", label="a_max")
    axes[0].set_ylabel("max |yddot| (rad/s^2)")
    axes[1].set_ylabel("max |jerk| (rad/s^3)")
    axes[1].set_yscale("symlog", linthresh=1.0)
    for ax, (ylabel, _, zero_line) in zip(axes[2:], extra[0], strict=True):
        if zero_line:
            ax.axhline(0, color="tab:red", lw=0.6, ls=":")
        ax.set_ylabel(ylabel)
    for ax in axes:
        ax.axvline(seg.start, color="tab:blue", lw=0.6)
        if end > seg.start:
            ax.axvline(end, color="tab:blue", lw=0.6, ls="--")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    if window is not None:
        title = (
            f"change from {window.source} to {window.target} at {seg.start:g} s: "
            "instantaneous and through a transition step"
        )
    else:
        title = f"switch into {seg.motion.name} at {seg.start:g} s: instantaneous and blended"
    fig.suptitle(wrapped(title, fig, 12))
    fig.tight_layout()
    return save_figure(fig, stem)
