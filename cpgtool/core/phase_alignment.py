"""Phase alignment at a blended switch: the entry phase of the new motion that best matches
the robot's current state, so the transient after the switch is short."""

from __future__ import annotations

import numpy as np

from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion

ANGLES = 512


def best_entry_angle(motion: Motion, period: float | None, y: np.ndarray, ydot: np.ndarray,
                     limits: JointLimits) -> float:
    """The cycle angle theta (rad) of ``motion`` played with ``period`` whose position and
    velocity are closest to (y, ydot), each joint scaled by its half-range and speed limit:
    argmin sum(((f - y) / dy)^2 + ((f' - ydot) / dv)^2) over a grid of 512 angles, refined by
    a parabola through the best one and its neighbours. 0 for a posture."""
    if motion.is_constant:
        return 0.0
    T = motion.period(period)
    theta = np.arange(ANGLES) * 2 * np.pi / ANGLES
    f, df, _ = motion.evaluate(theta * T / (2 * np.pi), T)
    cost = (((f - y) / limits.half_range) ** 2 + ((df - ydot) / limits.velocity) ** 2).sum(1)
    k = int(np.argmin(cost))
    lo, mid, hi = cost[(k - 1) % ANGLES], cost[k], cost[(k + 1) % ANGLES]
    curv = lo - 2 * mid + hi
    shift = 0.5 * (lo - hi) / curv if curv > 0 else 0.0
    return float((theta[k] + np.clip(shift, -1, 1) * 2 * np.pi / ANGLES) % (2 * np.pi))
