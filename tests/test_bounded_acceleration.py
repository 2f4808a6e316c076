"""The bounded-acceleration oscillator (issue 27; docs/oscillator.md, "Bounded acceleration"):
|yddot| < a_max at every instant, from any state inside the bounds and the braking envelope,
with the position and speed bounds kept and convergence to a motion that fits the margins."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from strategies import gains, limits, motions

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
from cpgtool.core.conditions import (
    acceleration_minimum_period,
    check_acceleration,
    require_playable,
)
from cpgtool.core.oscillator import braking_speed, envelope_at

SETTINGS = settings(
    max_examples=15,
    deadline=None,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
        HealthCheck.filter_too_much,
    ],
)


#: the documented (checked, not proven) time to the orbit: ten periods and 30 s
def orbit_time_bound(period: float) -> float:
    return 10.0 * period + 30.0


@st.composite
def accel_setups(draw):
    """Limits, an acceleration limit (per joint, 0.05-3 dv^2 / dy), A3.2 gains with it and a
    motion played at least 1.25 times slower than the shortest period that fits."""
    lim = draw(limits())
    motion, period = draw(motions(lim))
    share = np.array(
        draw(st.lists(st.floats(0.05, 3.0), min_size=lim.n, max_size=lim.n)), dtype=float
    )
    a_max = share * lim.velocity**2 / lim.half_range
    shortest = acceleration_minimum_period(motion, lim, a_max)
    assume(shortest is not None)
    g = draw(gains(lim.n))
    return lim, motion, max(period, 1.25 * shortest), Gains(g.B, g.K, g.D, g.gamma, a_max=a_max)


@st.composite
def envelope_states(draw, lim: JointLimits, a_max):
    """A start anywhere inside the bounds (to 0.999 of the half-range) with a speed anywhere
    in its braking envelope; in half the joints on the envelope's edge (0.999 of it) moving
    towards the nearer bound: the fastest approach a bounded acceleration can still stop."""
    n = lim.n
    r = np.array(draw(st.lists(st.floats(-0.999, 0.999), min_size=n, max_size=n)))
    s = np.array(draw(st.lists(st.floats(-0.999, 0.999), min_size=n, max_size=n)))
    edge = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    y0 = lim.center + r * lim.half_range
    middle, half = envelope_at(y0, lim.lower, lim.upper, lim.velocity, a_max)
    towards = np.where(r >= 0, 1.0, -1.0)
    s = np.where(edge, 0.999 * towards, s)
    return y0, middle + s * half


def assert_bounded(tr, a_max):
    lim = tr.limits
    assert np.all(np.isfinite(tr.y)) and np.all(np.isfinite(tr.yddot))
    assert np.all(tr.y > lim.lower) and np.all(tr.y < lim.upper)
    assert np.all(np.abs(tr.ydot) < lim.velocity)
    assert np.all(np.abs(tr.yddot) < a_max)


@SETTINGS
@given(st.data())
def test_acceleration_bounds_and_speed_hold_and_the_orbit_is_reached(data):
    lim, motion, period, g = data.draw(accel_setups())
    y0, v0 = data.draw(envelope_states(lim, g.a_max))
    horizon = orbit_time_bound(period)
    t = np.arange(0.0, horizon + 2 * period, 0.005)
    tr = integrate(
        [Segment(0.0, motion, period)], lim, g, state_from_robot(y0, v0, lim, a_max=g.a_max), t
    )
    assert_bounded(tr, g.a_max)
    # on the orbit (1e-3 of the half-range) from the documented time on
    f, df, _ = motion.evaluate(tr.phi, period)
    late = t >= horizon
    assert np.all(np.abs(tr.y[late] - f[late]) < 1e-3 * lim.half_range)
    # and there the acceleration is the motion's own: the saturation is not active
    _, _, ddf = motion.evaluate(tr.phi[late], period)
    assert np.abs(tr.yddot[late] - ddf).max() < 1e-2 * np.max(g.a_max)


@settings(SETTINGS, max_examples=8)
@given(st.data())
def test_instantaneous_switches_keep_the_acceleration_under_its_limit(data):
    lim, motion, period, g = data.draw(accel_setups())
    other, other_period = data.draw(motions(lim))
    shortest = acceleration_minimum_period(other, lim, g.a_max)
    assume(shortest is not None)
    other_period = max(other_period, 1.25 * shortest)
    posture = Motion.constant("rest", lim.center + 0.3 * lim.half_range)
    y0, v0 = data.draw(envelope_states(lim, g.a_max))
    starts = np.cumsum([0.0] + data.draw(st.lists(st.floats(0.5, 8.0), min_size=3, max_size=3)))
    segs = [
        Segment(float(starts[0]), motion, period),
        Segment(float(starts[1]), other, other_period),
        Segment(float(starts[2]), posture, None),
        Segment(float(starts[3]), motion, period),
    ]
    t = np.arange(0.0, starts[3] + 10.0, 0.005)
    tr = integrate(segs, lim, g, state_from_robot(y0, v0, lim, a_max=g.a_max), t, method="rk4")
    # (the acceleration is bounded, not its rate: at an instantaneous switch it may step,
    # by at most 2 a_max; a blended switch makes it continuous)
    assert_bounded(tr, g.a_max)


def test_the_braking_envelope_stops_before_the_bound_with_half_the_limit():
    """V V' < a_max / 2 on the whole envelope, V(0) = 0 and V <= dv: moving at the edge
    towards a bound, slowing along the envelope takes less than half the limit, so the rest
    of it is left for tracking; checked against a finite difference of V."""
    dy, dv = 0.7, 1.3
    for a in (0.01, 1.0, 100.0):
        d = np.linspace(0.0, 2 * dy, 200_001)
        V = braking_speed(d, dy, dv, a, sqrt=np.sqrt)
        assert V[0] == 0 and np.all(np.diff(V) > 0) and np.all(V < dv)
        VV = V[1:-1] * np.gradient(V, d)[1:-1]
        assert VV.max() < 0.5 * a


def test_a_start_outside_the_braking_envelope_is_refused_or_clipped():
    lim = JointLimits([-1.0], [1.0], [2.0])
    a_max = np.array([1.0])
    y0 = np.array([0.9])  # 0.1 rad from the upper bound: at most sqrt(2 0.5 0.1) = 0.32 rad/s
    with pytest.raises(CpgtoolError, match="braking envelope"):
        state_from_robot(y0, [1.0], lim, a_max=a_max)
    with pytest.warns(RuntimeWarning, match="braking envelope"):
        x = state_from_robot(y0, [1.0], lim, a_max=a_max, clip_margin=0.01)
    middle, half = envelope_at(y0, lim.lower, lim.upper, lim.velocity, a_max)
    assert np.tanh(x[1]) == pytest.approx(0.99)
    assert middle + 0.99 * half < np.sqrt(2 * 0.5 * 0.1)
    # the same speed away from the bound is inside
    state_from_robot(y0, [-1.0], lim, a_max=a_max)


def test_a_motion_too_fast_for_the_limit_is_refused_with_the_shortest_period_that_fits():
    lim = JointLimits([-1.0, -1.0], [1.0, 1.0], [3.0, 3.0])
    circle = Motion.fourier("circle", 2.0, [0.0, 0.0], [[0.5], [0.0]], [[0.0], [0.5]])
    a_max = np.array([1.0, 1.0])
    with pytest.raises(CpgtoolError, match="shortest period that fits is") as err:
        require_playable(circle, lim, 2.0, relaxed=True, field="segment[0]", a_max=a_max)
    assert err.value.field == "segment[0]"
    shortest = acceleration_minimum_period(circle, lim, a_max)
    assert check_acceleration(circle, lim, shortest, a_max).fits
    assert not check_acceleration(circle, lim, 0.99 * shortest, a_max).fits
    # |f''| = 0.5 (2 pi / T)^2 <= 0.9 a_max: T >= 2 pi sqrt(0.5 / 0.9) (the speed fits first)
    assert shortest == pytest.approx(2 * np.pi * np.sqrt(0.5 / 0.9), rel=2e-3)


def test_online_steps_return_the_bounded_acceleration_and_agree_with_offline():
    lim = JointLimits([-1.0, -1.0], [1.0, 1.0], [1.0, 1.0])
    circle = Motion.fourier("circle", 10.0, [0.1, 0.0], [[0.5], [0.0]], [[0.0], [0.5]])
    eight = Motion.fourier(
        "eight", 12.0, [0.0, 0.2], [[0.4, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.3]]
    )
    g = Gains(15.0, 10.0, 25.0, 0.0, a_max=[0.5, 1.0])
    y0, v0 = np.array([0.95, -0.5]), np.array([0.05, -0.4])
    cpg = OnlineCPG(lim, g, circle, 10.0, y0=y0, ydot0=v0)
    dt, steps = 1e-3, 30_000
    Y, A = np.empty((steps, 2)), np.empty((steps, 2))
    for k in range(steps):
        if k == 15_000:
            cpg.switch(eight, 12.0)
        Y[k], _, A[k] = cpg.step(dt, acceleration=True)
    assert np.all(np.abs(A) < g.a_max)
    t = dt * np.arange(1, steps + 1)
    x0 = state_from_robot(y0, v0, lim, a_max=g.a_max)
    tr = integrate(
        [Segment(0.0, circle, 10.0), Segment(15.0, eight, 12.0)], lim, g, x0, np.r_[0.0, t]
    )
    assert np.abs(tr.y[1:] - Y).max() < 1e-5
    away = np.abs(t - 15.0) > 2 * dt  # the acceleration steps at the switch itself
    assert np.abs(tr.yddot[1:][away] - A[away]).max() < 1e-3
    # yddot returned is the derivative of the ydot the steps return (to the step's error)
    _, ydot_prev = cpg.step(dt)
    _, ydot_next, acc = cpg.step(dt, acceleration=True)
    assert np.abs((ydot_next - ydot_prev) / dt - acc).max() < 1e-2


EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def test_the_shipped_accel_run_keeps_its_limit_and_reaches_each_circle_within_twice_eq11():
    """experiments/iiwa_rehab_accel.toml (iiwa_rehab_instant with a_max = 1 rad/s^2): every
    sample under the limit, inside the bounds and speed limits, and on each new motion's
    orbit (1e-3 rad on every joint) within twice the eq. 11 run's time."""
    from cpgtool.runs.schedule import Schedule
    from cpgtool.runs.simulation import simulate

    accel = simulate(Schedule.load(EXPERIMENTS / "iiwa_rehab_accel.toml"))
    plain = simulate(Schedule.load(EXPERIMENTS / "iiwa_rehab_instant.toml"))
    assert accel.trajectory.variant == "accel"
    assert np.abs(accel.trajectory.yddot).max() < 1.0 < np.abs(plain.trajectory.yddot).max()
    assert np.all(accel.trajectory.bound_distance > 0)
    s, p = accel.summary(), plain.summary()
    assert (s["peak_speed_ratio"] < 1).all() and (s["peak_acceleration_ratio"] < 1).all()
    assert "peak_acceleration_ratio" not in p  # no acceleration limit, no column
    assert (s["time_to_orbit_s"] <= 2 * p["time_to_orbit_s"]).all()


