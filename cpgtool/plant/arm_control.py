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

import casadi as ca
import numpy as np
import pinocchio as pin

from cpgtool.engine.row_map import RowMap
from cpgtool.plant.controller_tick import TICK_NAME, ControllerTick
from cpgtool.plant.measurement import Measured
from cpgtool.plant.mujoco_model import Plant, fixed_base_plant
from cpgtool.plant.native_rollout import TickCall
from cpgtool.plant.reference import JointReference
from cpgtool.plant.servo_gains import ServoGains
from cpgtool.plant.settings import PlantSettings
from cpgtool.robots.dynamics import CasadiDynamics, model_fingerprint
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


def gain_factor(load, unit_mass_inertia, fmax=np.maximum, fmin=np.minimum):
    """Per joint, the inertia with the load estimate (mass at the tool, inertia scale - 1)
    over the model's, in GAIN_FACTOR_RANGE: (1 + s) + max(m, 0) (J^T J)_jj / M_jj; with
    ``fmax=ca.fmax`` and ``fmin=ca.fmin`` the same of CasADi symbols."""
    mass, scale = fmax(load[0], 0.0), load[1]
    factor = 1.0 + scale + mass * unit_mass_inertia
    lo, hi = GAIN_FACTOR_RANGE
    return fmin(fmax(factor, lo), hi)


