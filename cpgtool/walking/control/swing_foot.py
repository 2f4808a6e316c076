"""The swinging foot held at the reference's height and pitch in the world.

A walker's reference is joint space: it puts the swinging foot where the gait has it
relative to the hip. When a push or a model error tilts or lowers the body, the same joint
angles put the foot lower and its toe down, and a foot that swings a few centimetres above
the floor strikes it early (after a 20 N s push in walk_L80_T1.7: 0.5 s early, at 2.6 kN,
which threw the robot backwards). Each step, each leg whose foot the reference has above
the floor gets its setpoint corrected by the displacement that brings the foot, on the
measured body (root) with the reference's leg angles, back to the reference's height and
pitch in the world (along the floor the foot is left free: where it lands is the gait's):

    q0 = the measured configuration with the leg's joints the reference's
    r = W [z_ref - z(q), theta_ref - theta(q)],   A = W J_(z, theta)(q)[:, leg]
    dq = A^T (A A^T + lambda^2 I)^-1 r      (two Newton steps from q0)
    q_set = q_ref + gain * s(z_ref / FADE_HEIGHT) * dq

J the foot frame's Jacobian (world-aligned), W = diag(1, PITCH_WEIGHT) (m per rad), lambda =
DAMPING (a leg near its reach gives up the foot's pitch before its height and moves little),
s the quintic smoothstep: the correction fades out as the reference's foot comes down to
the floor (at z = 0) and in as it lifts off, so a foot on the floor is never pushed into it
or lifted off it. Only the body's measured pose enters, not the leg's own measured angles:
the correction adds no stiffness to the leg's servo, whose gains are held stable at the
loop's delay (:func:`cpgtool.plant.servo_gains.swing_stable_scale`; fed back through the
leg's own angles, the hold doubled the swinging ankle's stiffness and 5 ms of delay made
it oscillate at 20 Hz). The rate setpoint stays the reference's (a differenced correction
would differentiate the measurement's noise). The corrected setpoint is held inside the
model's joint limits; the reference itself (the CPG's output, its bounds and speed limits)
is not changed. The whole setpoint is one CasADi function of (q_ref, q, shift) on the model's
symbolic kinematics, compiled (a planar walker: the foot's pitch is its rotation about y).

Step adjustment: each foot can also be asked to land ``shift`` (m, world x) further along
the floor (the controller's ``step_feedback`` times the capture point's error, see
:meth:`cpgtool.walking.control.walker_control.WalkerController._tick_function`, its step
shift): from the corrected
setpoint, two more damped least-squares steps on the foot's (x, z, pitch) rows move it by
the shift and keep its height and pitch. With no shift the residual, and the step, are
exactly zero.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin

from cpgtool.core.oscillator import smoothstep
from cpgtool.engine.compiled import CFunction, VMFunction, compiled_callables
from cpgtool.robots.kinematics import CasadiKinematics

#: m per rad: the weight of the foot's pitch against its height
PITCH_WEIGHT = 0.3
#: m: the damping of the least-squares step
DAMPING = 0.03
#: m: the reference foot's height above the floor below which the hold fades out
FADE_HEIGHT = 0.01
#: Newton steps per control step
ITERATIONS = 2


class SwingFootHold:
    """See the module docstring. ``feet``: the foot frames; ``legs``: per foot, the
    pinocchio configuration (= velocity) indices of its leg's joints; ``steps``: with the
    step adjustment's shift."""

    def __init__(
        self,
        model: pin.Model,
        feet: tuple[str, ...],
        legs: list[np.ndarray],
        gain: float,
        steps: bool = True,
        function: ca.Function | None = None,
    ):
        if model.nq != model.nv:
            raise ValueError("the swing foot hold needs one configuration value per joint")
        #: the reference feet's heights at the last setpoint (m)
        self.heights = np.zeros(len(feet))
        self.gain = gain
        #: (q_ref, q, shift, gain) -> (setpoint, heights), compiled at its first call (a
        #: walker's controller tick inlines it instead)
        self.function = function or setpoint_function(model, feet, legs, steps)
        self._fn: CFunction | VMFunction | None = None

    def setpoint(
        self, q_ref: np.ndarray, q: np.ndarray, shift: np.ndarray | None = None
    ) -> np.ndarray:
        """The setpoint (pinocchio q) for the reference q_ref and the measured q, each foot
        moved ``shift`` (m, world x) further along the floor."""
        if self._fn is None:
            (self._fn,) = compiled_callables("walker_swing_foot_hold", [self.function])
        fn = self._fn
        fn.inputs[0][:], fn.inputs[1][:] = q_ref, q
        fn.inputs[2][:] = 0.0 if shift is None else shift
        fn.inputs[3][:] = self.gain
        fn()
        self.heights = fn.outputs[1]
        return fn.outputs[0].copy()


