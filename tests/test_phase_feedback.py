"""Feedback into the CPG (issue 24): phase shifts, phase resetting at sensed events and
resync from measured states keep every output strictly inside the bounds and speed limits,
keep y and ydot continuous, land on the event's phase, and the oscillator returns to its
orbit afterwards."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from strategies import gains, limits, motions, robot_states

from cpgtool import CpgtoolError, Gains, JointLimits, Motion, OnlineCPG

LIM = JointLimits(lower=[-1.0, -0.5], upper=[1.0, 1.5], velocity=[1.2, 1.2])
CIRCLE = Motion.fourier("circle", 10.0, a0=[0.0, 0.5], a=[[0.5], [0.0]], b=[[0.0], [0.5]])
GAINS = Gains(B=15, K=10, D=25, gamma=10)


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(st.data())
def test_any_feedback_keeps_the_bounds_and_speed_limits_and_y_continuous(data):
    """Random limits, gains, motions and starts; every 50 ms a random feedback: a shift of
    up to a whole period, a reset to a random event phase with a random gain, or a resync to
    a random measured state near the bounds. Every output is strictly inside; across a
    shift or reset y and ydot move by no more than one step of the flow allows."""
    lim = data.draw(limits())
    g = data.draw(gains(lim.n))
    motion, period = data.draw(motions(lim))
    cpg = OnlineCPG(lim, g, motion, period=period)
    dt = 1e-3
    prev = cpg.step(dt)
    for k in range(1, 3000):
        if k % 50 == 0:
            kind = data.draw(st.sampled_from(["shift", "reset", "resync"]))
            if kind == "shift":
                cpg.shift_phase(data.draw(st.floats(-1.0, 1.0)) * cpg.period)
            elif kind == "reset":
                cpg.phase_reset(
                    data.draw(st.floats(0.0, 1.0)) * cpg.period,
                    gain=data.draw(st.floats(0.05, 1.0)),
                )
            else:
                y, yd = data.draw(robot_states(lim))
                cpg.resync(y, yd, phase=data.draw(st.booleans()))
        y, yd = cpg.step(dt)
        assert np.all(np.isfinite(y)) and np.all(np.isfinite(yd))
        assert np.all(y > lim.lower) and np.all(y < lim.upper)
        assert np.all(np.abs(yd) < lim.velocity)
        if k % 50 == 0 and kind != "resync":
            # a phase move changes the target, not the output: y moves like one step of ydot
            assert np.all(np.abs(y - prev[0]) <= 1.01 * dt * lim.velocity)
        prev = (y, yd)


def test_a_full_reset_lands_on_the_event_phase_and_a_partial_one_goes_part_way():
    cpg = OnlineCPG(LIM, GAINS, CIRCLE, period=10.0)
    for _ in range(3000):
        cpg.step(1e-3)
    phi = cpg.phi
    shift = cpg.phase_reset(1.0, gain=0.5, period=4.0)  # events at 1, 5, 9, ... s
    nearest = 1.0 + 4.0 * round((phi - 1.0) / 4.0)
    assert shift == pytest.approx(0.5 * (nearest - phi), abs=1e-12)
    assert cpg.phi == pytest.approx(phi + shift, abs=1e-12)
    cpg.phase_reset(1.0, period=4.0)
    assert (cpg.phi - 1.0) / 4.0 == pytest.approx(round((cpg.phi - 1.0) / 4.0), abs=1e-12)


@pytest.mark.parametrize("gamma", [0.0, 10.0])
def test_after_a_shift_the_oscillator_returns_to_the_orbit(gamma):
    """A 2.5 s phase shift on the orbit moves the target a quarter cycle; the output
    converges to the motion at the oscillator's phase (1e-3 rad) within 15 s. With gamma = 0
    (tracking in time) the shift is kept exactly; with gamma > 0 the phase dynamics meet the
    state part way, and part of the shift stays (here 0.56 of 2.5 s at gamma = 10)."""
    gains = Gains(B=15, K=10, D=25, gamma=gamma)
    cpg = OnlineCPG(LIM, gains, CIRCLE, period=10.0)
    for _ in range(20000):
        cpg.step(1e-3)
    drift = cpg.phi - cpg.t
    cpg.shift_phase(2.5)
    errors = []
    for _ in range(15000):
        y, _ = cpg.step(1e-3)
        errors.append(np.abs(y - CIRCLE.evaluate([cpg.phi])[0][0]).max())
    kept = cpg.phi - cpg.t - drift
    assert errors[0] > 0.1 and max(errors[-1000:]) < 1e-3
    if gamma == 0:
        assert kept == pytest.approx(2.5, abs=1e-9)
    else:
        assert 0.1 < kept < 2.5


def test_nearest_phase_finds_the_phase_of_a_measured_coordinate_within_its_window():
    """The circle's second joint at its own position and rate of phase p is found at p (to
    the 2000-a-cycle grid) from any oscillator phase within the window, in any cycle; outside
    the window the answer stays inside it (to a grid step)."""
    cpg = OnlineCPG(LIM, GAINS, CIRCLE, period=10.0)
    for _ in range(2500):  # the oscillator's phase near 2.5 s, then a cycle later
        cpg.step(1e-3)
    for p in (2.0, 2.5, 3.1):
        y, yd, _ = CIRCLE.evaluate([p], 10.0)
        found = cpg.nearest_phase(1, float(y[0, 1]), float(yd[0, 1]), window=1.0)
        assert found == pytest.approx(p, abs=10.0 / 2000)
    y, yd, _ = CIRCLE.evaluate([6.0], 10.0)
    found = cpg.nearest_phase(1, float(y[0, 1]), float(yd[0, 1]), window=1.0)
    assert abs(found - cpg.phi) <= 1.0 + 10.0 / 2000
    cpg.shift_phase(10.0)  # a cycle on: the same phase of the next cycle
    y, yd, _ = CIRCLE.evaluate([2.5], 10.0)
    assert cpg.nearest_phase(1, float(y[0, 1]), float(yd[0, 1]), 1.0) == pytest.approx(
        12.5, abs=10.0 / 2000
    )


def test_resync_with_phase_starts_the_gait_where_the_robot_is():
    """A measured state on the orbit a third of a cycle ahead: resync(phase=True) picks that
    phase (the Lyapunov alignment, to 0.05 s), so the output continues from the robot with
    no transient; resync alone keeps the planned phase, and its target starts a third of a
    cycle away from the robot."""
    cpg = OnlineCPG(LIM, GAINS, CIRCLE, period=10.0)
    for _ in range(20000):
        cpg.step(1e-3)
    ahead = cpg.phi + 10.0 / 3
    f, df, _ = CIRCLE.evaluate([ahead])
    keep = OnlineCPG(LIM, GAINS, CIRCLE, period=10.0, state=cpg.state)
    cpg.resync(f[0], df[0], phase=True)
    assert (cpg.phi - ahead) % 10.0 == pytest.approx(0.0, abs=0.05) or (
        ahead - cpg.phi
    ) % 10.0 == pytest.approx(0.0, abs=0.05)
    keep.resync(f[0], df[0])
    worst_aligned = 0.0
    for k in range(1000):
        y_aligned, _ = cpg.step(1e-3)
        y_kept, _ = keep.step(1e-3)
        worst_aligned = max(
            worst_aligned, np.abs(y_aligned - CIRCLE.evaluate([cpg.phi])[0][0]).max()
        )
        if k == 0:
            assert np.abs(y_kept - CIRCLE.evaluate([keep.phi])[0][0]).max() > 0.3
    assert worst_aligned < 2e-3


@pytest.mark.parametrize(
    "call, field",
    [
        (lambda c: c.shift_phase(float("nan")), "delta"),
        (lambda c: c.phase_reset(1.0, gain=0.0), "gain"),
        (lambda c: c.phase_reset(float("inf")), "period"),
    ],
)
def test_bad_feedback_is_refused_with_its_field(call, field):
    cpg = OnlineCPG(LIM, GAINS, CIRCLE, period=10.0)
    with pytest.raises(CpgtoolError) as err:
        call(cpg)
    assert err.value.field == field
    posture = OnlineCPG(LIM, GAINS, Motion.constant("rest", [0.0, 0.5]))
    with pytest.raises(CpgtoolError):
        posture.phase_reset(0.0)
