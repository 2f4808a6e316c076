"""Figures of the biped walking run: Figs. 11 to 15 of the paper, plus the ZMP table."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from cpgtool.figures.style import new_figure, save_figure, scale_bar, wrapped
from cpgtool.runs.simulation import TRANSITION_TAIL, SimulationResult, transition_rows
from cpgtool.walking.model import GEOMETRY
from cpgtool.walking.walks.walking_view import WalkingView, walking_view

LABELS = ("theta1", "theta2", "theta3", "theta4", "theta5", "theta0")


def _switches(ax, result):
    """A vertical line at every switch (labelled once, for the legend)."""
    for i, seg in enumerate(result.trajectory.segments[1:]):
        ax.axvline(seg.start, color="tab:blue", lw=0.8, label="switch" if i == 0 else None)


def coordinates_figure(result: SimulationResult, stem):
    """Fig. 11: the six coordinates against time (deg), bounds dotted."""
    lim = result.schedule.library.limits
    fig, axes = new_figure(6, 1, figsize=(9, 11), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(result.t, np.degrees(result.y[:, j]), color="k", lw=0.9)
        ax.plot(result.t, np.degrees(result.desired[:, j]), color="tab:green", lw=0.6, ls="--")
        ax.axhline(np.degrees(lim.lower[j]), color="tab:red", ls=":")
        ax.axhline(np.degrees(lim.upper[j]), color="tab:red", ls=":")
        ax.set_ylabel(f"{LABELS[j]} (deg)")
        _switches(ax, result)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Fig. 11: biped coordinates (CPG output black, desired green dashed)")
    fig.tight_layout()
    return save_figure(fig, stem)


def phase_portraits_figure(result: SimulationResult, stem):
    """Fig. 12: theta1 and theta0 phase portraits per interval, previous and new orbits."""
    segs = result.trajectory.segments
    fig, axes = new_figure(2, len(segs), figsize=(2.6 * len(segs), 5.4), squeeze=False)
    for i, seg in enumerate(segs):
        idx = result.trajectory.segment == i
        for row, j in enumerate((0, 5)):
            ax = axes[row, i]
            for motion, period, style, label in (
                (
                    segs[i - 1].motion if i else None,
                    segs[i - 1].period if i else None,
                    dict(color="tab:blue", ls="--"),
                    "previous",
                ),
                (seg.motion, seg.period, dict(color="tab:green", ls=":", lw=1.6), "new"),
            ):
                if motion is None:
                    continue
                if motion.is_constant:
                    ax.plot(np.degrees(motion.a0[j]), 0, "o", color=style["color"], ms=4)
                    continue
                f, df, _ = motion.evaluate(motion.phase_grid(400, period), period)
                ax.plot(np.degrees(f[:, j]), np.degrees(df[:, j]), label=label, **style)
            ax.plot(
                np.degrees(result.y[idx, j]), np.degrees(result.ydot[idx, j]), color="k", lw=0.7
            )
            ax.set_xlabel(f"{LABELS[j]} (deg)", fontsize=7)
            ax.set_ylabel(f"d{LABELS[j]}/dt (deg/s)", fontsize=7)
            if row == 0:
                end = segs[i + 1].start if i + 1 < len(segs) else result.schedule.duration
                ax.set_title(
                    f"({chr(97 + i)}) {seg.motion.name}\nt = ({seg.start:g}, {end:g})", fontsize=7
                )
    handles, labels = axes[0, 1 if len(segs) > 1 else 0].get_legend_handles_labels()
    height = fig.get_figheight()
    fig.legend(
        handles,
        labels,
        fontsize=7,
        loc="upper center",
        ncol=2,
        frameon=False,
        bbox_to_anchor=(0.5, 1 - 0.35 / height),
    )
    fig.suptitle(
        wrapped("Fig. 12: phase portraits (CPG black, previous orbit dashed, new dotted)", fig, 12),
        y=1 - 0.05 / height,
        va="top",
    )
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.6 / height))
    return save_figure(fig, stem)


def phase_offset_figure(result: SimulationResult, stem):
    """Fig. 13: phi - t."""
    fig, ax = new_figure(figsize=(8, 3))
    ax.plot(result.t, result.phi - result.t, color="k")
    _switches(ax, result)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("phi - t (s)")
    ax.set_title("Fig. 13: phase offset phi - t")
    fig.tight_layout()
    return save_figure(fig, stem)


def stick_figures(result: SimulationResult, view: WalkingView, stem, snapshots: int = 16):
    """Fig. 14: stick-figure snapshots across the schedule, each with its support polygon and
    zero moment point, centred on the hip."""
    t = result.t
    times = np.linspace(t[0], t[-1], snapshots)
    cols = 8
    rows = int(np.ceil(snapshots / cols))
    fig, axes = new_figure(rows, cols, figsize=(2.0 * cols, 3.0 * rows), squeeze=False)
    fr = view.frames
    for ax, ts in zip(axes.ravel(), times, strict=False):
        k = int(np.argmin(np.abs(t - ts)))
        hip = fr["hip1"][k]
        # wide enough for both feet and the support polygon of the longest steps
        reach = [fr[f"{p}{leg}"][k][0] for p in ("toe", "heel") for leg in "12"]
        half = max(0.8, *(abs(x - hip[0]) + 0.08 for x in [*reach, view.rear[k], view.front[k]]))
        head = hip + GEOMETRY.torso * np.array([np.cos(result.y[k, 5]), np.sin(result.y[k, 5])])
        for leg, color in (("1", "tab:red"), ("2", "tab:blue")):
            pts = np.array(
                [
                    fr[f"toe{leg}"][k],
                    fr[f"heel{leg}"][k],
                    fr[f"ankle{leg}"][k],
                    fr[f"knee{leg}"][k],
                    hip,
                ]
            )
            ax.plot(pts[:, 0], pts[:, 1], color=color, lw=1.5)
            ax.plot(*fr[f"ankle{leg}"][k], "o", color=color, ms=2)
        ax.plot([hip[0], head[0]], [hip[1], head[1]], color="k", lw=2.5)
        ax.axhline(0, color="0.5", lw=0.8)
        ax.plot([view.rear[k], view.front[k]], [-0.03, -0.03], color="tab:green", lw=3)
        ax.plot(view.zmp[k], -0.03, "v", color="k" if view.margin[k] >= 0 else "tab:red", ms=5)
        ax.set_xlim(hip[0] - half, hip[0] + half)
        ax.set_ylim(-0.1, 1.9)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        scale_bar(ax, hip[0] - half + 0.05, 1.7)
        ax.set_title(f"t = {t[k]:.1f} s\n{result.trajectory.motion_names[k]}", fontsize=6)
    for ax in axes.ravel()[snapshots:]:
        ax.set_visible(False)
    fig.suptitle("Fig. 14: snapshots (leg 1 red, leg 2 blue; support polygon green, ZMP triangle)")
    fig.tight_layout()
    return save_figure(fig, stem)


def zmp_figure(result: SimulationResult, view: WalkingView, stem):
    """Fig. 15: zmp_x against time with the support polygon, relative to the stance ankle."""
    fig, axes = new_figure(
        2, 1, figsize=(10, 5.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    x0 = view.stance_x
    ax = axes[0]
    ax.plot(result.t, view.rear - x0, color="tab:green", lw=0.9, label="support polygon")
    ax.plot(result.t, view.front - x0, color="tab:green", lw=0.9)
    low, high = -1.2, 0.4  # m: the axes, and what zmp_x is clipped to (its label says so)
    ax.plot(
        result.t,
        np.clip(view.zmp - x0, low, high),
        color="k",
        lw=0.8,
        label="zmp_x (eq. 21), clipped to the axes",
    )
    ax.set_ylim(low, high)
    ax.set_ylabel("x - stance ankle x (m)")
    _switches(ax, result)
    ax.legend(fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=2, frameon=False)
    axes[1].plot(
        result.t,
        np.clip(view.margin, -0.2, 0.4) * 100,
        color="k",
        lw=0.8,
        label="distance of the ZMP inside the polygon (clipped to -20, 40 cm)",
    )
    axes[1].axhline(0, color="tab:red", lw=1.2, ls="--", zorder=3, label="the polygon's edge")
    axes[1].set_ylim(-22, 42)
    axes[1].set_ylabel("margin (cm)")
    axes[1].set_xlabel("t (s)")
    _switches(axes[1], result)
    axes[1].legend(fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=2, frameon=False)
    fig.suptitle("Fig. 15: zero moment point and support polygon")
    fig.tight_layout()
    return save_figure(fig, stem)


def zmp_table(result: SimulationResult, view: WalkingView) -> pd.DataFrame:
    """Per segment: the smallest ZMP margin, where, and the time spent outside; inside the
    segment's blend, and from a second after the switch (after the blend)."""
    rows = []
    tr = result.trajectory
    dt = np.diff(tr.t).mean() if tr.t.size > 1 else 0.0
    for i, seg in enumerate(tr.segments):
        idx = np.flatnonzero(tr.segment == i)
        if idx.size == 0:
            continue
        m = view.margin[idx]
        k = int(np.argmin(m))
        outside = [
            iv
            for iv in view.outside_intervals()
            if iv[0] >= tr.t[idx[0]] and iv[0] <= tr.t[idx[-1]]
        ]
        rows.append(
            {
                "start": seg.start,
                "motion": seg.motion.name,
                "min_margin_m": float(m.min()),
                "min_margin_time_s": float(tr.t[idx[k]]),
                "time_outside_s": float((m < 0).sum() * dt),
                "intervals_outside": "; ".join(f"{a:.3f}-{b:.3f}" for a, b in outside),
                "min_margin_after_first_second_m": _min_after(m, tr.t[idx], seg.start + 1.0),
                "blend_s": seg.blend,
                "min_margin_in_blend_m": float(m[tr.t[idx] < seg.blend_end].min())
                if seg.blend > 0 and np.any(tr.t[idx] < seg.blend_end)
                else np.nan,
                "min_margin_after_blend_and_one_second_m": _min_after(
                    m, tr.t[idx], seg.blend_end + 1.0
                ),
                **_transition(view, tr, idx, i),
            }
        )
    return pd.DataFrame(rows)


