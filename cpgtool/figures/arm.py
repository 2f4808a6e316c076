"""Figures of a run on an arm: joints against time (the paper's Fig. 7 for the iiwa) and the path
of the library's task frame, from pinocchio along the CPG output, one panel per schedule
interval (Fig. 8). The frame and the robot come from the library's metadata."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from cpgtool.figures.style import new_figure, save_figure, wrapped
from cpgtool.runs.simulation import SimulationResult


def joints_figure(result: SimulationResult, stem):
    """Fig. 7: joint positions and velocities (deg, deg/s; m, m/s for a prismatic joint)
    with the limits."""
    lim = result.schedule.library.limits
    n = lim.n
    fig, axes = new_figure(n, 2, figsize=(10, 1.5 * n + 1), sharex=True)
    t = result.t
    for j in range(n):
        ax_p, ax_v = axes[j, 0], axes[j, 1]
        scale = 1.0 if lim.prismatic[j] else 180.0 / np.pi  # deg, or m for a prismatic joint
        ax_p.plot(t, scale * result.y[:, j], color="k", label="CPG output")
        ax_p.plot(
            t,
            scale * result.desired[:, j],
            color="tab:green",
            ls="--",
            lw=0.8,
            label="desired f(phi)",
        )
        ax_p.axhline(scale * lim.lower[j], color="tab:red", ls=":")
        ax_p.axhline(scale * lim.upper[j], color="tab:red", ls=":")
        ax_v.plot(t, scale * result.ydot[:, j], color="k")
        ax_v.axhline(scale * lim.velocity[j], color="tab:red", ls=":")
        ax_v.axhline(-scale * lim.velocity[j], color="tab:red", ls=":")
        ax_p.set_ylabel(f"{lim.names[j]} ({lim.unit(j)})")
        ax_v.set_ylabel(f"{lim.names[j]} ({lim.unit(j, rate=True)})")
        for seg in result.trajectory.segments[1:]:
            ax_p.axvline(seg.start, color="tab:blue", lw=0.8)
            ax_v.axvline(seg.start, color="tab:blue", lw=0.8)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    axes[-1, 1].set_xlabel("t (s)")
    fig.suptitle("Fig. 7: joint positions and velocities; limits dotted, switches in blue")
    fig.tight_layout()
    return save_figure(fig, stem)


def flange_positions(model: pin.Model, frame: str, q: np.ndarray) -> np.ndarray:
    data = model.createData()
    fid = model.getFrameId(frame)
    out = np.empty((q.shape[0], 3))
    for k, qk in enumerate(q):
        pin.framesForwardKinematics(model, data, qk)
        out[k] = data.oMf[fid].translation
    return out


def task_frame_figure(result: SimulationResult, stem, frame: str):
    """Fig. 8: the path of ``frame`` in Cartesian space per interval, with the previous and new
    desired paths."""
    lib = result.schedule.library
    model = lib.robot_model()
    segs = result.trajectory.segments
    path = flange_positions(model, frame, result.y)

    def desired_path(seg):
        if seg.motion.is_constant:
            q = seg.motion.a0[None, :]
        else:
            q, _, _ = seg.motion.evaluate(seg.motion.phase_grid(400))
        return flange_positions(model, frame, q)

    everything = np.vstack([path] + [desired_path(s) for s in segs])
    centre = 0.5 * (everything.min(axis=0) + everything.max(axis=0))
    half = 50 * np.ptp(everything, axis=0).max() + 2.0  # cm
    with_axes = len(segs)
    fig = new_figure(1, 1, figsize=(4.0 * with_axes, 4.8))[0]
    fig.clf()
    for i, seg in enumerate(segs):
        ax = fig.add_subplot(1, with_axes, i + 1, projection="3d")
        idx = result.trajectory.segment == i
        if i > 0:
            prev = desired_path(segs[i - 1])
            ax.plot(*(100 * prev.T), color="tab:blue", ls="--", lw=1.0, label="previous")
        new = desired_path(seg)
        style = {"marker": "o", "ls": ""} if seg.motion.is_constant else {"ls": "--"}
        ax.plot(*(100 * new.T), color="tab:green", lw=2.5, alpha=0.6, label="new desired", **style)
        ax.plot(*(100 * path[idx].T), color="k", lw=0.7, label="CPG output")
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), 100 * centre, strict=True):
            setter(c - half, c + half)
        ax.set_box_aspect((1, 1, 1))
        end = segs[i + 1].start if i + 1 < len(segs) else result.schedule.duration
        period = "" if seg.played_period is None else f", T = {seg.played_period:g} s"
        ax.set_title(f"t = ({seg.start:g}, {end:g}) s\n{seg.motion.name}{period}", fontsize=8)
        ax.set_xlabel("x (cm)")
        ax.set_ylabel("y (cm)")
        ax.set_zlabel("z (cm)")
        ax.view_init(elev=25, azim=-60)
        if i == 0:
            ax.legend(fontsize=6, loc="upper left")
    fig.suptitle(wrapped("Fig. 8: flange path (pinocchio) along the CPG output", fig, 12), y=0.98)
    # 3D axes: tight_layout does not see their tick labels; room set by hand, measured on
    # the layout check (every label inside the figure, the titles clear of each other)
    fig.subplots_adjust(left=0.02, right=0.9, bottom=0.1, top=0.78, wspace=0.3)
    return save_figure(fig, stem)
