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
is not changed.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from cpgtool.plant.smoothstep import smoothstep

#: m per rad: the weight of the foot's pitch against its height
PITCH_WEIGHT = 0.3
#: m: the damping of the least-squares step
DAMPING = 0.03
#: m: the reference foot's height above the floor below which the hold fades out
FADE_HEIGHT = 0.01
#: Newton steps per control step
ITERATIONS = 2
#: the task rows of a frame Jacobian (linear z, angular y)
_ROWS = np.array([2, 4])


class SwingFootHold:
    """See the module docstring. ``feet``: the foot frames; ``legs``: per foot, the
    pinocchio configuration (= velocity) indices of its leg's joints."""

    def __init__(
        self, model: pin.Model, feet: tuple[str, ...], legs: list[np.ndarray], gain: float
    ):
        if model.nq != model.nv:
            raise ValueError("the swing foot hold needs one configuration value per joint")
        self.model, self.data = model, model.createData()
        self._feet = [model.getFrameId(f) for f in feet]
        self._legs = legs
        self.gain = gain
        self._weights = np.array([1.0, PITCH_WEIGHT])
        self._lower, self._upper = model.lowerPositionLimit, model.upperPositionLimit

    def setpoint(self, q_ref: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The setpoint (pinocchio q) for the reference q_ref and the measured q."""
        m, d = self.model, self.data
        pin.framesForwardKinematics(m, d, q_ref)
        goals = [_height_and_pitch(d.oMf[f]) for f in self._feet]
        out = q_ref
        for leg, frame, goal in zip(self._legs, self._feet, goals, strict=True):
            weight = self.gain * float(smoothstep(np.array(goal[0] / FADE_HEIGHT)))
            if weight < 1e-9:  # on the floor (a stance foot's height is 0 up to rounding)
                continue
            moved = q.copy()
            moved[leg] = q_ref[leg]
            for _ in range(ITERATIONS):
                pin.computeJointJacobians(m, d, moved)
                pin.updateFramePlacements(m, d)
                residual = self._weights * (goal - _height_and_pitch(d.oMf[frame]))
                J = pin.getFrameJacobian(m, d, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                A = self._weights[:, None] * J[np.ix_(_ROWS, leg)]
                moved[leg] += A.T @ np.linalg.solve(A @ A.T + DAMPING**2 * np.eye(2), residual)
            out = out.copy() if out is q_ref else out
            out[leg] = np.clip(
                q_ref[leg] + weight * (moved[leg] - q_ref[leg]), self._lower[leg], self._upper[leg]
            )
        return out


def _height_and_pitch(placement: pin.SE3) -> np.ndarray:
    """(z, pitch) of a frame in the world: its height and its rotation about y."""
    return np.array([placement.translation[2], pin.log3(placement.rotation)[1]])