def _transition(view: WalkingView, tr, idx: np.ndarray, i: int) -> dict:
    """The switch into segment i: ZMP margins (eq. 21 and full inertia), peak joint torque
    (RNEA) against the segment's steady peak, the lowest sole point and how far a foot that
    should stand slides."""
    seg = tr.segments[i]
    end = tr.segments[i + 1].start if i + 1 < len(tr.segments) else tr.t[-1]
    window = transition_rows(tr.t, idx, seg, end)[1 if idx[0] > 0 else 0 :]
    steady = idx[tr.t[idx] > seg.blend_end + TRANSITION_TAIL]
    tau_w = np.abs(view.torques(window)).max()
    tau_s = np.abs(view.torques(steady[::4])).max() if steady.size else np.nan
    return {
        "transition_min_margin_m": float(view.margin[window].min()),
        "transition_min_full_margin_m": float(view.full_margin[window].min()),
        "transition_peak_torque_Nm": float(tau_w),
        "steady_peak_torque_Nm": float(tau_s),
        "transition_lowest_sole_point_m": float(view.lowest_sole_point()[window].min()),
        "transition_foot_slide_m": view.other_foot_slide(window),
    }


def _min_after(margin: np.ndarray, t: np.ndarray, t0: float) -> float:
    later = t >= t0
    return float(margin[later].min()) if np.any(later) else np.nan


def biped_figures(result: SimulationResult, out: Path, progress) -> list[Path]:
    from cpgtool.files.tables import write_table

    view = walking_view(result)
    paths = []
    progress("figure 11: coordinates")
    paths += coordinates_figure(result, out / "fig11_coordinates")
    progress("figure 12: phase portraits")
    paths += phase_portraits_figure(result, out / "fig12_phase_portraits")
    progress("figure 13: phi - t")
    paths += phase_offset_figure(result, out / "fig13_phase_offset")
    progress("figure 14: snapshots")
    paths += stick_figures(result, view, out / "fig14_snapshots")
    progress("figure 15: zero moment point")
    paths += zmp_figure(result, view, out / "fig15_zmp")
    paths.append(write_table(zmp_table(result, view), out / "zmp_margins.csv"))
    return paths
