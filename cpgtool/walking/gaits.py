"""A gait of the seven-link biped as data: its design (step length and time, double support,
margins: :class:`GaitDesign`), the stride's mirror symmetry, the Fourier series it is stored as,
and the support polygon it must keep its zero moment point in.

The rooms of the gait builder: the seed (:mod:`cpgtool.walking.design.gait_seed`), the NLP
(:mod:`cpgtool.walking.design.gait_nlp`), the acceptance check of a stored gait
(:mod:`cpgtool.walking.design.gait_check`) and the standing posture
(:mod:`cpgtool.walking.design.standing`); ``docs/biped_gaits.md`` states them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cpgtool.core.motion import Motion
from cpgtool.walking.gait_family import mirror
from cpgtool.walking.model import GEOMETRY

DEG = np.pi / 180
KNEE_FLEXION_NLP = (5.5 * DEG, 99.5 * DEG)  # imposed on the samples, inside KNEE_FLEXION


MIRROR_P = mirror(np.eye(6)) - mirror(np.zeros((1, 6)))  # S(q) = q @ MIRROR_P + MIRROR_C
MIRROR_C = mirror(np.zeros(6))


@dataclass(frozen=True)
class GaitDesign:
    """What one gait must satisfy, and how the problem is discretised."""

    name: str
    step_length: float
    step_time: float
    double_support: float = 0.3  # fraction of the step
    harmonics: int = 12
    samples: int = 80  # per step, for the NLP
    hip_height: float | None = None  # seed only
    zmp_margin: float = 0.025  # m, NLP, both ways and both frames (acceptance: 0.02)
    clearance: float = 0.042  # m at mid-swing, NLP (acceptance: 0.04)
    clearance_floor: float = 0.012  # m over the middle 60 % of the swing (0.01)
    foot_tolerance: float = 0.0003  # m: rear ankle's x and z in double support
    foot_angle_tolerance: float = 0.0003  # rad: rear sole's angle in double support
    foot_speed_tolerance: float = 0.002  # m/s, the rear ankle's in double support
    foot_angular_speed_tolerance: float = 0.005  # rad/s
    foot_acceleration_tolerance: float = 0.03  # m/s^2
    foot_angular_acceleration_tolerance: float = 0.03  # rad/s^2
    bound_margin: float = 3 * DEG
    speed_fraction: float = 0.9
    condition16_margin: float = 0.02
    torso_weight: float = 10.0
    hip_height_weight: float = 0.0  # objective weight on (z_hip - seed hip height)^2
    extra: dict = field(default_factory=dict)

    @property
    def stride(self) -> float:
        return 2 * self.step_time


def fourier_rows(t, H, w):
    """Rows [1, cos(k w t), sin(k w t)] and their first and second time derivatives."""
    t = np.atleast_1d(t)[:, None]
    k = np.arange(1, H + 1)[None, :]
    c, s = np.cos(k * w * t), np.sin(k * w * t)
    z = np.zeros((t.shape[0], 1))
    kw = k * w
    return (
        np.hstack([z + 1, c, s]),
        np.hstack([z, -kw * s, kw * c]),
        np.hstack([z, -(kw**2) * c, -(kw**2) * s]),
    )


def coefficients_to_motion(C: np.ndarray, design: GaitDesign, meta: dict) -> Motion:
    H = design.harmonics
    return Motion.fourier(design.name, design.stride, C[:, 0], C[:, 1 : H + 1], C[:, H + 1 :], meta)


# -- the NLP ------------------------------------------------------------------------------------
@dataclass
class GaitSolution:
    motion: Motion
    seed: Motion
    status: str
    iterations: int
    success: bool


# -- verification on a dense grid ----------------------------------------------------------------
def support_polygon(t: np.ndarray, design: GaitDesign) -> tuple[np.ndarray, np.ndarray]:
    """(rear, front) x of the support polygon over the stride: step 1 stance foot 1 at 0, step 2
    stance foot 2 at L; double support spans from the rear heel to the front toe."""
    g = GEOMETRY
    L, T, d = design.step_length, design.step_time, design.double_support
    tau = np.mod(t, 2 * T)
    second = tau >= T
    local = tau - T * second
    base = np.where(second, L, 0.0)
    ds = local <= d * T
    rear = base - g.heel - np.where(ds, L, 0.0)
    front = base + g.toe
    return rear, front