def _x_height_and_pitch(kin: CasadiKinematics, q, foot: str):
    """(x, z, pitch) of a frame in the world: its place along the floor, its height and its
    rotation about y."""
    R, p = kin.placement(q, foot)
    return ca.vertcat(p[0], p[2], ca.atan2(R[0, 2], R[0, 0]))


def _height_and_pitch(kin: CasadiKinematics, q, foot: str):
    return _x_height_and_pitch(kin, q, foot)[1:]


def setpoint_function(model: pin.Model, feet, legs, steps: bool) -> ca.Function:
    """(q_ref, q, shift, gain) -> (the setpoint, the reference feet's heights), as in the
    module docstring; without ``steps`` the shift is not used (and costs nothing)."""
    kin = CasadiKinematics(model)
    q_ref = ca.SX.sym("q_ref", model.nq)
    q = ca.SX.sym("q", model.nq)
    shift = ca.SX.sym("shift", len(feet))
    gain = ca.SX.sym("gain")
    W = ca.DM([1.0, PITCH_WEIGHT])
    out = ca.SX(q_ref)
    heights = []
    for i, (foot, leg) in enumerate(zip(feet, legs, strict=True)):
        leg = [int(i) for i in leg]
        goal = _height_and_pitch(kin, q_ref, foot)
        moved = ca.SX(q)
        moved[leg] = q_ref[leg]
        for _ in range(ITERATIONS):
            residual = W * (goal - _height_and_pitch(kin, moved, foot))
            J = kin.jacobian(moved, foot)
            A = ca.diag(W) @ J[[2, 4], leg]
            step = A.T @ ca.solve(A @ A.T + DAMPING**2 * ca.DM.eye(2), residual)
            moved[leg] = moved[leg] + step
        weight = gain * smoothstep(goal[0] / FADE_HEIGHT)
        lower = ca.DM(model.lowerPositionLimit[leg])
        upper = ca.DM(model.upperPositionLimit[leg])
        corrected = q_ref[leg] + weight * (moved[leg] - q_ref[leg])
        # along the floor: the foot moved by shift, its height and pitch kept (Newton steps
        # from there; with no shift the residual, and the step, are exactly zero)
        if steps:
            at = ca.SX(q)
            at[leg] = corrected
            W3 = ca.DM([1.0, 1.0, PITCH_WEIGHT])
            target = _x_height_and_pitch(kin, at, foot) + ca.vertcat(shift[i], 0.0, 0.0)
            for _ in range(ITERATIONS):
                residual = W3 * (target - _x_height_and_pitch(kin, at, foot))
                A = ca.diag(W3) @ kin.jacobian(at, foot)[[0, 2, 4], leg]
                step = A.T @ ca.solve(A @ A.T + DAMPING**2 * ca.DM.eye(3), residual)
                at[leg] = at[leg] + step
            corrected = at[leg]
        out[leg] = ca.fmin(ca.fmax(corrected, lower), upper)
        heights.append(goal[0])
    return ca.Function("swing_foot_setpoint", [q_ref, q, shift, gain], [out, ca.vertcat(*heights)])