class ComputedTorque:
    """tau = RNEA(q_ref, qd_ref, qdd_ref) + losses(qd_ref) + kp (q_ref - q) + kd (qd_ref - qd),
    clipped to the effort limits by the plant's actuators.

    Its step is one generated function (:meth:`_tick_function`, a
    :class:`~cpgtool.plant.controller_tick.ControllerTick`): the load estimate's update, the
    feedforward with the estimate, the gains that follow it, the servo's command and the
    delay line of the applied torques the estimate pairs with its samples. Along the
    reference, computed ahead in generated code a block of rows a call
    (:class:`~cpgtool.engine.row_map.RowMap`): the feedforward and, with a tool, each
    load's feedforward per unit estimate and a unit point mass's share of each joint's
    inertia. The closed loop runs the step in compiled blocks
    (:mod:`cpgtool.plant.native_rollout`); ``apply`` calls it once."""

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
        self._model = model
        self._tool = tool if tool and plant.explicit else None
        self._delay = delay_steps
        self._dt = plant.timestep
        key = (
            model_fingerprint(model),
            self._tool,
            delay_steps,
            self._dt,
            plant.servo,
            plant.model.nq,
            plant.model.nv,
            tuple(plant.qpos_index),
            tuple(plant.dof_index),
            np.asarray(plant.effort_limit, dtype=float).tobytes(),
        )
        if key not in _BUILT:  # once per robot and loop in a process (CasADi's symbolic work)
            _BUILT[key] = (
                RowMap("arm_reference_rows", _reference_row_function(model, self._tool)),
                self._tick_function(),
            )
        row_map, tick = _BUILT[key]
        rows = row_map.along(reference.q, reference.qd, reference.qdd)
        self.feedforward = rows[0]
        table = [reference.q, reference.qd, self.feedforward]
        if self._tool is not None:
            #: per unit estimate, each load's feedforward (N, nv, 2): a unit point mass at
            #: the tool, J^T (a_tool - g), and the model's own inverse dynamics
            self._per_load = np.stack([rows[1], rows[3]], axis=-1)
            #: (J^T J)_jj / M_jj: what a unit mass at the tool adds to each joint's inertia
            self._unit_mass_inertia = rows[2]
            table += [self._per_load[..., 0], self._per_load[..., 1], self._unit_mass_inertia]
        self._tick = ControllerTick(
            "arm_computed_torque",
            tick,
            np.hstack(table),
            np.concatenate([plant.kp, plant.kd]),
            np.zeros(self._state_size),
        )
        #: the step from Python (compiled at its first use: a run refused up front compiles
        #: nothing)
        self.tick_call = TickCall(self._tick)
        self.initial_state(0)

    @property
    def _state_size(self) -> int:
        """load (2), information (4), previous q and qd, the applied torques' line, steps."""
        nv = self._model.nv
        return 0 if self._tool is None else 6 + 2 * nv + (self._delay + 1) * nv + 1

    @property
    def native_tick(self) -> TickCall:
        """The whole step is the tick: the closed loop may run it in compiled blocks."""
        return self.tick_call

    @property
    def load(self) -> np.ndarray:
        """The load estimate (kg at the tool, inertia scale - 1), a view of the step's state."""
        return self._tick.state[:2] if self._tool is not None else np.zeros(2)

    def gain_factor(self, k: int) -> np.ndarray:
        """Per joint, the inertia with the load estimate over the model's at sample k."""
        return gain_factor(self.load, self._unit_mass_inertia[k])

    def initial_state(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """No load measured yet (the estimate 0, its information the prior's), nothing
        applied."""
        state = self._tick.state
        state[:] = 0.0
        if self._tool is not None:
            state[2:6] = (np.eye(2) / LOAD_PRIOR).ravel(order="F")
        return self.plant.full_state(self.reference.q[k], self.reference.qd[k])

    def apply(self, k: int, seen: Measured, ctrl: np.ndarray) -> None:
        self.tick_call(k, seen.qpos, seen.qvel, seen.feet, ctrl)

    def _tick_function(self) -> ca.Function:
        """(qpos, qvel, feet, row, gains, state) -> (ctrl, state): one step (the class
        docstring)."""
        p, model, nv, D = self.plant, self._model, self._model.nv, self._delay
        qpos = ca.SX.sym("qpos", p.model.nq)
        qvel = ca.SX.sym("qvel", p.model.nv)
        feet = ca.SX.sym("feet", 3 * len(p.feet))
        row = ca.SX.sym("row", (3 + (3 if self._tool else 0)) * nv)
        gains = ca.SX.sym("gains", 2 * nv)  # the servo's kp, kd: the run's, not the code's
        state = ca.SX.sym("state", self._state_size)
        q, qd = qpos[list(p.qpos_index)], qvel[list(p.dof_index)]
        q_ref, qd_ref, tau = row[:nv], row[nv : 2 * nv], row[2 * nv : 3 * nv]
        kp, kd = gains[:nv], gains[nv:]
        next_state = state
        if self._tool is not None:
            load, info = state[:2], ca.reshape(state[2:6], 2, 2)
            q0, qd0 = state[6 : 6 + nv], state[6 + nv : 6 + 2 * nv]
            line = state[6 + 2 * nv : 6 + 2 * nv + (D + 1) * nv]
            steps = state[-1]
            # the estimate once the sample before and the torque applied then are at hand
            step = _load_step_function(model, self._tool, self._dt)
            new_info, new_load = step(q0, qd0, qd, line[:nv], info, load)
            ready = steps >= D + 1
            load = ca.if_else(ready, new_load, load)
            info = ca.if_else(ready, new_info, info)
            per_mass, per_scale = row[3 * nv : 4 * nv], row[4 * nv : 5 * nv]
            tau = tau + (per_mass * load[0] + per_scale * load[1])
            factor = gain_factor(load, row[5 * nv : 6 * nv], ca.fmax, ca.fmin)
            kp, kd = kp * factor, kd * factor
        if p.explicit:
            ctrl = tau + kp * (q_ref - q) + kd * (qd_ref - qd)
        else:
            ctrl = q_ref + (tau + kd * qd_ref) / kp
        if self._tool is not None:
            effort = ca.DM(p.effort_limit)
            applied = ca.fmin(ca.fmax(ctrl, -effort), effort)
            next_state = ca.vertcat(load, ca.vec(info), q, qd, line[nv:], applied, steps + 1)
        return ca.Function(TICK_NAME, [qpos, qvel, feet, row, gains, state], [ctrl, next_state])


#: per robot and loop (the model's fingerprint, the tool, the delay, the step, the servo, the
#: plant's coordinates and effort limits): the reference rows' compiled map and the tick
_BUILT: dict[tuple, tuple[RowMap, ca.Function]] = {}


def _reference_row_function(model: pin.Model, tool: str | None) -> ca.Function:
    """(q, qd, qdd) -> the feedforward (inverse dynamics and the joints' losses) and, with a
    tool, J^T (a_tool - g) of a unit point mass there, (J^T J)_jj / M_jj and the inverse
    dynamics alone (the load estimate's inertia scale acts on it)."""
    dyn = CasadiDynamics(model)
    q = ca.SX.sym("q", model.nq)
    qd = ca.SX.sym("qd", model.nv)
    qdd = ca.SX.sym("qdd", model.nv)
    losses = joint_loss_torques(model, qd, ca.tanh, ca.DM)
    rnea = dyn.inverse_dynamics(q, qd, qdd)
    out = [rnea + losses]
    if tool is not None:
        _, point = dyn.kinematics.placement(q, tool)
        J = ca.jacobian(point, q)
        acc = J @ qdd + ca.jacobian(J @ qd, q) @ qd
        per_mass = J.T @ (acc - ca.DM(np.array(model.gravity.linear)))
        mass_matrix = ca.jacobian(rnea, qdd)  # inverse dynamics is affine in qdd
        share = ca.sum1(J * J).T / ca.diag(mass_matrix)
        out += [per_mass, share, rnea]
    return ca.Function("arm_reference_row", [q, qd, qdd], out)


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
