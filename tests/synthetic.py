"""Synthetic motion sets with the iiwa's limits and gains, for tests and benchmarks that must
not depend on a built library: smooth random Fourier motions through the Table II schedule."""

from __future__ import annotations

import numpy as np

from cpgtool.core.gains import Gains
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion
from cpgtool.core.reference_timeline import Segment

IIWA_LIMITS = JointLimits(
    -np.radians([170, 120, 170, 120, 170, 120, 170]),
    np.radians([170, 120, 170, 120, 170, 120, 170]),
    np.radians(40.0) * np.ones(7),
    names=[f"A{i}" for i in range(1, 8)],
)
IIWA_GAINS = Gains(15.0, 10.0, 25.0, 10.0)


def smooth_motion(
    name: str,
    seed: int,
    period: float = 10.0,
    harmonics: int = 4,
    amplitude: float = 0.15,
    n: int = 7,
) -> Motion:
    """Random Fourier motion, harmonic amplitudes falling as 1/k^2 (seeded)."""
    rng = np.random.default_rng(seed)
    k = np.arange(1, harmonics + 1)
    a = rng.normal(size=(n, harmonics)) * amplitude / k**2
    b = rng.normal(size=(n, harmonics)) * amplitude / k**2
    return Motion.fourier(name, period, rng.normal(size=n) * 0.3, a, b)


def table2_like_segments(seed: int = 1) -> list[Segment]:
    """Three motions and a posture on the times and periods of Table II (5 segments)."""
    m1, m2, m3 = (smooth_motion(f"motion_{i}", seed + i) for i in range(3))
    rest = Motion.constant("rest", np.full(7, 0.1))
    return [
        Segment(0, m1, 10.0),
        Segment(26, m1, 7.0),
        Segment(48, m2, 7.0),
        Segment(72, m3, 15.0),
        Segment(100, rest),
    ]
