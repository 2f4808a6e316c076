"""Joint servo gains: explicit per-joint kp, kd, or a bandwidth and damping ratio applied to
each joint's own inertia (the diagonal of the joint-space mass matrix at a posture), so the
light wrist and the heavy shoulder get the same natural frequency."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cpgtool.core.errors import CpgtoolError
from cpgtool.plant.settings import PlantSettings


@dataclass(frozen=True)
class ServoGains:
    kp: np.ndarray  # N m / rad per actuated joint
    kd: np.ndarray  # N m s / rad

    @classmethod
    def from_bandwidth(
        cls,
        model: pin.Model,
        q: np.ndarray,
        dofs: np.ndarray,
        bandwidth_hz: float,
        damping_ratio: float,
    ) -> ServoGains:
        """kp = I w^2, kd = 2 zeta I w with I = M(q)[j, j] for each actuated dof j."""
        M = pin.crba(model, model.createData(), np.asarray(q, dtype=float))
        inertia = np.diag(M)[dofs]
        w = 2 * np.pi * bandwidth_hz
        return cls(inertia * w**2, 2 * damping_ratio * inertia * w)

    @classmethod
    def from_settings(
        cls, settings: PlantSettings, model: pin.Model, q: np.ndarray, dofs: np.ndarray
    ) -> ServoGains:
        """The ``[plant]`` kp, kd (one number, or one per actuated joint), else the bandwidth
        rule at posture q."""
        n = np.asarray(dofs).size
        if settings.kp is None:
            return cls.from_bandwidth(model, q, dofs, settings.bandwidth, settings.damping_ratio)
        out = []
        for key in ("kp", "kd"):
            v = np.asarray(getattr(settings, key))
            if v.size not in (1, n):
                raise CpgtoolError(
                    f"expected 1 or {n} numbers (one per actuated joint), got {v.size}", field=key
                )
            out.append(np.broadcast_to(v, n).astype(float))
        return cls(*out)
