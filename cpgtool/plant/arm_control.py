"""Joint-space computed torque for a fixed-base arm: the inverse dynamics of the reference
(pinocchio's RNEA) as feedforward, plus PD on the joint error, within the effort limits."""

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


class ComputedTorque:
    """tau = RNEA(q_ref, qd_ref, qdd_ref) + kp (q_ref - q) + kd (qd_ref - qd), clipped to the
    effort limits by the plant's actuators."""

    def __init__(self, plant: Plant, model: pin.Model, reference: JointReference):
        self.plant = plant
        self.reference = reference
        self.feedforward = inverse_dynamics(model, reference.q, reference.qd, reference.qdd)
        self._ctrl = plant.servo_command(reference.q, reference.qd, self.feedforward)

    def initial_state(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        return self.plant.full_state(self.reference.q[k], self.reference.qd[k])

    def apply(self, k: int, data: mujoco.MjData) -> None:
        data.ctrl[:] = self._ctrl[k]
