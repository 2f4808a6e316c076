"""Joint servo gains: explicit per-joint kp, kd, or a bandwidth and damping ratio applied to
each joint's own inertia (the diagonal of the joint-space mass matrix at a posture), so the
light wrist and the heavy shoulder get the same natural frequency."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class ServoGains:
    kp: np.ndarray     # N m / rad per actuated joint
    kd: np.ndarray     # N m s / rad

    @classmethod
    def from_bandwidth(cls, model: pin.Model, q: np.ndarray, dofs: np.ndarray,
                       bandwidth_hz: float, damping_ratio: float) -> ServoGains:
        """kp = I w^2, kd = 2 zeta I w with I = M(q)[j, j] for each actuated dof j."""
        M = pin.crba(model, model.createData(), np.asarray(q, dtype=float))
        inertia = np.diag(M)[dofs]
        w = 2 * np.pi * bandwidth_hz
        return cls(inertia * w ** 2, 2 * damping_ratio * inertia * w)
