"""Condition (16), A3.2, initial states and motion fitting, against independent computations."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import limits, motions

from cpgtool import CpgtoolError, Gains, JointLimits, Motion, check_motion, state_from_robot
from cpgtool.core.conditions import minimum_period


@settings(max_examples=30, deadline=None)
@given(st.data())
def test_condition16_worst_margin_matches_a_brute_force_grid(data):
    lim = data.draw(limits())
    motion, period = data.draw(motions(lim, reach=0.9, speed=0.8, require=False))
    report = check_motion(motion, lim, period)
    phi = np.linspace(0, period, 200_001)
    f, df, _ = motion.evaluate(phi, period)
    # the spec's unnormalised form: dy^2 |f'| <= (dy^2 - (f - y_avg)^2) dv
    lhs = lim.half_range**2 * np.abs(df)
    rhs = (lim.half_range**2 - (f - lim.center) ** 2) * lim.velocity
    brute = ((rhs - lhs) / (lim.half_range**2 * lim.velocity)).min(axis=0)
    for j, jc in enumerate(report.joints):
        assert jc.condition16_margin <= brute[j] + 1e-9
        assert jc.condition16_margin >= brute[j] - 1e-6
        fj, dfj, _ = motion.evaluate([jc.condition16_phase], period)
        m = (
            1
            - ((fj[0, j] - lim.center[j]) / lim.half_range[j]) ** 2
            - abs(dfj[0, j]) / lim.velocity[j]
        )
        assert abs(m - jc.condition16_margin) < 1e-12
        assert jc.speed_margin == pytest.approx(lim.velocity[j] - np.abs(df[:, j]).max(), abs=1e-4)


def test_minimum_period_is_where_the_speed_limit_binds():
    lim = JointLimits([-1, -1], [1, 1], [0.5, 2.0])
    m = Motion.fourier("m", 10.0, [0, 0], [[0.4], [0.4]], [[0.0], [0.0]])
    T = minimum_period(m, lim)
    assert T == pytest.approx(10.0 * 0.4 * 2 * np.pi / 10.0 / 0.5, rel=1e-6)
    assert check_motion(m, lim, T * 1.001).inside_bounds
    assert not check_motion(m, lim, T * 0.999).inside_bounds


def test_a32_is_checked_per_joint_with_a_clear_message():
    Gains(15, 10, 25, 10).check()
    with pytest.raises(CpgtoolError, match="A3.2 fails at joint 1") as err:
        Gains([15, 15], [10, 10], [25, 22], 10).check()
    assert err.value.field == "cpg"
    with pytest.raises(CpgtoolError, match="cpg.B: must be positive"):
        Gains(-1, 10, 25, 10).check()
    with pytest.raises(CpgtoolError, match="cpg.p"):
        Gains(15, 10, 25, 10, p=-2)
    with pytest.raises(CpgtoolError, match="finite"):
        Gains(float("nan"), 10, 25, 10)
    Gains(15, 10, 1, 10).check(bounded=False)  # eq. (1) needs no D


def test_initial_state_is_refused_on_a_bound_and_clipped_on_request():
    lim = JointLimits([-1, 0], [1, 2], [1, 1], names=["a", "b"])
    x = state_from_robot([0.5, 1.0], [0.2, -0.3], lim, phi0=2.0)
    y, v = lim.output(x[:2], x[2:4])
    np.testing.assert_allclose(y, [0.5, 1.0])
    np.testing.assert_allclose(v, [0.2, -0.3])
    assert x[4] == 2.0
    with pytest.raises(CpgtoolError, match="joint b .* on or outside") as err:
        state_from_robot([0.5, 2.0], [0, 0], lim)
    assert err.value.field == "initial.y"
    with pytest.raises(CpgtoolError, match="speed of joint a"):
        state_from_robot([0, 1], [1.5, 0], lim)
    with pytest.raises(CpgtoolError, match="finite"):
        state_from_robot([np.nan, 1], [0, 0], lim)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        x = state_from_robot([1.0, 2.5], [-1.0, 0], lim, clip_margin=1e-3)
    assert any("clipped" in str(m.message) for m in w)
    y, v = lim.output(x[:2], x[2:4])
    assert np.all(np.isfinite(x))
    np.testing.assert_allclose(y, [1 - 1e-3, 2 - 1e-3])
    np.testing.assert_allclose(v, [-(1 - 1e-3), 0])


@settings(max_examples=20, deadline=None)
@given(st.data())
def test_fit_recovers_fourier_coefficients(data):
    lim = data.draw(limits())
    motion, _ = data.draw(motions(lim))
    phi = motion.phase_grid(64)
    f, _, _ = motion.evaluate(phi)
    fitted = Motion.fit("fit", f, motion.nominal_period, motion.n_harmonics)
    np.testing.assert_allclose(fitted.a0, motion.a0, atol=1e-12)
    np.testing.assert_allclose(fitted.a, motion.a, atol=1e-12)
    np.testing.assert_allclose(fitted.b, motion.b, atol=1e-12)


def test_motion_rejects_malformed_data():
    with pytest.raises(CpgtoolError, match="nominal period"):
        Motion.fourier("m", 0.0, [0], [[1]], [[0]])
    with pytest.raises(CpgtoolError, match="finite"):
        Motion.fourier("m", 1.0, [0], [[np.nan]], [[0]])
    with pytest.raises(CpgtoolError, match="shape"):
        Motion.fourier("m", 1.0, [0, 0], [[1, 2], [3, 4]], [[0], [0]])
