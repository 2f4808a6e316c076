"""Checks of a motion against the bounds (eq. 3), the speed limit, and condition (16).

Condition (16), per joint and phase, in normalised form (divide by dy^2 dv)::

    m(phi) = 1 - ((f - y_avg) / dy)^2 - |f'| / dv  >= 0

m is dimensionless; the report gives its minimum per joint and the phase where it occurs,
located on a dense grid and refined by a bounded scalar search.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion
from cpgtool.core.oscillator import (
    ACCELERATION_ROUNDING,
    ACCELERATION_SHARE,
    ENVELOPE_SHARE,
    envelope_at,
)

DEFAULT_SAMPLES = 4096


@dataclass(frozen=True)
class JointCheck:
    """Worst values of one joint over a period (phases in seconds)."""

    joint: str
    condition16_margin: float  # min of m(phi), dimensionless; >= 0 where (16) holds
    condition16_phase: float
    lower_margin: float  # min of f - y_min (rad)
    upper_margin: float  # min of y_max - f (rad)
    speed_margin: float  # min of dv - |f'| (rad/s)
    peak_speed: float  # max |f'| (rad/s)

    @property
    def inside_bounds(self) -> bool:
        return self.lower_margin > 0 and self.upper_margin > 0 and self.speed_margin > 0

    @property
    def condition16(self) -> bool:
        return self.condition16_margin >= 0


@dataclass(frozen=True)
class MotionCheck:
    motion: str
    period: float | None
    joints: tuple[JointCheck, ...]

    @property
    def inside_bounds(self) -> bool:
        return all(j.inside_bounds for j in self.joints)

    @property
    def condition16(self) -> bool:
        return all(j.condition16 for j in self.joints)

    @property
    def condition16_margin(self) -> float:
        return min(j.condition16_margin for j in self.joints)

    def worst_joint(self) -> JointCheck:
        return min(self.joints, key=lambda j: j.condition16_margin)

    def first_violation(self) -> str | None:
        """A one-line description of the first bound or speed violation, or None."""
        for j in self.joints:
            if j.lower_margin <= 0 or j.upper_margin <= 0:
                return (
                    f"joint {j.joint} leaves its position bounds by "
                    f"{-min(j.lower_margin, j.upper_margin):.4g} rad"
                )
            if j.speed_margin <= 0:
                return (
                    f"joint {j.joint} reaches {j.peak_speed:.4g} rad/s, over its limit "
                    f"by {-j.speed_margin:.4g} rad/s"
                )
        return None


def condition16_margin(f, df, limits: JointLimits) -> np.ndarray:
    """m = 1 - ((f - y_avg)/dy)^2 - |f'|/dv for arrays (N, n)."""
    r = (f - limits.center) / limits.half_range
    return 1.0 - r**2 - np.abs(df) / limits.velocity


def _refined_minimum(motion, limits, T, phi, m):
    """Per joint, the minimum of m over the period: the grid minimum refined by one parabola
    through it and its neighbours (kept only where it lowers the value, checked exactly)."""
    k = np.argmin(m, axis=0)
    cols = np.arange(m.shape[1])
    worst, phase = m[k, cols], phi[k]
    if T is None:
        return worst, phase
    N, h = m.shape[0], T / m.shape[0]
    lo, mid, hi = m[(k - 1) % N, cols], worst, m[(k + 1) % N, cols]
    curv = lo - 2 * mid + hi
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = np.where(curv > 0, 0.5 * (lo - hi) / curv, 0.0)
    cand = phase + np.clip(shift, -1, 1) * h
    for j in cols:
        f, df, _ = motion.evaluate([cand[j]], T)
        value = condition16_margin(f, df, limits)[0, j]
        if value < worst[j]:
            worst[j], phase[j] = value, cand[j] % T
    return worst, phase


def check_motion(
    motion: Motion, limits: JointLimits, period: float | None = None, samples: int = DEFAULT_SAMPLES
) -> MotionCheck:
    """Bounds, speed and condition (16) of a motion played with ``period``."""
    if motion.n_joints != limits.n:
        raise CpgtoolError(
            f"motion has {motion.n_joints} joints, the limits {limits.n}",
            field=f"motions/{motion.name}",
        )
    T = motion.period(period)
    phi = motion.phase_grid(samples, T)
    f, df, _ = motion.evaluate(phi, T)
    m = condition16_margin(f, df, limits)
    worst, phase = _refined_minimum(motion, limits, T, phi, m)
    joints = []
    for j in range(limits.n):
        joints.append(
            JointCheck(
                joint=limits.names[j],
                condition16_margin=float(worst[j]),
                condition16_phase=float(phase[j]),
                lower_margin=float((f[:, j] - limits.lower[j]).min()),
                upper_margin=float((limits.upper[j] - f[:, j]).min()),
                speed_margin=float(limits.velocity[j] - np.abs(df[:, j]).max()),
                peak_speed=float(np.abs(df[:, j]).max()),
            )
        )
    return MotionCheck(motion.name, T, tuple(joints))


def minimum_period(motion: Motion, limits: JointLimits, samples: int = DEFAULT_SAMPLES) -> float:
    """The shortest period at which the motion respects the speed limits:
    T >= T_n max |f_n'| / dv, per joint (``oscillator.md`` section 1)."""
    if motion.is_constant:
        return 0.0
    peak = motion.peak_speed(None, samples)
    return float(motion.nominal_period * np.max(peak / limits.velocity))