def test_validate_reports_the_acceleration_margin_and_the_shortest_period_that_fits(tmp_path):
    from cpgtool.runs.schedule import Schedule
    from cpgtool.runs.validate import validate

    text = (EXPERIMENTS / "iiwa_rehab_accel.toml").read_text()
    library = EXPERIMENTS.parent / "libraries" / "iiwa.h5"
    text = text.replace('"../libraries/iiwa.h5"', f'"{library}"')
    ok = validate(
        Schedule.load(EXPERIMENTS / "iiwa_rehab_accel.toml").library,
        Schedule.load(EXPERIMENTS / "iiwa_rehab_accel.toml"),
    )
    assert ok.ok and (ok.motions["acceleration_share"] < 0.9).all()
    tight = tmp_path / "tight.toml"
    tight.write_text(text.replace("a_max = 1.0", "a_max = 0.1"))
    sched = Schedule.load(tight)
    report = validate(sched.library, sched)
    assert not report.ok
    fails = report.failures()
    assert any("shortest period that fits is" in f for f in fails)
    # the period named fits, and the motion at it is accepted
    bad = report.motions[~report.motions["ok"]].iloc[0]
    shortest = acceleration_minimum_period(sched.library[bad.motion], sched.library.limits, 0.1)
    assert check_acceleration(sched.library[bad.motion], sched.library.limits, shortest, 0.1).fits
    assert f"{shortest:.4g} s" in " ".join(fails)


