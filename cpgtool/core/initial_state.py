"""The oscillator state (s1, s2, phi) from a robot state (y0, ydot0), as ``oscillator.md`` s. 4.

s1 = atanh((y0 - y_avg) / dy), s2 = atanh(ydot0 / dv). A position on or outside a bound, or a
speed at or over its limit, has no preimage: it is refused, or, when the caller passes
``clip_margin``, moved strictly inside by that fraction of the half-range (of dy for positions,
of dv for speeds) with a warning that states the change.

With ``a_max`` (the bounded-acceleration variant) s2 = atanh((ydot0 - m) / r), m and r the
centre and half-width of the braking envelope at y0 (:func:`cpgtool.core.oscillator.
envelope_at`): a speed towards a bound faster than a deceleration a_max / 2 can stop
before it has no preimage either (no bounded acceleration keeps the bound from there), and
is refused or clipped into the envelope the same way.
"""

from __future__ import annotations

import warnings

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.limits import JointLimits
from cpgtool.core.oscillator import STATE_LIMIT, envelope_at


def state_from_robot(
    y0,
    ydot0,
    limits: JointLimits,
    phi0: float = 0.0,
    *,
    clip_margin: float | None = None,
    bounded: bool = True,
    a_max=None,
    field: str = "initial",
) -> np.ndarray:
    """x0 = (s1, s2, phi) for the robot state (y0, ydot0); see the module docstring."""
    n = limits.n
    y = np.broadcast_to(np.asarray(y0, dtype=float), (n,)).copy()
    v = np.broadcast_to(np.asarray(ydot0, dtype=float), (n,)).copy()
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(v)) and np.isfinite(phi0)):
        raise CpgtoolError("initial state must be finite (no NaN or inf)", field=field)
    if not bounded:
        return np.concatenate([y, v, [float(phi0)]])
    if clip_margin is not None and not (0 < clip_margin < 1):
        raise CpgtoolError(f"clip margin must be in (0, 1), got {clip_margin}", field=field)
    r = _inside("position", y, limits.center, limits.half_range, limits, clip_margin, field)
    y_in = limits.center + r * limits.half_range
    if a_max is None:
        middle, half = np.zeros(n), limits.velocity
    else:
        middle, half = envelope_at(y_in, limits.lower, limits.upper, limits.velocity, a_max)
    rv = _inside("speed", v, middle, half, limits, clip_margin, field)
    return np.concatenate([np.arctanh(r), np.arctanh(rv), [float(phi0)]])


def _inside(what, value, middle, half, limits, clip_margin, field) -> np.ndarray:
    """(value - middle) / half, refused on or outside +-1, or clipped (with a warning)."""
    ratio = (value - middle) / half
    bad = np.abs(ratio) >= 1 if clip_margin is None else np.abs(ratio) > 1 - clip_margin
    if not np.any(bad):
        return ratio
    j = int(np.argmax(bad))
    name, unit = ("y", "rad") if what == "position" else ("ydot", "rad/s")
    envelope = what == "speed" and not np.all(middle == 0)
    where = "its braking envelope" if envelope else "its bound"
    inside = "the braking envelope" if envelope else "the bound"
    if clip_margin is None:
        raise CpgtoolError(
            f"initial {what} of joint {limits.names[j]} = {value[j]:.6g} {unit} is on or "
            f"outside {where}; move it inside or allow clipping",
            field=f"{field}.{name}",
        )
    limit = 1 - clip_margin
    ratio[bad] = np.clip(ratio[bad], -limit, limit)
    warnings.warn(
        f"initial {what} of {int(bad.sum())} joint(s) clipped to {clip_margin:g} of the "
        f"half-range inside {inside} (joint {limits.names[j]}: {value[j]:.6g} -> "
        f"{middle[j] + ratio[j] * half[j]:.6g} {unit})",
        RuntimeWarning,
        stacklevel=3,
    )
    return ratio


def checked_state(state, n: int, *, field: str = "initial") -> np.ndarray:
    """An oscillator state (s1, s2, phi) given directly: 2n+1 finite numbers with |s1|, |s2|
    within the range the engine keeps (:data:`cpgtool.core.oscillator.STATE_LIMIT`)."""
    x = np.asarray(state, dtype=float).ravel()
    if x.size != 2 * n + 1 or not np.all(np.isfinite(x)):
        raise CpgtoolError(f"state must be {2 * n + 1} finite numbers", field=field)
    if np.any(np.abs(x[: 2 * n]) > STATE_LIMIT):
        raise CpgtoolError(
            f"|s1| and |s2| must not exceed {STATE_LIMIT:g} (y would be within "
            f"2 dy exp(-{2 * STATE_LIMIT:g}) of a bound)",
            field=field,
        )
    return x
