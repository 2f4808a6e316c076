"""The swinging foot held at the reference's height and pitch in the world.

A walker's reference is joint space: it puts the swinging foot where the gait has it
relative to the hip. When a push or a model error tilts or lowers the body, the same joint
angles put the foot lower and its toe down, and a foot that swings a few centimetres above
the floor strikes it early (after a 20 N s push in walk_L80_T1.7: 0.5 s early, at 2.6 kN,
which threw the robot backwards). Each step, for each foot the load shares say swings, its
leg's setpoint is corrected by the displacement that brings the foot, at the measured
configuration, to the reference's height above the floor and pitch (along the floor the
foot is left free: where it lands is the gait's):

    r = W [z_ref - z(q), theta_ref - theta(q)],   A = W J_(z, theta)(q)[:, leg]
    dq = A^T (A A^T + lambda^2 I)^-1 r      (two Newton steps from the measured q)
    q_set = q_ref + gain * dq

J the foot frame's Jacobian (world-aligned), W = diag(1, PITCH_WEIGHT) (m per rad), lambda =
DAMPING: a leg near its reach gives up the foot's pitch before its height and moves little.
The rate setpoint stays the reference's (a differenced correction would differentiate the
measurement's noise). The corrected setpoint is held inside the model's joint limits; the
reference itself (the CPG's output, its bounds and speed limits) is not changed.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

#: m per rad: the weight of the foot's pitch against its height
PITCH_WEIGHT = 0.3
#: m: the damping of the least-squares step
DAMPING = 0.03
#: Newton steps per control step
ITERATIONS = 2
#: the task rows of a frame Jacobian (linear z, angular y)
_ROWS = np.array([2, 4])


class SwingFootHold:
    """See the module docstring. ``feet``: the foot frames, in the order of the load shares;
    ``legs``: per foot, the pinocchio configuration (= velocity) indices of its leg's joints;
    ``swinging``: the largest load share a swinging foot has."""

    def __init__(
        self,
        model: pin.Model,
        feet: tuple[str, ...],
        legs: list[np.ndarray],
        gain: float,
        swinging: float,
    ):
        if model.nq != model.nv:
            raise ValueError("the swing foot hold needs one configuration value per joint")
        self.model, self.data = model, model.createData()
        self._feet = [model.getFrameId(f) for f in feet]
        self._legs = legs
        self.gain, self.swinging = gain, swinging
        self._weights = np.array([1.0, PITCH_WEIGHT])
        self._lower, self._upper = model.lowerPositionLimit, model.upperPositionLimit

    def setpoint(self, shares: np.ndarray, q_ref: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The setpoint (pinocchio q) for the reference q_ref and the measured q."""
        swinging = [i for i, share in enumerate(shares) if share <= self.swinging]
        if not swinging:
            return q_ref
        m, d = self.model, self.data
        pin.framesForwardKinematics(m, d, q_ref)
        goals = [_height_and_pitch(d.oMf[self._feet[i]]) for i in swinging]
        out = q_ref.copy()
        for i, goal in zip(swinging, goals, strict=True):
            leg, frame = self._legs[i], self._feet[i]
            moved = q.copy()
            for _ in range(ITERATIONS):
                pin.computeJointJacobians(m, d, moved)
                pin.updateFramePlacements(m, d)
                residual = self._weights * (goal - _height_and_pitch(d.oMf[frame]))
                J = pin.getFrameJacobian(m, d, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                A = self._weights[:, None] * J[np.ix_(_ROWS, leg)]
                moved[leg] += A.T @ np.linalg.solve(A @ A.T + DAMPING**2 * np.eye(2), residual)
            out[leg] = np.clip(
                q_ref[leg] + self.gain * (moved[leg] - q[leg]), self._lower[leg], self._upper[leg]
            )
        return out


def _height_and_pitch(placement: pin.SE3) -> np.ndarray:
    """(z, pitch) of a frame in the world: its height and its rotation about y."""
    return np.array([placement.translation[2], pin.log3(placement.rotation)[1]])
