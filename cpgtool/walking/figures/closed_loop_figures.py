"""A walker's closed-loop figures: the centre of pressure against the support polygon, hip
height and torso pitch, and snapshots of the simulated robot beside its reference (the
tracking figure is every robot's: :mod:`cpgtool.figures.closed_loop`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from cpgtool.closed_loop.result import ClosedLoopResult
from cpgtool.figures.closed_loop import switch_marks, thin_rows
from cpgtool.figures.style import new_figure, save_figure, scale_bar, wrapped
from cpgtool.walking.model import GEOMETRY, biped_model


def balance_figure(res: ClosedLoopResult, stem) -> list[Path]:
    """The centre of pressure in the support polygon of the feet that are down (both drawn
    relative to the hip), the hip height and the torso pitch against the reference's."""
    tab, t = res.table, res.rollout.t
    k = thin_rows(t.size)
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
        switch_marks(ax, res)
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


def walker_figures(res: ClosedLoopResult, out: str | Path) -> list[Path]:
    """The balance figure and the snapshots of a walker's closed-loop run."""
    out = Path(out)
    return balance_figure(res, out / "fig_closed_loop_balance") + snapshots_figure(
        res, out / "fig_closed_loop_snapshots"
    )
