"""The quintic smoothstep on arrays: the ramp the walker's load shares and holds fade with."""

from __future__ import annotations

import numpy as np


def smoothstep(x: np.ndarray) -> np.ndarray:
    """10 x^3 - 15 x^4 + 6 x^5 on [0, 1] (0 below, 1 above): zero slope and curvature at both
    ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10 + x * (-15 + 6 * x))
