"""What an arm library's builder checks before it keeps a motion: that the CPG can play it at
its nominal period (speed limit, condition (16)) and that the robot can execute it there
(joint torques by RNEA against the URDF's effort limits). A motion that fails is refused
with what would work: the shortest period, or eq. (17), or a slower motion.

The period that condition (16) needs follows from its form (``docs/oscillator.md``): with
r = (f - y_avg) / dy, played with period T the motion's rate is (T_n / T) f_n', so

    1 - r^2 - (T_n / T) |f_n'| / dv >= 0   <=>   T >= T_n |f_n'| / (dv (1 - r^2))

at every phase and joint; the shortest such T is :func:`condition16_period`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cpgtool.core.conditions import acceleration_minimum_period, minimum_period
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion

#: The CPG models a library can be built for (recipe ``[library] cpg_model``): eq. (11)
#: needs condition (16) at the nominal period; eq. (17) (a schedule's ``cpg.p``) does not.
CPG_MODELS = ("eq11", "eq17")


def condition16_period(motion: Motion, limits: JointLimits, samples: int) -> float:
    """The shortest period at which the motion meets condition (16) on ``samples`` phases
    (0 for a posture inside its bounds, inf where a sample sits on a bound)."""
    f, df, _ = motion.evaluate(motion.phase_grid(samples))
    room = 1.0 - ((f - limits.center) / limits.half_range) ** 2
    if np.any(room <= 0):
        return float("inf")
    if motion.is_constant:
        return 0.0
    return float(motion.nominal_period * np.max(np.abs(df) / (limits.velocity * room)))


@dataclass(frozen=True)
class Playability:
    """The figures the builder records of a motion at its nominal period."""

    speed_period: float  # s: shortest period under the speed limits
    condition16_period: float  # s: shortest period meeting (16)
    peak_torque: np.ndarray | None  # N m per joint by RNEA (None: no effort limits)
    gravity_torque: np.ndarray | None  # N m per joint, the motion held still at each sample

    def record(self, limits: JointLimits, effort: np.ndarray | None) -> dict:
        out = {
            "shortest_period_speed_s": self.speed_period,
            "shortest_period_condition16_s": self.condition16_period,
        }
        if self.peak_torque is not None and effort is not None:
            out["peak_torque_nm"] = self.peak_torque.tolist()
            out["peak_torque_over_effort_limit"] = float(np.max(self.peak_torque / effort))
        return out


def effort_limits(model: pin.Model) -> np.ndarray | None:
    """The URDF's effort limits of the model's joints, or None where any is missing (0) or
    unbounded: then no torque is checked."""
    effort = np.array(model.effortLimit, dtype=float)
    if effort.size != model.nv or not np.all(np.isfinite(effort)) or np.any(effort <= 0):
        return None
    return effort


def playability(
    model: pin.Model | None, motion: Motion, limits: JointLimits, samples: int
) -> Playability:
    """The periods the motion needs, and with a model its joint torques (RNEA, the URDF's
    inertias, no payload) at its nominal period."""
    speed = minimum_period(motion, limits, samples)
    tau = grav = None
    if model is not None:
        data = model.createData()
        q, qd, qdd = motion.evaluate(motion.phase_grid(samples if not motion.is_constant else 1))
        zero = np.zeros(model.nv)
        tau = np.zeros(model.nv)
        grav = np.zeros(model.nv)
        for k in range(q.shape[0]):
            tau = np.maximum(tau, np.abs(pin.rnea(model, data, q[k], qd[k], qdd[k])))
            grav = np.maximum(grav, np.abs(pin.rnea(model, data, q[k], zero, zero)))
    return Playability(speed, condition16_period(motion, limits, samples), tau, grav)


def _rounded_up(period: float) -> str:
    return f"{np.ceil(period * 1.01 * 100) / 100:g}"


def refusal(
    motion: Motion,
    limits: JointLimits,
    play: Playability,
    effort: np.ndarray | None,
    cpg_model: str,
) -> tuple[str, str] | None:
    """Why the builder refuses the motion and the recipe key to change, or None."""
    if motion.is_constant:
        T = None
    else:
        T = motion.nominal_period
    if T is not None and play.speed_period >= T:
        j = int(np.argmax(motion.peak_speed(None, 4096) / limits.velocity))
        return (
            f"at its nominal period {T:g} s joint {limits.names[j]} is faster than its speed "
            f"limit; it plays at periods of at least {_rounded_up(play.speed_period)} s "
            "(set nominal_period)",
            "nominal_period",
        )
    if T is not None and cpg_model == "eq11" and play.condition16_period > T:
        return (
            f"at its nominal period {T:g} s it breaks condition (16), so eq. (11) cannot play "
            f"it; it meets (16) at periods of at least {_rounded_up(play.condition16_period)} s "
            "(set nominal_period), or build the library for eq. (17) with [library] "
            'cpg_model = "eq17" and play it with a schedule\'s cpg.p',
            "nominal_period",
        )
    if T is not None and limits.acceleration is not None:
        shortest = acceleration_minimum_period(motion, limits, limits.acceleration)
        if shortest is None or shortest > T:
            return (
                f"at its nominal period {T:g} s it does not fit the robot's acceleration "
                "limits (acceleration_limit_deg or the limits file's max_acceleration) with "
                "the bounded-acceleration model's margins; "
                + (
                    "no period helps: it rests too near a bound (move the path inwards)"
                    if shortest is None
                    else f"it fits at periods of at least {_rounded_up(shortest)} s "
                    "(set nominal_period)"
                ),
                "nominal_period",
            )
    if play.peak_torque is not None and effort is not None:
        over = play.peak_torque / effort
        j = int(np.argmax(over))
        if over[j] > 1.0:
            assert play.gravity_torque is not None
            slower = (
                f"gravity alone needs {play.gravity_torque[j]:.4g} N m, so no period helps: "
                "move the path where the arm can hold itself"
                if play.gravity_torque[j] >= effort[j]
                else "a longer nominal_period lowers the inertial part"
            )
            return (
                f"joint {limits.names[j]} needs {play.peak_torque[j]:.4g} N m (RNEA at the "
                f"nominal period), over its effort limit of {effort[j]:.4g} N m: {slower} "
                "([joints] check_effort = false keeps it)",
                "type" if T is None else "nominal_period",
            )
    return None
