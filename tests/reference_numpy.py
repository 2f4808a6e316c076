"""An independent NumPy implementation of eq. (8) with psi of eq. (11), derivatives by hand.

Not used by the engine. It exists to check the CasADi model against a separate derivation
(tests) and as the naive SciPy ``solve_ivp`` baseline of ``benchmarks/engine.py``. The
derivatives, written out from psi = atanh(u), u = (J_s1 / J_gp) f' / dv:

    du/dphi = (J_s1 / dv) (f'' / J_gp + 2 r f'^2 / J_gp^2),  r = (f - y_avg) / dy
    du/ds1  = -2 tanh(s1) u
    psi_x   = (du/dx) / (1 - u^2)
"""

from __future__ import annotations

import numpy as np

from cpgtool.core.gains import Gains
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion


def bounded_rhs(motion: Motion, period: float | None, limits: JointLimits, gains: Gains):
    """xdot(t, x) of eq. (8) for solve_ivp, x = (s1, s2, phi)."""
    n = limits.n
    c, dy, dv = limits.center, limits.half_range, limits.velocity
    g = gains.for_joints(n)
    B, K, D, gamma = g.B, g.K, g.D, g.gamma

    def rhs(t, x):
        s1, s2, phi = x[:n], x[n : 2 * n], x[2 * n]
        f, fp, fpp = (v[0] for v in motion.evaluate([phi], period))
        r = (f - c) / dy
        J_gp = dy * (1 - r * r)
        t1, t2 = np.tanh(s1), np.tanh(s2)
        J_s1 = dy / np.cosh(s1) ** 2
        u = J_s1 / J_gp * fp / dv
        psi = np.arctanh(u)
        du_dphi = J_s1 / dv * (fpp / J_gp + 2 * r * fp * fp / J_gp**2)
        psi_phi = du_dphi / (1 - u * u)
        psi_s1 = -2 * t1 * u / (1 - u * u)
        s1dot = dv * t2 / J_s1
        e1, e2 = s1 - np.arctanh(r), s2 - psi
        s2dot = psi_phi + psi_s1 * s1dot - B * e1 - K * e2 - (D / B) * dv * (t2 - u) / J_s1
        W = np.dot(D * e1 + B * e2, fp / J_gp) + np.dot(B * e1 + K * e2, psi_phi)
        return np.concatenate([s1dot, s2dot, [1 + gamma * W]])

    return rhs


def lyapunov_rate(x, motion: Motion, period, limits: JointLimits, gains: Gains) -> float:
    """dV3/dt as the paper's eq. (42) states it (``oscillator.md`` s. 3), for eq. (11)."""
    n = limits.n
    c, dy, dv = limits.center, limits.half_range, limits.velocity
    g = gains.for_joints(n)
    B, K, D, gamma = g.B, g.K, g.D, g.gamma
    s1, s2, phi = x[:n], x[n : 2 * n], x[2 * n]
    f, fp, fpp = (v[0] for v in motion.evaluate([phi], period))
    r = (f - c) / dy
    J_gp = dy * (1 - r * r)
    J_s1 = dy / np.cosh(s1) ** 2
    u = J_s1 / J_gp * fp / dv
    psi_phi = J_s1 / dv * (fpp / J_gp + 2 * r * fp * fp / J_gp**2) / (1 - u * u)
    e1, e2 = s1 - np.arctanh(r), s2 - np.arctanh(u)
    W = np.dot(D * e1 + B * e2, fp / J_gp) + np.dot(B * e1 + K * e2, psi_phi)
    q = dv * (np.tanh(s2) - u) / J_s1
    return float(np.dot(e2 * (B - K * D / B), q) - np.sum((B * e1 + K * e2) ** 2) - gamma * W**2)
