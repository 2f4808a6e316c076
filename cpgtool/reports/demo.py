"""A self-contained demonstration: a two-joint CPG through three switches, started next to a
bound at speed, with the figure of y, ydot (bounds drawn), V3 and phi - t."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cpgtool.core.gains import Gains
from cpgtool.core.initial_state import state_from_robot
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion
from cpgtool.core.reference_timeline import Segment
from cpgtool.engine.integrator import Trajectory, integrate
from cpgtool.figures.style import new_figure, save_figure

DEMO_LIMITS = JointLimits([-1.0, -0.5], [1.0, 1.5], [1.2, 1.2], names=["joint_1", "joint_2"])


def demo_segments() -> list[Segment]:
    """An ellipse near the bounds, the same played faster, a figure-eight, then a posture."""
    ellipse = Motion.fourier(
        "ellipse", 8.0, [0.1, 0.6], [[0.75, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.6, 0.0]]
    )
    eight = Motion.fourier(
        "figure_eight", 6.0, [0.0, 0.5], [[0.6, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.5]]
    )
    rest = Motion.constant("rest", [-0.4, 1.0])
    return [
        Segment(0.0, ellipse, 8.0),
        Segment(20.0, ellipse, 5.0),
        Segment(35.0, eight, 6.0),
        Segment(50.0, rest),
    ]


def run_demo(duration: float = 60.0, rate: float = 100.0) -> Trajectory:
    lim = DEMO_LIMITS
    x0 = state_from_robot([-0.98, 1.4], [1.1, -1.0], lim)
    t = np.arange(int(round(duration * rate)) + 1) / rate
    return integrate(demo_segments(), lim, Gains(15, 10, 25, 10), x0, t)


def demo_figure(traj: Trajectory, stem: str | Path) -> list[Path]:
    fig, ax = new_figure(4, 1, figsize=(7, 8), sharex=True)
    lim = traj.limits
    for j, name in enumerate(lim.names):
        (line,) = ax[0].plot(traj.t, traj.y[:, j], label=name)
        ax[0].axhline(lim.lower[j], color=line.get_color(), ls=":")
        ax[0].axhline(lim.upper[j], color=line.get_color(), ls=":")
        ax[1].plot(traj.t, traj.ydot[:, j], color=line.get_color())
    ax[1].axhline(lim.velocity[0], color="k", ls=":")
    ax[1].axhline(-lim.velocity[0], color="k", ls=":")
    ax[2].semilogy(traj.t, np.maximum(traj.V, 1e-16))
    ax[3].plot(traj.t, traj.phi - traj.t)
    for s in traj.segments[1:]:
        for a in ax:
            a.axvline(s.start, color="0.5", lw=0.8)
    ax[0].set_ylabel("y (rad)")
    ax[1].set_ylabel("ydot (rad/s)")
    ax[2].set_ylabel("V3")
    ax[3].set_ylabel("phi - t (s)")
    ax[3].set_xlabel("t (s)")
    ax[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)  # over no data
    ax[0].set_title("Bounded-output CPG: 3 switches from a state next to a bound (dotted)")
    fig.tight_layout()
    return save_figure(fig, stem)
