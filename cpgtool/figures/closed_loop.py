"""Figures of a closed-loop run: tracking error and torque against the limits for any robot;
for a walker also the centre of pressure against the support polygon, hip height and torso
pitch, and snapshots of the simulated robot beside its reference."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from cpgtool.closed_loop.result import ClosedLoopResult
from cpgtool.figures.style import new_figure, save_figure, scale_bar, wrapped
from cpgtool.robots.biped_model import GEOMETRY, biped_model

#: at most this many points per line (the 1 kHz record is thinned evenly for drawing)
MAX_POINTS = 6000


def _thin(n: int) -> np.ndarray:
    return np.arange(0, n, max(1, int(np.ceil(n / MAX_POINTS))))


def _ratio_floor(peaks: np.ndarray) -> float:
    """The bottom of the log axis of |torque| / limit: below the smallest joint's peak, so
    that a joint that hardly works is a line of its own, not one of several at zero."""
    positive = peaks[peaks > 0]
    return float(np.clip(0.3 * positive.min(), 1e-6, 1e-2)) if positive.size else 1e-3


def _marks(ax, res: ClosedLoopResult) -> None:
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
    k = _thin(t.size)
    walker = res.kind != "arm"
    fig, axes = new_figure(3 if walker else 2, 1, figsize=(10, 7.0 if walker else 5.2), sharex=True)
    for ax in axes:
        _marks(ax, res)
    if not walker:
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


def balance_figure(res: ClosedLoopResult, stem) -> list[Path]:
    """The centre of pressure in the support polygon of the feet that are down (both drawn
    relative to the hip), the hip height and the torso pitch against the reference's."""
    tab, t = res.table, res.rollout.t
    k = _thin(t.size)
    hip = tab["base_x_m"].to_numpy()
    fig, axes = new_figure(3, 1, figsize=(10, 7), sharex=True)
    rear = tab["support_rear_m"].to_numpy() - hip
    front = tab["support_front_m"].to_numpy() - hip
    axes[0].fill_between(
        t[k],
        rear[k],
        front[k],
        color="tab:green",
        alpha=0.3,
        lw=0,
        label="support polygon (feet down)",
    )
    axes[0].plot(
        t[k], tab["cop_x_m"].to_numpy()[k] - hip[k], color="k", lw=0.7, label="centre of pressure"
    )
    axes[0].set_ylabel("x - hip x (m)")
    for ax, col, label in (
        (axes[1], "base_z_m", "hip height (m)"),
        (axes[2], "base_pitch_rad", "torso pitch (rad)"),
    ):
        ax.plot(t[k], tab[col].to_numpy()[k], color="k", lw=0.9, label="MuJoCo")
        ax.plot(
            t[k],
            tab[f"ref_{col}"].to_numpy()[k],
            color="tab:orange",
            lw=0.9,
            ls="--",
            label="reference",
        )
        ax.set_ylabel(label)
    for ax in axes:
        _marks(ax, res)
    for ax in axes:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)
    axes[2].set_xlabel("t (s)")
    fig.suptitle(wrapped(res.verdict, fig, 7), fontsize=7)
    fig.tight_layout()
    return save_figure(fig, stem)


def _stick(q: np.ndarray) -> dict[str, np.ndarray]:
    """(x, z) of the biped's joints and sole points at URDF configuration q."""
    bm = biped_model()
    model, data = bm.model, bm.model.createData()
    pin.framesForwardKinematics(model, data, q)
    out = {
        n: data.oMf[model.getFrameId(n)].translation[[0, 2]].copy()
        for n in ("hip1", "knee1", "ankle1", "heel1", "toe1", "knee2", "ankle2", "heel2", "toe2")
    }
    R = data.oMi[model.getJointId("root_pitch")].rotation
    out["head"] = out["hip1"] + (R @ np.array([0, 0, GEOMETRY.torso]))[[0, 2]]
    return out


def snapshots_figure(res: ClosedLoopResult, stem, snapshots: int = 16) -> list[Path]:
    """The simulated robot (solid) over its reference (dashed grey) at evenly spaced times."""
    t, q_sim = res.rollout.t, res.rollout.qpos
    ref = res.extras["reference"]
    rows_ref = res.rollout.rows
    cols = 8
    nrows = int(np.ceil(snapshots / cols))
    fig, axes = new_figure(nrows, cols, figsize=(2.0 * cols, 3.0 * nrows), squeeze=False)
    picks = np.linspace(0, t.size - 1, snapshots if t.size else 0).round().astype(int)
    for ax, k in zip(axes.ravel(), picks, strict=False):
        for q, style in ((ref[rows_ref[k]], dict(color="0.6", lw=1.0, ls="--")), (q_sim[k], None)):
            fr = _stick(q)
            for leg, color in (("1", "tab:red"), ("2", "tab:blue")):
                pts = np.array(
                    [
                        fr[f"toe{leg}"],
                        fr[f"heel{leg}"],
                        fr[f"ankle{leg}"],
                        fr[f"knee{leg}"],
                        fr["hip1"],
                    ]
                )
                ax.plot(pts[:, 0], pts[:, 1], **(style or dict(color=color, lw=1.5)))
            ax.plot(
                [fr["hip1"][0], fr["head"][0]],
                [fr["hip1"][1], fr["head"][1]],
                **(style or dict(color="k", lw=2.5)),
            )
        hip = q_sim[k, 0]
        # wide enough for both robots' feet (the plant's and the reference's)
        feet = [
            _stick(q)[f"{p}{leg}"][0]
            for q in (q_sim[k], ref[rows_ref[k]])
            for p in ("toe", "heel")
            for leg in "12"
        ]
        half = max(0.8, *(abs(x - hip) + 0.08 for x in feet))
        ax.axhline(0, color="0.5", lw=0.8)
        ax.set_xlim(hip - half, hip + half)
        ax.set_ylim(-0.1, 1.9)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        scale_bar(ax, hip - half + 0.05, 1.7)
        ax.set_title(f"t = {t[k]:.1f} s\n{res.table['motion'].iloc[k]}", fontsize=6)
    for ax in axes.ravel()[len(picks) :]:
        ax.set_visible(False)
    fig.suptitle("closed loop in MuJoCo (leg 1 red, leg 2 blue) over the reference (grey dashed)")
    fig.tight_layout()
    return save_figure(fig, stem)


def closed_loop_figures(res: ClosedLoopResult, out: str | Path) -> list[Path]:
    out = Path(out)
    paths = tracking_figure(res, out / "fig_closed_loop_tracking")
    if res.kind == "walker":
        paths += balance_figure(res, out / "fig_closed_loop_balance")
        paths += snapshots_figure(res, out / "fig_closed_loop_snapshots")
    return paths
