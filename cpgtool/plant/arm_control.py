"""Joint-space computed torque for a fixed-base arm: the inverse dynamics of the reference
(pinocchio's RNEA) and the URDF's joint damping and friction as feedforward, plus PD on the
joint error, within the effort limits."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from cpgtool.plant.mujoco_model import Plant
from cpgtool.plant.reference import JointReference


def inverse_dynamics(
    model: pin.Model, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
) -> np.ndarray:
    """RNEA along samples (N, nv): the joint torques that produce qdd at (q, qd)."""
    data = model.createData()
    out = np.empty_like(q)
    for k in range(q.shape[0]):
        out[k] = pin.rnea(model, data, q[k], qd[k], qdd[k])
    return out


#: rad/s: the speed over which the feedforward's Coulomb friction turns from one sign to the
#: other (tanh), so it stays smooth where a joint reverses.
FRICTION_SPEED = 0.01


def joint_loss_torques(model: pin.Model, qd: np.ndarray) -> np.ndarray:
    """The URDF's joint damping and Coulomb friction (``<dynamics>``, pinocchio's
    ``damping`` and ``friction``) at joint rates qd (N, nv): d qd + f tanh(qd / 0.01)."""
    damping, friction = np.asarray(model.damping), np.asarray(model.friction)
    return damping * qd + friction * np.tanh(qd / FRICTION_SPEED)


class ComputedTorque:
    """tau = RNEA(q_ref, qd_ref, qdd_ref) + losses(qd_ref) + kp (q_ref - q) + kd (qd_ref - qd),
    clipped to the effort limits by the plant's actuators."""

    def __init__(self, plant: Plant, model: pin.Model, reference: JointReference):
        self.plant = plant
        self.reference = reference
        self.feedforward = inverse_dynamics(
            model, reference.q, reference.qd, reference.qdd
        ) + joint_loss_torques(model, reference.qd)
        self._ctrl = plant.servo_command(reference.q, reference.qd, self.feedforward)

    def initial_state(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        return self.plant.full_state(self.reference.q[k], self.reference.qd[k])

    def apply(self, k: int, data: mujoco.MjData) -> None:
        data.ctrl[:] = self._ctrl[k]
