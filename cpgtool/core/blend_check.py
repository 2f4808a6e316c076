"""Speed limit and condition (16) of a blended target, over the whole blend window.

During a blend from motion A to motion B (``docs/oscillator.md``, "Blended switches") the
target is f = (1 - w) F_A(theta - shift) + w F_B(theta), with the shape weight w(sigma) and the
played frequency omega(sigma) of :func:`cpgtool.core.oscillator.blend_profile`, and the
nominal rate

    f' = omega(sigma) [(1 - w) F_A'(theta - shift) + w F_B'(theta)] + w'(sigma) / tau (F_B - F_A),

F' the derivative in the cycle angle theta. A convex blend of two motions inside the bounds
stays inside them, but f' carries the blend's own term w' (F_B - F_A) / tau, so its speed,
and condition (16), are not automatic. The check covers every blend
progress sigma in [0, 1] and every cycle angle (the phase may drift with gamma > 0), on a grid
in sigma refined where the margins are narrow (:func:`blend_progress_samples`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from cpgtool.core.conditions import condition16_margin
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.gains import Gains
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion
from cpgtool.core.oscillator import (
    ACCELERATION_ROUNDING,
    ACCELERATION_SHARE,
    ENVELOPE_SHARE,
    Blend,
    blend_profile,
    envelope_at,
    harmonics_bucket,
    oscillator_model,
)

SIGMA_SAMPLES = 65
ANGLE_SAMPLES = 256

#: Blend progresses 2^-k and 1 - 2^-k (k = 7 .. END_OCTAVES + 6) added to the uniform grid:
#: a motion close to a bound at an end of the blend has a narrow window there. Leaving a
#: posture 1e-6 rad inside a bound, the distance grows like sigma^3 while the blend's rate
#: grows like sigma^2, and condition (16) broke for sigma in about [1.2e-3, 2e-3] only
#: (issue 45's online case: a uniform grid of 65 saw none of it).
END_OCTAVES = 40

#: Rounds of refinement: each halves the intervals of the grid where a margin at an end is
#: smaller than its change across the interval (a dip below 0 in between is possible).
REFINE_ROUNDS = 12
#: At most this many halvings a round, the narrowest margins first.
REFINE_POINTS = 32


@functools.lru_cache(maxsize=1)
def _profile() -> ca.Function:
    """:func:`cpgtool.core.oscillator.blend_profile` (the model's own expressions) as a
    Function (sigma, w_from, w_to, shape_start, shape_end, tempo_with_shape) -> (weight,
    dweight/dsigma, omega), the derivative by AD; a row of sigmas evaluates them all."""
    sigma, w_from, w_to, start, end, together = (
        ca.SX.sym(n) for n in ("sigma", "w_from", "w_to", "start", "end", "together")
    )
    weight, omega = blend_profile(sigma, w_from, w_to, start, end, together)
    return ca.Function(
        "blend_profile",
        [sigma, w_from, w_to, start, end, together],
        [weight, ca.jacobian(weight, sigma), omega],
    )


def blend_profile_at(sigma: np.ndarray, blend: Blend):
    """(weight, dweight/dsigma, omega) of ``blend`` at the blend progresses ``sigma``."""
    out = _profile()(
        ca.DM(np.asarray(sigma, dtype=float)).T,
        blend.source.angular_frequency(blend.source_period),
        blend.target.angular_frequency(blend.target_period),
        *blend.shape_window,
        float(blend.tempo_with_shape),
    )
    return tuple(np.asarray(v).ravel() for v in out)


def blended_target(
    blend: Blend, sigma: np.ndarray, theta: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """f and its nominal rate f' (arrays (len(sigma) * len(theta), n), sigma-major) of the
    blended target at blend progress ``sigma`` and cycle angle ``theta`` (rad, of the
    target)."""
    two_pi = 2 * np.pi
    # both series on the angles once, the same rows for every sigma
    fa, dfa, fb, dfb = (
        np.tile(v, (sigma.size, 1))
        for v in (
            *blend.source.evaluate(
                theta - blend.shift, None if blend.source.is_constant else two_pi
            )[:2],
            *blend.target.evaluate(theta, None if blend.target.is_constant else two_pi)[:2],
        )
    )
    w, dw, omega = (np.repeat(v, theta.size) for v in blend_profile_at(sigma, blend))
    omega = omega[:, None]
    f = (1 - w)[:, None] * fa + w[:, None] * fb
    df = omega * ((1 - w)[:, None] * dfa + w[:, None] * dfb) + (dw / blend.duration)[:, None] * (
        fb - fa
    )
    return f, df


@dataclass(frozen=True)
class BlendCheck:
    """The worst speed margin (rad/s) and condition (16) margin of a blend, and where; under
    an acceleration limit also the largest share of a_max the blended target's f'' takes and
    of the braking envelope its speed takes (the bounded-acceleration model's margins,
    :func:`cpgtool.core.conditions.check_acceleration`; NaN without a limit)."""

    speed_margin: float
    condition16_margin: float
    sigma: float  # blend progress of the worst condition (16) margin
    joint: str
    acceleration_share: float = float("nan")
    envelope_share: float = float("nan")

    @property
    def acceleration_fits(self) -> bool:
        if np.isnan(self.acceleration_share):
            return True
        top = ACCELERATION_SHARE * (1 - ACCELERATION_ROUNDING)
        return self.acceleration_share < top and self.envelope_share < ENVELOPE_SHARE

    def ok(self, relaxed: bool) -> bool:
        return (
            self.speed_margin > 0
            and (relaxed or self.condition16_margin >= 0)
            and self.acceleration_fits
        )


def blended_acceleration(
    blend: Blend, limits: JointLimits, a_max, sigma: np.ndarray, theta: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The shares of a_max |f''| and of the braking envelope |f' - m(f)| / r(f) take, of the
    blended target (arrays as :func:`blended_target`'s), f'' the blended model's own second
    nominal rate (automatic differentiation of the bounded-acceleration model's target: the
    weight's and the tempo's derivatives included, no formula written again here)."""
    n = limits.n
    a_max = np.broadcast_to(np.asarray(a_max, dtype=float), (n,))
    h = harmonics_bucket(max(blend.source.n_harmonics, blend.target.n_harmonics))
    model = oscillator_model(n, h, "accel", True)
    # the target does not depend on the gains: any that pack will do
    p = model.layout.pack_blend(blend, limits, Gains(1.0, 1.0, 1.0, 0.0, a_max=a_max, n=n))
    X = np.zeros((model.state_size, sigma.size * theta.size))
    X[2 * n] = np.tile(theta, sigma.size) / blend.reference_frequency
    X[2 * n + 1] = np.repeat(sigma, theta.size)
    f, fp, fpp = (np.asarray(v).T for v in model.desired(X, p))
    middle, half = envelope_at(f, limits.lower, limits.upper, limits.velocity, a_max)
    return np.abs(fpp) / a_max, np.abs((fp - middle) / half)


def _margins(blend: Blend, limits: JointLimits, sigma: np.ndarray, theta: np.ndarray):
    """Condition (16) margins (len(sigma) * len(theta), n), the speed margins, and per sigma
    the least of both (scaled: the speed margin by dv) over angles and joints."""
    f, df = blended_target(blend, sigma, theta)
    m = condition16_margin(f, df, limits)
    speed = limits.velocity - np.abs(df)
    least = np.minimum(m, speed / limits.velocity).reshape(sigma.size, -1).min(axis=1)
    return m, speed, least


def blend_progress_samples(
    blend: Blend, limits: JointLimits, theta: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The blend progresses the check evaluates, with their margins (as :func:`_margins`,
    sigma-major, each sample evaluated once): the uniform grid of SIGMA_SAMPLES, octaves
    towards both ends (END_OCTAVES), and up to REFINE_ROUNDS rounds of halving the intervals
    where the least margin at both ends is positive but smaller than its change across the
    interval (at most REFINE_POINTS a round, the smallest margins first); a negative margin
    anywhere ends the refinement (the blend breaks)."""
    octaves = 2.0 ** -np.arange(7, END_OCTAVES + 7)
    sigma = np.unique(np.concatenate([np.linspace(0.0, 1.0, SIGMA_SAMPLES), octaves, 1 - octaves]))
    m, speed, least = _margins(blend, limits, sigma, theta)
    ms, speeds = (
        [m.reshape(sigma.size, theta.size, -1)],
        [speed.reshape(sigma.size, theta.size, -1)],
    )
    for _ in range(REFINE_ROUNDS):
        if least.min() < 0:  # it breaks: no need to look closer
            break
        low = np.minimum(least[:-1], least[1:])
        narrow = np.flatnonzero((low < np.abs(np.diff(least))) & (np.diff(sigma) > 1e-15))
        if narrow.size == 0:
            break
        narrow = narrow[np.argsort(low[narrow], kind="stable")[:REFINE_POINTS]]
        middle = 0.5 * (sigma[:-1] + sigma[1:])[narrow]
        m, speed, extra = _margins(blend, limits, middle, theta)
        ms.append(m.reshape(middle.size, theta.size, -1))
        speeds.append(speed.reshape(middle.size, theta.size, -1))
        sigma = np.concatenate([sigma, middle])
        least = np.concatenate([least, extra])
        order = np.argsort(sigma, kind="stable")
        sigma, least = sigma[order], least[order]
        ms, speeds = [np.concatenate(ms)[order]], [np.concatenate(speeds)[order]]
    n = ms[0].shape[-1]
    return sigma, ms[0].reshape(-1, n), speeds[0].reshape(-1, n)


def check_blend(blend: Blend, limits: JointLimits, a_max=None) -> BlendCheck:
    theta = np.arange(ANGLE_SAMPLES) * 2 * np.pi / ANGLE_SAMPLES
    sigma, m, speed = blend_progress_samples(blend, limits, theta)
    k, j = np.unravel_index(int(np.argmin(m)), m.shape)
    shares = (
        (np.nan, np.nan)
        if a_max is None
        else tuple(float(v.max()) for v in blended_acceleration(blend, limits, a_max, sigma, theta))
    )
    return BlendCheck(
        float(speed.min()),
        float(m[k, j]),
        float(sigma[k // ANGLE_SAMPLES]),
        limits.names[j],
        *shares,
    )


def shortest_blend(
    blend: Blend,
    limits: JointLimits,
    relaxed: bool,
    longest: float = 600.0,
    floor: float = 0.01,
    a_max=None,
) -> float | None:
    """The shortest blend time (to 1 %) that passes :func:`check_blend`: searched upwards
    from ``blend.duration`` to ``longest`` where the blend fails (None if none passes), and
    downwards to ``floor`` seconds where it passes (a passing blend's own duration is the
    answer when a 1/1.25 shorter one fails)."""

    def passes(tau: float) -> bool:
        return check_blend(_with_duration(blend, tau), limits, a_max).ok(relaxed)

    tau = blend.duration
    if passes(tau):
        while tau / 1.25 >= floor and passes(tau / 1.25):
            tau /= 1.25
        if tau / 1.25 < floor:
            return tau
        lo, hi = tau / 1.25, tau
    else:
        while not passes(tau):
            tau *= 1.25
            if tau > longest:
                return None
        lo, hi = tau / 1.25, tau
    while hi - lo > 0.01 * hi:
        mid = 0.5 * (lo + hi)
        if passes(mid):
            hi = mid
        else:
            lo = mid
    return hi


def _with_duration(blend: Blend, tau: float) -> Blend:
    start = blend.shape_start
    if start is not None:  # the same slowing-down time: the stop angle is kept
        start = min(1.0, start * blend.duration / tau)
    return Blend(
        blend.source,
        blend.source_period,
        blend.target,
        blend.target_period,
        tau,
        blend.shift,
        start,
    )


#: A stop leaves the shape at least this fraction of the blend.
STOP_SHAPE_FRACTION = 0.2
STOP_ANGLES = 512


def _posture_distance(
    motion: Motion, posture: np.ndarray, limits: JointLimits
) -> tuple[np.ndarray, np.ndarray]:
    """Cycle angles (rad) and the joint-scaled squared distance sum(((f - posture) / dy)^2)
    of ``motion`` to ``posture`` there."""
    theta = np.arange(STOP_ANGLES) * 2 * np.pi / STOP_ANGLES
    f, _, _ = motion.evaluate(theta, 2 * np.pi)
    return theta, (((f - posture) / limits.half_range) ** 2).sum(1)


def stop_angles(
    source: Motion, period: float | None, posture: np.ndarray, limits: JointLimits
) -> np.ndarray:
    """The cycle angles (rad) where the source passes closest to ``posture``: the local
    minima of the joint-scaled distance within 50 % of the least value (a symmetric gait
    passes a symmetric posture twice a stride)."""
    theta, cost = _posture_distance(source, posture, limits)
    minima = (cost <= np.roll(cost, 1)) & (cost <= np.roll(cost, -1))
    return theta[minima & (cost <= cost.min() + 0.5 * max(cost.min(), 1e-12))]


def closest_angle(motion: Motion, posture: np.ndarray, limits: JointLimits) -> float:
    """The cycle angle (rad) where ``motion`` passes closest to ``posture`` (joint-scaled)."""
    theta, cost = _posture_distance(motion, posture, limits)
    return float(theta[np.argmin(cost)])


def stopping_blend(
    source: Motion,
    period: float | None,
    target: Motion,
    duration: float,
    angle: float,
    limits: JointLimits,
    field: str,
) -> Blend:
    """A blend from a periodic source into a posture that stops the source where it passes
    closest to the posture: from cycle angle ``angle`` at the switch, the tempo falls to 0
    over the part of the blend that advances the phase by exactly Delta to the next stop
    angle (a smoothstep fall advances it by w tau_stop / 2), then the shape moves to the
    posture. Raises a one-line error where the blend is too short to stop there."""
    w = source.angular_frequency(period)
    ahead = np.mod(stop_angles(source, period, target.a0, limits) - angle, 2 * np.pi)
    delta = float(ahead.min())
    start = 2 * delta / (w * duration)
    if start > 1 - STOP_SHAPE_FRACTION:
        needed = 2 * delta / (w * (1 - STOP_SHAPE_FRACTION))
        raise CpgtoolError(
            f"the blend of {duration:g} s into {target.name!r} is too short to "
            f"stop {source.name!r} where it passes closest to it ({delta:.3g} "
            f"rad of its cycle ahead); the shortest blend that works here is "
            f"{needed:.3g} s",
            field=field,
        )
    return Blend(source, period, target, None, duration, 0.0, start)


def require_blend_playable(
    blend: Blend, limits: JointLimits, relaxed: bool, field: str, a_max=None
) -> BlendCheck:
    """Raise a one-line error naming the segment (``field``) and the shortest blend that
    works where the blended target breaks the speed limit, or condition (16) with eq. (11),
    or (with ``a_max``) the bounded-acceleration model's margins."""
    report = check_blend(blend, limits, a_max)
    if report.ok(relaxed):
        return report
    if report.speed_margin <= 0:
        what = f"its target's speed exceeds the limit by {-report.speed_margin:.3g} rad/s"
    elif not report.acceleration_fits:
        what = (
            f"its target's |f''| reaches {report.acceleration_share:.3g} of a_max (at most "
            f"{ACCELERATION_SHARE:g} fits), its speed {report.envelope_share:.3g} of the "
            f"braking envelope (at most {ENVELOPE_SHARE:g})"
        )
    else:
        what = (
            f"it breaks condition (16) at joint {report.joint} (margin "
            f"{report.condition16_margin:.3g} at blend progress {report.sigma:.2f})"
        )
    shortest = shortest_blend(blend, limits, relaxed, a_max=a_max)
    hint = (
        f"the shortest blend that works is {shortest:.3g} s"
        if shortest is not None
        else "no blend up to 600 s works"
    )
    raise CpgtoolError(
        f"the blend of {blend.duration:g} s from {blend.source.name!r} to "
        f"{blend.target.name!r}: {what}; {hint}",
        field=field,
    )