@dataclass(frozen=True)
class AccelerationCheck:
    """How much of the bounded-acceleration variant's room a motion uses, per joint: the
    share of the braking envelope its speed takes, max |(f' - m(f)) / r(f)| (at most
    ENVELOPE_SHARE), and of a_max its acceleration takes, max |f''| / a_max (at most
    ACCELERATION_SHARE (1 - ACCELERATION_ROUNDING)); ``margin`` is the smaller room left,
    positive where the variant tracks the motion exactly."""

    motion: str
    period: float | None
    joints: tuple[str, ...]
    envelope_share: np.ndarray
    acceleration_share: np.ndarray
    peak_acceleration: np.ndarray
    acceleration_phase: np.ndarray
    a_max: np.ndarray

    @property
    def margin(self) -> np.ndarray:
        top = ACCELERATION_SHARE * (1 - ACCELERATION_ROUNDING)
        return np.minimum(ENVELOPE_SHARE - self.envelope_share, top - self.acceleration_share)

    @property
    def fits(self) -> bool:
        return bool(np.all(self.margin > 0))


def check_acceleration(
    motion: Motion,
    limits: JointLimits,
    period: float | None,
    a_max,
    samples: int = DEFAULT_SAMPLES,
) -> AccelerationCheck:
    """The acceleration margin of a motion played with ``period`` under ``a_max``."""
    a_max = np.broadcast_to(np.asarray(a_max, dtype=float), (limits.n,))
    T = motion.period(period)
    phi = motion.phase_grid(samples, T)
    f, df, ddf = motion.evaluate(phi, T)
    middle, half = envelope_at(f, limits.lower, limits.upper, limits.velocity, a_max)
    share = np.abs(ddf) / a_max
    k = np.argmax(share, axis=0)
    return AccelerationCheck(
        motion.name,
        T,
        tuple(limits.names),
        np.abs((df - middle) / half).max(axis=0),
        share.max(axis=0),
        np.abs(ddf).max(axis=0),
        phi[k],
        a_max,
    )


def acceleration_minimum_period(
    motion: Motion, limits: JointLimits, a_max, samples: int = DEFAULT_SAMPLES
) -> float | None:
    """The shortest period at which the motion fits :func:`check_acceleration` (to 0.1 %),
    or None when none does (it rests too near a bound: its envelope there is lopsided
    beyond ENVELOPE_SHARE even at rest). The margin grows with the period: f' falls as
    1 / T and f'' as 1 / T^2."""
    if motion.is_constant or motion.nominal_period is None:
        return 0.0 if check_acceleration(motion, limits, None, a_max, samples).fits else None
    T0: float = motion.nominal_period

    def fits(T: float) -> bool:
        return check_acceleration(motion, limits, T, a_max, samples).fits

    hi = T0
    for _ in range(60):
        if fits(hi):
            break
        hi *= 2
    else:
        return None
    lo = hi / 2
    while fits(lo) and lo > 1e-9 * T0:
        hi, lo = lo, lo / 2
    while hi - lo > 1e-3 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    return float(hi)


def require_playable(
    motion: Motion,
    limits: JointLimits,
    period: float | None,
    relaxed: bool,
    field: str,
    a_max=None,
) -> MotionCheck:
    """Raise a clear error when the oscillator cannot track this motion at this period;
    with ``a_max`` (the bounded-acceleration variant), also when its acceleration or its
    speed does not fit :func:`check_acceleration`, naming the shortest period that works."""
    report = check_motion(motion, limits, period)
    problem = report.first_violation()
    if problem:
        raise CpgtoolError(
            f"motion {motion.name!r} at period {report.period}: {problem}", field=field
        )
    if not relaxed and not report.condition16:
        j = report.worst_joint()
        raise CpgtoolError(
            f"motion {motion.name!r} at period {report.period} breaks condition (16) at joint "
            f"{j.joint} (margin {j.condition16_margin:.3g} at phase {j.condition16_phase:.3g} s):"
            f" psi of eq. (11) is undefined there; set cpg.p to use eq. (17)",
            field=field,
        )
    if a_max is not None:
        room = check_acceleration(motion, limits, period, a_max)
        if not room.fits:
            k = int(np.argmin(room.margin))
            shortest = acceleration_minimum_period(motion, limits, a_max)
            works = (
                "no period works: it rests too near a bound for the braking envelope"
                if shortest is None
                else f"the shortest period that fits is {shortest:.4g} s"
            )
            raise CpgtoolError(
                f"motion {motion.name!r} at period {report.period} does not fit the "
                f"acceleration limit at joint {limits.names[k]}: |f''| reaches "
                f"{room.peak_acceleration[k]:.4g} (at phase {room.acceleration_phase[k]:.3g} "
                f"s), {room.acceleration_share[k]:.3g} of a_max = {room.a_max[k]:.4g} (at most "
                f"{ACCELERATION_SHARE:g} fits), its speed {room.envelope_share[k]:.3g} of the "
                f"braking envelope (at most {ENVELOPE_SHARE:g}); {works}",
                field=field,
            )
    return report
