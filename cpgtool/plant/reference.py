"""A joint reference on the controller's clock: the CPG output (position, rate and
acceleration on the run's output grid) resampled by quintic Hermite interpolation, which
matches all three at every grid sample, so the resampled reference is twice continuously
differentiable wherever the CPG output is."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class JointReference:
    """Samples of a joint reference: times (N,), positions, rates, accelerations (N, n)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray

    def __post_init__(self):
        if self.t.ndim != 1 or self.t.size < 2 or np.any(np.diff(self.t) <= 0):
            raise ValueError("reference times must increase")

    def resampled(self, dt: float) -> tuple[JointReference, np.ndarray]:
        """The reference every ``dt`` s from t[0] to t[-1], and per new sample the index of
        the grid interval it lies in (so piecewise-constant data can follow it)."""
        n_new = int(np.floor((self.t[-1] - self.t[0]) / dt + 1e-9)) + 1
        t = self.t[0] + dt * np.arange(n_new)
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 2)
        # p(s) = sum c_i s^i with p, p', p'' matching at s = 0 and s = 1 (p' = dp/ds), the
        # coefficients made once per grid interval and taken by each new sample in it
        H = (self.t[1:] - self.t[:-1])[:, None]
        p0, v0, a0 = self.q[:-1], self.qd[:-1] * H, self.qdd[:-1] * H**2
        p1, v1, a1 = self.q[1:], self.qd[1:] * H, self.qdd[1:] * H**2
        c3 = 10 * (p1 - p0) - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1
        c4 = -15 * (p1 - p0) + 8 * v0 + 7 * v1 + 1.5 * a0 - a1
        c5 = 6 * (p1 - p0) - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1
        c2 = 0.5 * a0
        h = H[k]
        s = (t - self.t[k])[:, None] / h
        p0, v0, c2, c3, c4, c5 = p0[k], v0[k], c2[k], c3[k], c4[k], c5[k]
        q = p0 + s * (v0 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
        qd = (v0 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))) / h
        qdd = (2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))) / h**2
        return JointReference(t, q, qd, qdd), k
