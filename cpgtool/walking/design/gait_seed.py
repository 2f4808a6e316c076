"""The seed of a gait NLP, by the paper's construction: a ZMP path through the feet, the centre
of mass from the cart-table model (eq. 20), the hip on it, a swing-foot path, and two-link
inverse kinematics of both legs; fitted as the Fourier coefficients the NLP starts from."""

from __future__ import annotations

import numpy as np

from cpgtool.core.motion import Motion
from cpgtool.walking.gait_family import stride_coefficients, two_link
from cpgtool.walking.gaits import GaitDesign, mirror
from cpgtool.walking.model import GEOMETRY, GRAVITY, LOWER, UPPER


# -- the paper's construction, used as the seed -------------------------------------------------
def seed_hip_height(design: GaitDesign) -> float:
    """The hip height of the seed: the recipe's, or 0.80 m lowered until the stance leg reaches
    half a step ahead and behind with 4 % of its length to spare."""
    g = GEOMETRY
    if design.hip_height is not None:
        return design.hip_height
    return float(
        min(0.80, np.sqrt((0.96 * (g.shank + g.thigh)) ** 2 - (design.step_length / 2 + 0.05) ** 2))
    )


def seed_samples(design: GaitDesign, n_stride: int = 256) -> np.ndarray:
    """q over one stride (n_stride samples from t = 0) by the paper's construction."""
    g = GEOMETRY
    L, T, d = design.step_length, design.step_time, design.double_support
    n = n_stride // 2
    t = np.arange(n) * T / n
    foot_mid = (g.toe - g.heel) / 2
    s_ds = np.clip(t / (d * T), 0, 1)
    blend = 0.5 - 0.5 * np.cos(np.pi * s_ds)
    zmp = (-L + foot_mid) + L * blend
    h = seed_hip_height(design)
    com_h = h + 0.2
    r = zmp - L * t / T
    rk = np.fft.rfft(r)
    k = np.arange(rk.size)
    x_com = np.fft.irfft(rk / (1 + com_h / GRAVITY * (2 * np.pi * k / T) ** 2), n) + L * t / T
    hip = np.stack([x_com, np.full(n, h)], axis=1)
    s_sw = np.clip((t - d * T) / ((1 - d) * T), 0, 1)
    foot_x = -L + 2 * L * (s_sw - np.sin(2 * np.pi * s_sw) / (2 * np.pi))
    foot_z = 0.06 * (0.5 - 0.5 * np.cos(2 * np.pi * s_sw))
    ankle1 = np.zeros((n, 2))
    ankle2 = np.stack([foot_x, foot_z], axis=1)
    aS1, aT1 = two_link(ankle1, hip, g.shank, g.thigh, -1.0)
    aT2, aS2 = two_link(hip, ankle2, g.thigh, g.shank, +1.0)
    aF2 = np.zeros(n)
    q = np.stack(
        [
            aS1,
            np.pi - (aT1 - aS1),
            aT2 - aT1,
            np.pi - (aS2 - aT2),
            aS2 + np.pi - aF2,
            np.full(n, np.pi / 2),
        ],
        axis=1,
    )
    centre = (LOWER + UPPER) / 2
    q = centre + np.mod(q - centre + np.pi, 2 * np.pi) - np.pi
    return np.vstack([q, mirror(q)])


def seed_coefficients(design: GaitDesign) -> np.ndarray:
    q = seed_samples(design)
    m = Motion.fit(design.name, q, design.stride, design.harmonics)
    return stride_coefficients(m)
