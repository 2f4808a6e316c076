"""Integration through switches: CVODES against the online RK4 stepper, continuity."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import IIWA_GAINS, IIWA_LIMITS
from synthetic import table2_like_segments as iiwa_like_segments

from cpgtool import (
    CpgtoolError,
    Gains,
    JointLimits,
    Motion,
    OnlineCPG,
    Segment,
    integrate,
    state_from_robot,
)


def test_rk4_at_1khz_agrees_with_cvodes_over_120s_on_iiwa_gains():
    segs = iiwa_like_segments()
    x0 = state_from_robot(np.zeros(7), np.zeros(7), IIWA_LIMITS)
    t = np.linspace(0, 120, 1201)
    ref = integrate(segs, IIWA_LIMITS, IIWA_GAINS, x0, t, rtol=1e-12, atol=1e-12)
    rk4 = integrate(segs, IIWA_LIMITS, IIWA_GAINS, x0, t, method="rk4", dt=1e-3)
    assert np.abs(rk4.y - ref.y).max() < 1e-6
    assert np.abs(rk4.ydot - ref.ydot).max() < 1e-6
    assert np.abs(rk4.phi - ref.phi).max() < 1e-6


def test_online_stepper_matches_offline_rk4_and_switches_continuously():
    segs = iiwa_like_segments()[:3]
    x0 = state_from_robot(np.zeros(7), np.zeros(7), IIWA_LIMITS)
    t = np.arange(0, 60001) * 1e-3
    t_out = t[::1000]
    off = integrate(segs, IIWA_LIMITS, IIWA_GAINS, x0, t_out, method="rk4", dt=1e-3)
    cpg = OnlineCPG(IIWA_LIMITS, IIWA_GAINS, segs[0].motion, segs[0].period, state=x0)
    ys, states = [], []
    for k in range(1, t.size):
        for s in segs[1:]:
            if abs(t[k - 1] - s.start) < 1e-9:
                before = cpg.state
                cpg.switch(s.motion, s.period)
                np.testing.assert_array_equal(cpg.state, before)
        y, _ = cpg.step(1e-3)
        if k % 1000 == 0:
            ys.append(y)
            states.append(cpg.state)
    np.testing.assert_allclose(np.array(ys), off.y[1:], atol=1e-12)
    assert np.all(np.abs(np.array(ys)) < IIWA_LIMITS.upper)


def test_state_is_continuous_across_a_switch():
    segs = iiwa_like_segments()[:2]
    x0 = state_from_robot(np.zeros(7), np.zeros(7), IIWA_LIMITS)
    t = np.array([0.0, 25.999999, 26.0])
    tr = integrate(segs, IIWA_LIMITS, IIWA_GAINS, x0, t, rtol=1e-12, atol=1e-12)
    assert tr.segment.tolist() == [0, 0, 1]
    assert np.abs(tr.x[2] - tr.x[1]).max() < 1e-4


def test_refuses_segments_that_cannot_be_tracked():
    lim = JointLimits([-1, -1], [1, 1], [1, 1])
    g = Gains(15, 10, 25, 10)
    x0 = state_from_robot([0, 0], [0, 0], lim)
    wide = Motion.fourier("wide", 10.0, [0, 0], [[1.2], [0.0]], [[0.0], [0.0]])
    with pytest.raises(CpgtoolError, match="position bounds"):
        integrate([Segment(0, wide)], lim, g, x0, [0, 1])
    fast = Motion.fourier("fast", 1.0, [0, 0], [[0.3], [0.0]], [[0.0], [0.0]])
    with pytest.raises(CpgtoolError, match="over its limit"):
        integrate([Segment(0, fast)], lim, g, x0, [0, 1])
    # inside the bounds and speed limit, but breaking (16): needs eq. (17)
    edge = Motion.fourier("edge", 10.0, [0.6, 0], [[0.35], [0.0]], [[0.0], [0.0]])
    with pytest.raises(CpgtoolError, match="condition \\(16\\)"):
        integrate([Segment(0, edge, 2.5)], lim, g, x0, [0, 1])
    relaxed = Gains(15, 10, 25, 10, p=20)
    tr = integrate([Segment(0, edge, 2.5)], lim, relaxed, x0, np.linspace(0, 30, 301))
    assert np.all(tr.y < 1) and np.all(np.abs(tr.ydot) < 1)
    with pytest.raises(CpgtoolError, match="A3.2"):
        integrate([Segment(0, edge)], lim, Gains(15, 10, 20, 10), x0, [0, 1])
    with pytest.raises(CpgtoolError, match="increase"):
        integrate([Segment(0, edge, 3), Segment(0, edge, 3)], lim, relaxed, x0, [0, 1])


def test_denormal_scale_gamma_integrates():
    """Found by hypothesis: gamma = 3.6e-150 made CVODES' default dense linear solver return
    NaN (denormal Jacobian entries); the sparse LU (csparse) handles it."""
    lim = JointLimits(
        [-1.55638769, -1.11253693e-308, -1.41348635],
        [-0.05638769, 2.11140096, -0.43890082],
        [0.61457044, 2.12026344, 2.9152939],
    )
    m = Motion.fourier(
        "m",
        2.0,
        [-0.79906169, 0.93263405, -0.91749769],
        [[0.35769263, -0.04276889], [0.50057921, -0.1068697], [0.03108286, 0.03580795]],
        [[0.08110124, -0.01451113], [0.22157727, 0.04864272], [0.16993272, -0.03935906]],
    )
    x0 = state_from_robot(
        [-1.39932487, 0.88530494, -1.39432434], [6.14570436e-4, -1.58654552, -1.18410097e-281], lim
    )
    for gamma in (3.604261917444091e-150, 0.0):
        g = Gains(20.49497992, 12.42053895, 43.95285526, gamma, n=3)
        tr = integrate([Segment(0, m, 11.991044298798917)], lim, g, x0, np.arange(301) / 10)
        assert np.all(np.isfinite(tr.y))
        assert np.all(tr.y > lim.lower) and np.all(tr.y < lim.upper)
