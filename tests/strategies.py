"""Hypothesis strategies: motions inside their bounds with condition (16), A3.2 gains, states."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from cpgtool import Gains, JointLimits, Motion
from cpgtool.core.conditions import check_motion

finite = dict(allow_nan=False, allow_infinity=False)


@st.composite
def limits(draw, n=None):
    n = n or draw(st.sampled_from([2, 3]))
    lower = np.array(draw(st.lists(st.floats(-2.5, 0.0, **finite), min_size=n, max_size=n)))
    span = np.array(draw(st.lists(st.floats(0.5, 3.0, **finite), min_size=n, max_size=n)))
    vel = np.array(draw(st.lists(st.floats(0.5, 3.0, **finite), min_size=n, max_size=n)))
    return JointLimits(lower, lower + span, vel)


@st.composite
def motions(draw, lim: JointLimits, *, reach=0.7, speed=0.35, constant=False, require=True):
    """A motion whose normalised position stays within +-reach and speed within speed*dv at
    the returned period, so that condition (16) holds with margin (checked unless
    ``require`` is False). Returns (motion, period)."""
    n = lim.n
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    center = rng.uniform(-0.4, 0.4, n) * reach
    if constant:
        return Motion.constant("posture", lim.center + lim.half_range * center), None
    H = draw(st.integers(1, 4))
    k = np.arange(1, H + 1)
    a = rng.normal(size=(n, H)) / k**2
    b = rng.normal(size=(n, H)) / k**2
    shape = Motion.fourier("shape", 1.0, np.zeros(n), a, b)
    f, df, _ = shape.evaluate(shape.phase_grid(512))
    amp = (reach - np.abs(center)) * rng.uniform(0.3, 1.0, n) / np.abs(f).max(axis=0)
    a0 = lim.center + lim.half_range * center
    scale = (lim.half_range * amp)[:, None]
    Tn = draw(st.floats(2.0, 12.0, **finite))
    motion = Motion.fourier("m", Tn, a0, a * scale, b * scale)
    peak = motion.peak_speed(Tn, 512)
    period = max(Tn, Tn * float(np.max(peak / (speed * lim.velocity))))
    if require:
        report = check_motion(motion, lim, period)
        assert report.condition16 and report.inside_bounds
    return motion, period


@st.composite
def gains(draw, n, gamma=None, low=4.0, high=25.0):
    B = draw(st.floats(low, high, **finite))
    K = draw(st.floats(low, high, **finite))
    D = B * B / K * draw(st.floats(1.2, 3.0, **finite))
    g = draw(st.floats(0.0, 15.0, **finite)) if gamma is None else gamma
    return Gains(B, K, D, g, n=n)


@st.composite
def robot_states(draw, lim: JointLimits, edge=0.995):
    """(y0, ydot0) anywhere strictly inside the bounds (up to `edge` of the half-range)."""
    n = lim.n
    r = np.array(draw(st.lists(st.floats(-edge, edge, **finite), min_size=n, max_size=n)))
    v = np.array(draw(st.lists(st.floats(-edge, edge, **finite), min_size=n, max_size=n)))
    return lim.center + lim.half_range * r, lim.velocity * v
