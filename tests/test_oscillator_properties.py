"""Properties of the bounded-output oscillator from the theorems (oscillator.md s. 5)."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from strategies import gains, limits, motions, robot_states

from cpgtool import Gains, Segment, integrate, state_from_robot

SETTINGS = settings(
    max_examples=20,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def run(motion, period, lim, g, y0, v0, duration, rate=20.0, phi0=0.0, **kw):
    x0 = state_from_robot(y0, v0, lim, phi0)
    t = np.arange(int(duration * rate) + 1) / rate
    return integrate([Segment(0.0, motion, period)], lim, g, x0, t, **kw)


def settle_time(lim, base=40.0):
    """Convergence slows as dv/dy falls (s1dot = dv tanh(s2) / J_s1): scale the horizon."""
    return base * max(1.0, float(np.max(lim.half_range / lim.velocity)))


def assert_inside(tr):
    lim = tr.limits
    assert np.all(np.isfinite(tr.y)) and np.all(np.isfinite(tr.ydot))
    assert np.all(tr.y > lim.lower) and np.all(tr.y < lim.upper)
    assert np.all(np.abs(tr.ydot) < lim.velocity)
    assert np.all(tr.bound_distance > 0)


@SETTINGS
@given(st.data())
def test_bounds_hold_and_lyapunov_never_increases(data):
    lim = data.draw(limits())
    motion, period = data.draw(motions(lim))
    g = data.draw(gains(lim.n))
    y0, v0 = data.draw(robot_states(lim))
    tr = run(motion, period, lim, g, y0, v0, duration=30.0)
    assert_inside(tr)
    V = tr.V
    assert np.all(np.diff(V) <= 1e-8 * (1.0 + V[:-1]))
    # the proof's dV3/dt <= 0, evaluated by automatic differentiation along the samples
    assert np.all(tr.dV_dt <= 1e-8 * (1.0 + V))


@SETTINGS
@given(st.data())
def test_errors_converge_to_the_orbit(data):
    lim = data.draw(limits())
    motion, period = data.draw(motions(lim))
    g = data.draw(gains(lim.n, low=8.0))
    y0, v0 = data.draw(robot_states(lim, edge=0.95))
    tr = run(motion, period, lim, g, y0, v0, duration=settle_time(lim, 60.0), rate=5.0)
    assert_inside(tr)
    assert np.abs(tr.e1[-1]).max() < 1e-4
    assert np.abs(tr.e2[-1]).max() < 1e-4
    f, df, _ = motion.evaluate([tr.phi[-1]], period)
    assert np.abs(tr.y[-1] - f[0]).max() < 1e-4
    assert np.abs(tr.ydot[-1] - df[0]).max() < 1e-4


@SETTINGS
@given(st.data())
def test_gamma_zero_is_trajectory_tracking(data):
    lim = data.draw(limits())
    motion, period = data.draw(motions(lim))
    g = data.draw(gains(lim.n, gamma=0.0))
    y0, v0 = data.draw(robot_states(lim))
    phi0 = data.draw(st.floats(0.0, 10.0))
    tr = run(motion, period, lim, g, y0, v0, duration=20.0, phi0=phi0)
    np.testing.assert_allclose(tr.phi - tr.t, phi0, atol=1e-9)


@SETTINGS
@given(st.data())
def test_gamma_positive_phase_offset_settles(data):
    lim = data.draw(limits())
    motion, period = data.draw(motions(lim))
    gg = data.draw(gains(lim.n, low=8.0, gamma=data.draw(st.floats(1.0, 15.0))))
    y0, v0 = data.draw(robot_states(lim, edge=0.95))
    duration = settle_time(lim, 60.0)
    tr = run(motion, period, lim, gg, y0, v0, duration=duration, rate=5.0)
    offset = tr.phi - tr.t
    late = tr.t > duration - 10.0
    assert np.ptp(offset[late]) < 1e-5
    assert abs(tr.phidot[-1] - 1.0) < 1e-5


@SETTINGS
@given(st.data())
def test_constant_motion_converges_to_its_posture(data):
    lim = data.draw(limits())
    posture, _ = data.draw(motions(lim, constant=True))
    g = data.draw(gains(lim.n, low=8.0))
    y0, v0 = data.draw(robot_states(lim, edge=0.95))
    tr = run(posture, None, lim, g, y0, v0, duration=settle_time(lim, 60.0), rate=5.0)
    assert_inside(tr)
    np.testing.assert_allclose(tr.y[-1], posture.a0, atol=1e-5)
    np.testing.assert_allclose(tr.ydot[-1], 0.0, atol=1e-5)
    assert abs(tr.phidot[-1] - 1.0) < 1e-6


@SETTINGS
@given(st.data())
def test_relaxed_psi_with_large_p_agrees_with_eq11(data):
    lim = data.draw(limits())
    motion, period = data.draw(motions(lim, reach=0.6, speed=0.3))
    g = data.draw(gains(lim.n, low=8.0))
    y0, v0 = data.draw(robot_states(lim, edge=0.9))
    a = run(motion, period, lim, g, y0, v0, duration=20.0)
    b = run(motion, period, lim, Gains(g.B, g.K, g.D, g.gamma, p=200.0), y0, v0, duration=20.0)
    assert b.variant == "eq17"
    np.testing.assert_allclose(b.y, a.y, atol=1e-6)
    np.testing.assert_allclose(b.phi, a.phi, atol=1e-6)


@SETTINGS
@given(st.data())
def test_unbounded_oscillator_converges(data):
    lim = data.draw(limits())
    motion, period = data.draw(motions(lim))
    g = data.draw(gains(lim.n, low=8.0))
    y0, v0 = data.draw(robot_states(lim))
    tr = run(motion, period, lim, g, y0, v0, duration=60.0, bounded=False)
    assert tr.variant == "unbounded"
    V = tr.V
    assert np.all(np.diff(V) <= 1e-8 * (1.0 + V[:-1]))
    assert V[-1] < 1e-9
    f, df, _ = motion.evaluate(tr.phi[-1:], period)
    np.testing.assert_allclose(tr.y[-1], f[0], atol=1e-5)
