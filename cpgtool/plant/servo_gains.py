"""Joint servo gains: explicit per-joint kp, kd, or a bandwidth and damping ratio applied to
each joint's own inertia (the diagonal of the joint-space mass matrix at a posture), so the
light wrist and the heavy shoulder get the same natural frequency.

A joint with Coulomb friction f in its URDF gets at least kp = f / STICTION_ERROR, so that
where it barely moves friction cannot hold it more than STICTION_ERROR rad off the reference
(a wrist of Tiago's: 1 N m against the 37 N m/rad of a 5 Hz servo held it 0.027 rad off),
as long as its natural frequency stays under MAX_STEP_FREQUENCY / timestep."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cpgtool.core.errors import CpgtoolError
from cpgtool.plant.settings import PlantSettings

#: rad: how far Coulomb friction may hold a joint off its reference (the bandwidth rule).
STICTION_ERROR = 1e-3
#: The largest natural frequency times the timestep the friction rule may raise a joint to.
MAX_STEP_FREQUENCY = 0.5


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
        timestep: float | None = None,
    ) -> ServoGains:
        """kp = I w^2, kd = 2 zeta I w with I = M(q)[j, j] for each actuated dof j; with a
        ``timestep``, w raised where the URDF's friction needs it (see the module)."""
        M = pin.crba(model, model.createData(), np.asarray(q, dtype=float))
        inertia = np.diag(M)[dofs]
        w = np.full(inertia.shape, 2 * np.pi * bandwidth_hz)
        friction = np.asarray(model.friction, dtype=float)[dofs]
        if timestep is not None and np.any(friction > 0):
            needed = np.sqrt(friction / STICTION_ERROR / inertia)
            w = np.maximum(w, np.minimum(needed, MAX_STEP_FREQUENCY / timestep))
        return cls(inertia * w**2, 2 * damping_ratio * inertia * w)

    @classmethod
    def from_settings(
        cls, settings: PlantSettings, model: pin.Model, q: np.ndarray, dofs: np.ndarray
    ) -> ServoGains:
        """The ``[plant]`` kp, kd (one number, or one per actuated joint), else the bandwidth
        rule at posture q."""
        n = np.asarray(dofs).size
        if settings.kp is None:
            return cls.from_bandwidth(
                model, q, dofs, settings.bandwidth, settings.damping_ratio, settings.timestep
            )
        out = []
        for key in ("kp", "kd"):
            v = np.asarray(getattr(settings, key))
            if v.size not in (1, n):
                raise CpgtoolError(
                    f"expected 1 or {n} numbers (one per actuated joint), got {v.size}", field=key
                )
            out.append(np.broadcast_to(v, n).astype(float))
        return cls(*out)
