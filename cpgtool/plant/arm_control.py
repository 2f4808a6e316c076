"""Joint-space computed torque for a fixed-base arm: the inverse dynamics of the reference
(pinocchio's RNEA) and the URDF's joint damping and friction as feedforward, plus PD on the
joint error, within the effort limits; with a ``tool`` frame, the load the arm carries is
estimated online and fed forward too.

**Load estimation.** The torque the arm really took over a step, less what the model says
that step needed, r = u_applied - RNEA(q, qd, qdd) - losses(qd) (qdd from two consecutive
measured rates; the plant integrates qd_next = qd + dt qdd, so r is 0 on the model), is
fitted by recursive least squares (forgetting over LOAD_MEMORY s) to two loads the model
misses: a point mass m at the tool frame (its torque m J^T (a_tool - g), J the tool's
translation Jacobian, a_tool its acceleration) and a scale s of every link's inertia (s
RNEA(q, qd, qdd)). Both are linear in the estimate, and the estimate enters only the
feedforward, m J^T (a_ref - g) + s RNEA(q_ref, qd_ref, qdd_ref) along the reference: no
measured acceleration is fed back, so the loop stays the PD's. It works on delayed samples:
the command it pairs with is the one applied ``delay`` steps ago.

**Gains that follow the load.** The PD gains are designed for the model's inertia (the
bandwidth rule, the delay's stability limit); a load the model misses raises the inertia
each joint meets, which lowers the loop's bandwidth and damping by its square root: a 2 kg
payload at the iiwa's flange makes A6's inertia 4.1 times the model's (A5's 2.4), and
its loop a lightly damped 2.4 Hz mode that rings for a second after every jolt. So each
joint's kp and kd are scaled by its inertia with the estimate over the model's, (1 + s) +
m (J^T J)_jj / M_jj along the reference (J the tool's translation Jacobian, M the mass
matrix): the loop keeps the bandwidth and damping, and the delay margin, it was designed
with."""

from __future__ import annotations

from collections import deque

import casadi as ca
import numpy as np
import pinocchio as pin

from cpgtool.engine.compiled import CFunction, VMFunction, compiled_callables
from cpgtool.plant.measurement import Measured
from cpgtool.plant.mujoco_model import Plant, fixed_base_plant
from cpgtool.plant.reference import JointReference
from cpgtool.plant.servo_gains import ServoGains
from cpgtool.plant.settings import PlantSettings
from cpgtool.robots.dynamics import CasadiDynamics
from cpgtool.robots.shipped import urdf_path


def arm_plant(
    library, model: pin.Model, settings: PlantSettings, frame: str, q0, postures
) -> Plant:
    """The MuJoCo plant of a library's arm (its URDF, the library's joints actuated, its held
    joints held) with the ``[plant]`` settings' servo, its gains from the settings or the
    bandwidth rule at q0, held stable at the delay over ``postures``; ``frame`` is the tool."""
    g = ServoGains.from_settings(settings, model, q0, np.arange(model.nv), postures)
    return fixed_base_plant(
        urdf_path(library.urdf()),
        g.kp,
        g.kd,
        frames=(frame,),
        timestep=settings.timestep,
        joints=tuple(model.names[1:]),
        held=library.metadata.get("held_joints"),
        servo=settings.servo,
        unmodelled=settings.unmodelled(),
    )


def inverse_dynamics(
    model: pin.Model, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
) -> np.ndarray:
    """RNEA along samples (N, nv): the joint torques that produce qdd at (q, qd)."""
    data = model.createData()
    out = np.empty_like(q)
    for k in range(q.shape[0]):
        out[k] = pin.rnea(model, data, q[k], qd[k], qdd[k])
    return out


#: s: how long the load estimate remembers (the forgetting factor of its least squares)
LOAD_MEMORY = 2.0
#: the initial covariance of the load estimate (kg^2 and scale^2)
LOAD_PRIOR = 100.0
#: the range of the gains' load factor (a wild estimate cannot switch the servo off or
#: raise its gains beyond what any plausible load needs)
GAIN_FACTOR_RANGE = (0.5, 10.0)


