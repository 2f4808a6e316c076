"""Joint position bounds and speed limits (paper eq. 3) and the bounded output map (eq. 4, 6)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.names import check_names


def _vector(value, n: int | None, field: str) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.ndim != 1:
        raise CpgtoolError("expected a number or a list of numbers", field=field)
    if n is not None and arr.size == 1 and n != 1:
        arr = np.full(n, float(arr[0]))
    if n is not None and arr.size != n:
        raise CpgtoolError(f"expected {n} values, got {arr.size}", field=field)
    if not np.all(np.isfinite(arr)):
        raise CpgtoolError("values must be finite (no NaN or inf)", field=field)
    return arr


#: What a joint is: its position in rad (revolute, continuous) or in m (prismatic).
JOINT_KINDS = ("revolute", "prismatic")


def from_shown(values, prismatic) -> np.ndarray:
    """Positions (or speeds) per joint given in degrees for revolute joints and metres for
    prismatic ones (``prismatic`` per joint), in SI units (rad, m)."""
    values = np.asarray(values, dtype=float)
    return np.where(prismatic, values, np.radians(values))


@dataclass(frozen=True)
class JointLimits:
    """Bounds y_min < y < y_max and |ydot| < ydot_max per joint, in SI units: rad and rad/s
    for a revolute joint, m and m/s for a prismatic one (``kinds``); optionally the robot's
    acceleration limits (rad/s^2 or m/s^2: ``acceleration``, from a recipe or a
    joint_limits.yaml), which a schedule's ``a_max = "library"`` plays under."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    names: tuple[str, ...]
    kinds: tuple[str, ...]
    acceleration: np.ndarray | None

    def __init__(
        self,
        lower,
        upper,
        velocity,
        names: Sequence[str] | None = None,
        kinds: Sequence[str] | None = None,
        acceleration=None,
    ):
        lo = _vector(lower, None, "lower")
        n = lo.size
        up = _vector(upper, n, "upper")
        vel = _vector(velocity, n, "velocity_limit")
        if np.any(up <= lo):
            j = int(np.argmax(up <= lo))
            raise CpgtoolError(f"upper bound must exceed lower bound (joint {j})", field="upper")
        if np.any(np.nextafter(lo, np.inf) >= np.nextafter(up, -np.inf)):
            j = int(np.argmax(np.nextafter(lo, np.inf) >= np.nextafter(up, -np.inf)))
            raise CpgtoolError(
                f"joint {j}: the bounds are too close to hold a value strictly inside in float64",
                field="upper",
            )
        if np.any(vel <= 0):
            raise CpgtoolError("speed limits must be positive", field="velocity_limit")
        names = tuple(names) if names is not None else tuple(f"q{i + 1}" for i in range(n))
        if len(names) != n:
            raise CpgtoolError(f"expected {n} joint names, got {len(names)}", field="joint_names")
        check_names(names, what="joint", field="joint_names")
        kinds = tuple(kinds) if kinds is not None else ("revolute",) * n
        if len(kinds) != n or any(k not in JOINT_KINDS for k in kinds):
            raise CpgtoolError(
                f"expected {n} joint kinds of {', '.join(JOINT_KINDS)}", field="joint_kinds"
            )
        acc = None
        if acceleration is not None:
            acc = _vector(acceleration, n, "acceleration_limit")
            if np.any(acc <= 0):
                raise CpgtoolError(
                    "acceleration limits must be positive", field="acceleration_limit"
                )
            acc.setflags(write=False)
        object.__setattr__(self, "acceleration", acc)
        for k, v in (("lower", lo), ("upper", up), ("velocity", vel)):
            v.setflags(write=False)
            object.__setattr__(self, k, v)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "kinds", kinds)

    @property
    def prismatic(self) -> np.ndarray:
        """Per joint, whether it is prismatic (positions in m) rather than revolute (rad)."""
        return np.array([k == "prismatic" for k in self.kinds], dtype=bool)

    def shown(self, values) -> np.ndarray:
        """Positions (or speeds) per joint, last axis, in the units a user reads: degrees for
        revolute joints, metres for prismatic ones (:meth:`unit`); :func:`from_shown` is the
        way back."""
        values = np.asarray(values, dtype=float)
        return np.where(self.prismatic, values, np.degrees(values))

    def unit(self, j: int, rate: bool = False) -> str:
        """The unit :meth:`shown` gives joint ``j`` in: deg or m (deg/s or m/s)."""
        base = "m" if self.kinds[j] == "prismatic" else "deg"
        return base + ("/s" if rate else "")

    @property
    def n(self) -> int:
        return self.lower.size

    @property
    def center(self) -> np.ndarray:
        """y_avg = (y_max + y_min) / 2."""
        return 0.5 * (self.upper + self.lower)

    @property
    def half_range(self) -> np.ndarray:
        """dy = (y_max - y_min) / 2."""
        return 0.5 * (self.upper - self.lower)

    def inner_bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The outermost float64 values strictly inside the bounds: nextafter(lower, +inf),
        nextafter(upper, -inf) and nextafter(velocity, 0). The output map never leaves them."""
        return (
            np.nextafter(self.lower, np.inf),
            np.nextafter(self.upper, -np.inf),
            np.nextafter(self.velocity, 0.0),
        )

    def output(self, s1, s2) -> tuple[np.ndarray, np.ndarray]:
        """The output map y = y_avg + dy tanh(s1), ydot = dv tanh(s2), evaluated as the model
        does (:func:`cpgtool.core.oscillator.output_map`): from the bound-relative distance, rounded
        inwards, at least one ulp strictly inside the bounds."""
        s1, s2 = np.asarray(s1, dtype=float), np.asarray(s2, dtype=float)
        d = self.bound_distance(s1)
        inner_lower, inner_upper, inner_velocity = self.inner_bounds()
        y = np.clip(np.where(s1 >= 0, self.upper - d, self.lower + d), inner_lower, inner_upper)
        return y, np.clip(self.velocity * np.tanh(s2), -inner_velocity, inner_velocity)

    def bound_distance(self, s1) -> np.ndarray:
        """Distance from y(s1) to the nearest bound, dy (1 - |tanh s1|), without cancellation."""
        e = np.exp(-2.0 * np.abs(s1))
        return 2.0 * self.half_range * e / (1.0 + e)
