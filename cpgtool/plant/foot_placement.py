"""Foot placement from the capture point: a walker's step adjusted during the swing under
way, so that a push is caught by where the swinging foot lands (the step a gait family or a
CPG's next stride would only change from the next lift-off).

The reference is joint space; its feet sit where the gait puts them relative to the hip.
Each foot i carries an offset e_i (m, along the floor) of the foot relative to the hip, added
to its leg's joints as the displacement that moves the foot by e_i at the reference's height
and orientation: J_i dq_i = (e_i, 0, 0), J_i the (x, z, pitch) rows of the foot frame's
Jacobian over its leg's three joints at the reference (root fixed).

* **Swing.** The swinging foot's offset goes from its value at lift-off to the target
  e* = ``gain`` (xi - xi_ref) by a quintic smoothstep over the first RAMP_END of the single
  support's expected length; xi = x_c - x_a + xdot_c / omega is the instantaneous capture
  point relative to the stance ankle (omega = sqrt(g / (z_c - z_a))), measured (the delayed
  state) against the reference's (less the stance foot's own offset), filtered over
  FILTER_TIME, held to +-MAX_OFFSET, and frozen after FREEZE of the expected length (no
  change of aim just before touchdown).
* **Stance.** The stance foot's offset decays to 0 by the same smoothstep over the whole
  single support: the body catches up with (or falls back to) the gait over the step that
  follows a placed foot.
* **Double support.** Both offsets are held: the feet are where they landed.

The expected length of a single support is the last one seen (DEFAULT_SWING before any).
The corrected setpoint is held inside the model's joint limits; the CPG's output itself is
not changed (its bounds and speed limits hold as before); the setpoint's rate gets the
offset's rate.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

#: m: the target is held once the reference's swinging foot comes down below this height
FREEZE_HEIGHT = 0.02
#: s: the time constants the swinging foot follows its target with and the stance foot's
#: offset returns to 0 with (critically damped)
SWING_TIME, STANCE_TIME = 0.06, 0.15
#: Newton iterations of the leg's kinematics per step, damped least squares with this
#: damping (m) on the residual (x, z, pitch) weighted so (a leg near its reach keeps its joints
#: and gives up height first, then distance)
IK_ITERATIONS, IK_DAMPING = 2, 0.03
IK_WEIGHTS = np.array([1.0, 0.5, 0.3])
#: s: the first-order filter on the capture point's error
FILTER_TIME = 0.02
#: m: the largest offset of a foot
MAX_OFFSET = 0.2


class FootPlacement:
    """See the module docstring. ``legs`` are, per foot (``feet`` order), the pinocchio
    velocity indices of its leg's joints; ``stance`` and ``double_support`` are the
    reference's (N,) stance foot (1 or 2) and double support, read at the rows the
    controller has reached (a source writes them row by row)."""

    def __init__(
        self,
        model: pin.Model,
        feet: tuple[str, ...],
        legs: list[list[int]],
        stance: np.ndarray,
        double_support: np.ndarray,
        dt: float,
        gain: float,
    ):
        self.model, self.data = model, model.createData()
        self._feet = [model.getFrameId(f) for f in feet]
        self._legs = [np.asarray(v) for v in legs]
        self._q_of = [np.array([_q_index(model, v) for v in leg]) for leg in legs]
        self.stance, self.double_support = stance, double_support
        self.dt, self.gain = dt, gain
        self._alpha = dt / (FILTER_TIME + dt)
        actuated = np.concatenate(self._q_of)
        self._lower = model.lowerPositionLimit[actuated]
        self._upper = model.upperPositionLimit[actuated]
        self._actuated = actuated
        self._rates = np.concatenate(self._legs)
        self.reset(0)

    def reset(self, k: int) -> None:
        """A rollout starts at row k (rows up to k written)."""
        self.offset = np.zeros(len(self._feet))
        self._start = np.zeros(len(self._feet))  # each offset when its ramp began
        self._error = 0.0
        self._target = 0.0
        self._single = False  # in a single support
        self._previous: np.ndarray | None = None
        self._offset_rate = np.zeros(len(self._feet))

    def setpoint(
        self, k: int, q_ref: np.ndarray, qd_ref: np.ndarray, error: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The reference row k (pinocchio q, v) with the feet's offsets applied; ``error``:
        the capture point's (:class:`cpgtool.plant.capture_point.CapturePoint`), measured
        less the reference's, relative to the stance ankle."""
        ds, stance = bool(self.double_support[k]), int(self.stance[k]) - 1
        if ds:
            self._single = False
            self._offset_rate[:] = 0.0
        else:
            swing = 1 - stance
            if not self._single:  # a single support begins
                self._single = True
                self._error = 0.0
                self._target = self.offset[swing]
            if self._aiming(swing, stance, q_ref, qd_ref):
                self._error += self._alpha * (error - self._error)
                self._target = float(np.clip(self.gain * self._error, -MAX_OFFSET, MAX_OFFSET))
            # the swinging foot follows its target, the stance foot's offset returns to 0,
            # each critically damped (continuous rates)
            for foot, goal, time in ((swing, self._target, SWING_TIME), (stance, 0.0, STANCE_TIME)):
                w = 1.0 / time
                acc = w * w * (goal - self.offset[foot]) - 2 * w * self._offset_rate[foot]
                self._offset_rate[foot] += self.dt * acc
                self.offset[foot] += self.dt * self._offset_rate[foot]
        shift = self._joint_offsets(q_ref)
        corrected = q_ref.copy()
        corrected[self._actuated] = np.clip(q_ref[self._actuated] + shift, self._lower, self._upper)
        shift = corrected[self._actuated] - q_ref[self._actuated]
        rate = qd_ref.copy()
        if self._previous is not None:
            rate[self._rates] += (shift - self._previous) / self.dt
        self._previous = shift
        return corrected, rate

    def _aiming(self, swing: int, stance: int, q_ref: np.ndarray, qd_ref: np.ndarray) -> bool:
        """Whether the target still follows the capture point: not once the reference's
        swinging foot comes down through its last FREEZE_HEIGHT above the stance foot."""
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, q_ref, qd_ref)
        f, g = self._feet[swing], self._feet[stance]
        pin.updateFramePlacement(m, d, f)
        pin.updateFramePlacement(m, d, g)
        height = d.oMf[f].translation[2] - d.oMf[g].translation[2]
        falling = (
            pin.getFrameVelocity(m, d, f, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear[2] < 0
        )
        return not (falling and height < FREEZE_HEIGHT)

    def _joint_offsets(self, q_ref: np.ndarray) -> np.ndarray:
        """The leg joints' displacement that puts each foot its offset along the floor from
        where the reference has it relative to the root, at the reference's height and
        orientation (Newton on the leg's kinematics, from the last step's solution)."""
        out = np.zeros(self._actuated.size)
        if not np.any(self.offset):
            return out
        m, d = self.model, self.data
        pin.framesForwardKinematics(m, d, q_ref)
        goals = []
        for i, f in enumerate(self._feet):
            goal = pin.SE3(d.oMf[f])
            goal.translation = goal.translation + np.array([self.offset[i], 0.0, 0.0])
            goals.append(goal)
        q = q_ref.copy()
        if self._previous is not None:
            q[self._actuated] += self._previous
        at = [0]
        for leg in self._legs[:-1]:
            at.append(at[-1] + leg.size)
        for _ in range(IK_ITERATIONS):
            pin.computeJointJacobians(m, d, q)
            pin.updateFramePlacements(m, d)
            for i, f in enumerate(self._feet):
                if self.offset[i] == 0.0 and self._previous is None:
                    continue
                here = d.oMf[f]
                rotation = pin.log3(goals[i].rotation @ here.rotation.T)
                residual = np.array(
                    [*(goals[i].translation - here.translation)[[0, 2]], rotation[1]]
                )
                J = pin.getFrameJacobian(m, d, f, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                A = IK_WEIGHTS[:, None] * J[np.ix_([0, 2, 4], self._legs[i])]
                step = A.T @ np.linalg.solve(
                    A @ A.T + IK_DAMPING**2 * np.eye(3), IK_WEIGHTS * residual
                )
                q[self._q_of[i]] += step
        return q[self._actuated] - q_ref[self._actuated]


def _q_index(model: pin.Model, v_index: int) -> int:
    """The configuration index of a one-dof joint's velocity index."""
    for j in range(1, model.njoints):
        if model.joints[j].idx_v == v_index:
            return int(model.joints[j].idx_q)
    raise ValueError(f"no joint has velocity index {v_index}")


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * x * (10 + x * (-15 + 6 * x))