#: rad/s: the speed over which the feedforward's Coulomb friction turns from one sign to the
#: other (tanh), so it stays smooth where a joint reverses.
FRICTION_SPEED = 0.01


def joint_loss_torques(model: pin.Model, qd, tanh=np.tanh, constant=np.asarray):
    """The URDF's joint damping and Coulomb friction (``<dynamics>``, pinocchio's
    ``damping`` and ``friction``) at joint rates qd (N, nv): d qd + f tanh(qd / 0.01); with
    ``tanh=ca.tanh`` and ``constant=ca.DM`` the same of a CasADi column qd."""
    damping, friction = constant(np.asarray(model.damping)), constant(np.asarray(model.friction))
    return damping * qd + friction * tanh(qd / FRICTION_SPEED)


class ComputedTorque:
    """tau = RNEA(q_ref, qd_ref, qdd_ref) + losses(qd_ref) + kp (q_ref - q) + kd (qd_ref - qd),
    clipped to the effort limits by the plant's actuators."""

    def __init__(
        self,
        plant: Plant,
        model: pin.Model,
        reference: JointReference,
        *,
        tool: str | None = None,
        delay_steps: int = 0,
    ):
        self.plant = plant
        self.reference = reference
        rnea = inverse_dynamics(model, reference.q, reference.qd, reference.qdd)
        self.feedforward = rnea + joint_loss_torques(model, reference.qd)
        self._model, self._data = model, model.createData()
        self._tool = model.getFrameId(tool) if tool and plant.explicit else None
        self._delay = delay_steps
        self._dt = plant.timestep
        if self._tool is not None:
            # along the reference, per unit estimate: each load's feedforward, and a unit
            # point mass's share of each joint's inertia (the gains' load factor)
            per_mass, share = [], []
            g = model.gravity.linear
            for q, v, a in zip(reference.q, reference.qd, reference.qdd, strict=True):
                J, acc = self._tool_kinematics(q, v, a)
                per_mass.append(J.T @ (acc - g))
                share.append(np.einsum("ij,ij->j", J, J) / np.diag(pin.crba(model, self._data, q)))
            self._per_load = np.stack([np.array(per_mass), rnea], axis=-1)  # (N, nv, 2)
            #: (J^T J)_jj / M_jj: what a unit mass at the tool adds to each joint's inertia
            self._unit_mass_inertia = np.array(share)
        #: the load estimate's step, generated and compiled at its first use (in the loop:
        #: a run refused up front compiles nothing)
        self._step: CFunction | VMFunction | None = None
        self.initial_state(0)

    def gain_factor(self, k: int) -> np.ndarray:
        """Per joint, the inertia with the load estimate over the model's at sample k, in
        GAIN_FACTOR_RANGE: (1 + s) + m (J^T J)_jj / M_jj."""
        mass, scale = max(self.load[0], 0.0), self.load[1]
        factor = 1.0 + scale + mass * self._unit_mass_inertia[k]
        lo, hi = GAIN_FACTOR_RANGE
        return np.minimum(np.maximum(factor, lo), hi)  # np.clip's numbers, a tenth of its cost

    def _tool_kinematics(self, q, qd, qdd) -> tuple[np.ndarray, np.ndarray]:
        """The tool frame's translation Jacobian J (3, nv) and acceleration (world axes)."""
        m, d = self._model, self._data
        pin.forwardKinematics(m, d, q, qd, qdd)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        a = pin.getFrameClassicalAcceleration(m, d, self._tool, frame).linear
        return pin.getFrameJacobian(m, d, self._tool, frame)[:3], a

    def initial_state(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        self.load = np.zeros(2)  # (kg at the tool, inertia scale - 1): none until measured
        self._info = np.eye(2) / LOAD_PRIOR  # the estimate's information matrix, P^-1
        self._applied: deque[np.ndarray] = deque(maxlen=self._delay + 1)
        self._previous: tuple[np.ndarray, np.ndarray] | None = None
        return self.plant.full_state(self.reference.q[k], self.reference.qd[k])

    def apply(self, k: int, seen: Measured, ctrl: np.ndarray) -> None:
        p, ref = self.plant, self.reference
        q, qd = seen.qpos[p.qpos_index], seen.qvel[p.dof_index]
        tau = self.feedforward[k]
        kp = kd = None  # the plant's
        if self._tool is not None:
            self._estimate(q, qd)
            tau = tau + self._per_load[k] @ self.load
            factor = self.gain_factor(k)
            kp, kd = p.kp * factor, p.kd * factor
        p.drive(ctrl, ref.q[k], ref.qd[k], tau, q, qd, kp, kd)
        if self._tool is not None:
            self._applied.append(np.minimum(np.maximum(ctrl, -p.effort_limit), p.effort_limit))

    def _estimate(self, q: np.ndarray, qd: np.ndarray) -> None:
        """One recursive least-squares update from the step between the last two measured
        samples (each joint's residual an equation): one generated call
        (:func:`_load_step_function`)."""
        if self._previous is not None and len(self._applied) == self._delay + 1:
            q0, qd0 = self._previous
            if self._step is None:
                model = self._model
                name = model.frames[self._tool].name
                (self._step,) = compiled_callables(
                    "arm_load_estimate", [_load_step_function(model, name, self._dt)]
                )
            step = self._step
            step.inputs[0][:], step.inputs[1][:], step.inputs[2][:] = q0, qd0, qd
            step.inputs[3][:] = self._applied[0]
            step.inputs[4][:] = self._info.ravel(order="F")
            step.inputs[5][:] = self.load
            step()
            self._info = step.outputs[0].reshape(2, 2, order="F").copy()
            self.load = step.outputs[1].copy()
        self._previous = (q.copy(), qd.copy())


def _load_step_function(model: pin.Model, tool: str, dt: float) -> ca.Function:
    """(q0, qd0, qd, applied, info, load) -> (info, load): one step of the arm's load estimate.
    The model's torque at (q0, qd0, qdd = (qd - qd0) / dt) is its inverse dynamics plus the
    joints' losses; the residual of the torque applied then, against two regressors: a unit
    point mass at the tool, J^T (a_tool - g) (the tool point's classical acceleration), and
    the model's torque itself (an inertia scale). Information form: R = forget info + X^T X,
    load + R^-1 X^T (residual - X load) (Cramer's rule)."""
    dyn = CasadiDynamics(model)
    kin = dyn.kinematics
    q0 = ca.SX.sym("q0", model.nq)
    qd0 = ca.SX.sym("qd0", model.nv)
    qd = ca.SX.sym("qd", model.nv)
    applied = ca.SX.sym("applied", model.nv)
    info = ca.SX.sym("info", 2, 2)
    load = ca.SX.sym("load", 2)
    qdd = (qd - qd0) / dt
    losses = joint_loss_torques(model, qd0, ca.tanh, ca.DM)
    model_tau = dyn.inverse_dynamics(q0, qd0, qdd) + losses
    _, p = kin.placement(q0, tool)
    J = ca.jacobian(p, q0)
    acc = J @ qdd + ca.jacobian(J @ qd0, q0) @ qd0
    X = ca.horzcat(J.T @ (acc - ca.DM(np.array(model.gravity.linear))), model_tau)
    R = (1.0 - dt / LOAD_MEMORY) * info + X.T @ X
    g = X.T @ (applied - model_tau - X @ load)
    det = R[0, 0] * R[1, 1] - R[0, 1] * R[1, 0]
    new_load = (
        load + ca.vertcat(R[1, 1] * g[0] - R[0, 1] * g[1], R[0, 0] * g[1] - R[1, 0] * g[0]) / det
    )
    return ca.Function("arm_load_estimate", [q0, qd0, qd, applied, info, load], [R, new_load])