def test_the_accel_run_holds_in_the_closed_loop(tmp_path):
    """The same run drives the iiwa in MuJoCo (the default realistic loop: 1 ms delay,
    explicit servo): flange within 1 mm of the reference, no torque saturation."""
    from cpgtool.closed_loop.run import closed_loop
    from cpgtool.runs.simulate_file import simulate_file

    simulate_file(EXPERIMENTS / "iiwa_rehab_accel.toml", tmp_path / "run")
    res = closed_loop(tmp_path / "run")
    assert res.holds and res.rollout.completed
    assert res.headline["max_flange_error_mm"] < 1.0
    assert res.headline["saturated_samples"] == 0


def test_a_blend_is_held_to_the_acceleration_margins_with_the_shortest_blend_that_fits():
    """The blended target's f'' (the model's AD) agrees with a finite difference of its f'
    (blend_check's own NumPy formula) along the blend's flow; a blend too short for a_max is
    refused naming the shortest that fits, and that one passes."""
    from cpgtool.core.blend_check import (
        blend_profile_at,
        blended_acceleration,
        blended_target,
        check_blend,
        require_blend_playable,
    )
    from cpgtool.core.oscillator import Blend

    lim = JointLimits([-1.0, -1.0], [1.0, 1.0], [1.0, 1.0])
    circle = Motion.fourier("circle", 10.0, [0.1, 0.0], [[0.5], [0.0]], [[0.0], [0.5]])
    eight = Motion.fourier(
        "eight", 12.0, [0.0, 0.2], [[0.4, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.3]]
    )
    a_max = np.array([0.6, 0.6])
    blend = Blend(circle, 10.0, eight, 12.0, 4.0)  # keeps the speed limit, not a_max
    sigma, theta, h = np.array([0.3, 0.6]), np.array([0.4, 2.0, 5.0]), 1e-6
    share, _ = blended_acceleration(blend, lim, a_max, sigma, theta)
    _, _, omega = blend_profile_at(sigma, blend)
    f0 = blended_target(blend, sigma, theta)[1]
    later = [
        blended_target(blend, np.array([s + h / blend.duration]), theta + w * h)[1]
        for s, w in zip(sigma, omega, strict=True)
    ]
    fd = (np.vstack(later) - f0) / h
    np.testing.assert_allclose(share * a_max, np.abs(fd), rtol=1e-4, atol=1e-6)
    with pytest.raises(CpgtoolError, match="the shortest blend that works is") as err:
        require_blend_playable(blend, lim, True, field="segment[1].blend", a_max=a_max)
    assert "of a_max" in err.value.message and err.value.field == "segment[1].blend"
    shortest = float(err.value.message.split("works is ")[1].split(" s")[0])
    assert check_blend(Blend(circle, 10.0, eight, 12.0, shortest * 1.01), lim, a_max).ok(True)
    assert not check_blend(Blend(circle, 10.0, eight, 12.0, shortest * 0.9), lim, a_max).ok(True)
