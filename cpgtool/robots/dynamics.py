"""Inverse dynamics and the centre of mass in CasADi, from the same pinocchio model as
:mod:`cpgtool.robots.kinematics` (any tree of revolute or prismatic one-degree-of-freedom
joints), for controller code generated once and called every tick.

The generalised forces are the Newton-Euler equations of every body projected by its
Jacobians (the principle of virtual work, which is what pinocchio's RNEA computes by
recursion):

    tau = sum_i Jc_i^T m_i (a_c,i - g) + Jw_i^T (I_i alpha_i + omega_i x I_i omega_i)

with c_i the body's centre of mass, Jc_i = dc_i/dq its Jacobian (q and v coincide for these
joints), Jw_i its angular Jacobian, I_i its inertia about c_i in world axes, and the
accelerations a_c = Jc qdd + d(Jc qd)/dq qd, alpha = Jw qdd + d(Jw qd)/dq qd by automatic
differentiation. Tests hold it to pinocchio's RNEA and centre of mass to 1e-9.
"""

from __future__ import annotations

import hashlib

import casadi as ca
import numpy as np
import pinocchio as pin

from cpgtool.robots.kinematics import CasadiKinematics


def model_fingerprint(model: pin.Model) -> str:
    """A digest of what the generated dynamics and kinematics of ``model`` are made from (its
    joints' names, kinds, axes and placements, the bodies' inertias, the frames, the joints'
    damping, friction and limits, gravity): two models with one fingerprint generate the same
    functions, so a process builds them once."""
    h = hashlib.sha256()
    for j in range(model.njoints):
        joint = model.joints[j]
        h.update(f"{model.names[j]}|{joint.shortname()}|{model.parents[j]}|".encode())
        h.update(np.asarray(model.jointPlacements[j].homogeneous).tobytes())
        inertia = model.inertias[j]
        h.update(np.r_[inertia.mass, inertia.lever, np.ravel(inertia.inertia)].tobytes())
    for f in model.frames:
        h.update(f"{f.name}|{f.parentJoint}|{int(f.type)}|".encode())
        h.update(np.asarray(f.placement.homogeneous).tobytes())
    for vector in (
        model.damping,
        model.friction,
        model.lowerPositionLimit,
        model.upperPositionLimit,
        model.velocityLimit,
        model.effortLimit,
        model.gravity.linear,
    ):
        h.update(np.asarray(vector, dtype=float).tobytes())
    return h.hexdigest()


class CasadiDynamics:
    """Symbolic inverse dynamics and centre of mass of a pinocchio model (its own inertias:
    a model whose inertias were changed, e.g. split into parts, gives that model's)."""

    def __init__(self, model: pin.Model):
        self.model = model
        self.kinematics = CasadiKinematics(model)
        self._gravity = np.array(model.gravity.linear)

    def _bodies(self, q):
        """Per body with mass: (mass, centre of mass, rotation, inertia about it in the
        body's axes, angular Jacobian), world axes."""
        kin, model = self.kinematics, self.model
        placements = kin.joint_placements(q)
        out = []
        for i in range(1, model.njoints):
            inertia = model.inertias[i]
            if inertia.mass <= 0 and not np.any(inertia.inertia):
                continue
            R, p = placements[i]
            Jw = ca.SX.zeros(3, model.nv) if isinstance(q, ca.SX) else ca.MX.zeros(3, model.nv)
            j = i
            while j > 0:
                joint = kin._joints[j - 1]
                if joint["kind"] == "revolute":
                    R_j, _ = placements[j]
                    Jw[:, joint["iv"]] = R_j @ ca.DM(joint["axis"])
                j = joint["parent"]
            com = p + R @ ca.DM(np.array(inertia.lever))
            out.append((float(inertia.mass), com, R, np.array(inertia.inertia), Jw))
        return out

    def inverse_dynamics(self, q, v, a):
        """tau(q, v, a) (nv): what pinocchio's ``rnea`` gives, gravity included."""
        g = ca.DM(self._gravity)
        tau = 0
        for mass, com, R, inertia, Jw in self._bodies(q):
            Jc = ca.jacobian(com, q)
            acc = Jc @ a + ca.jacobian(Jc @ v, q) @ v
            omega = Jw @ v
            alpha = Jw @ a + ca.jacobian(Jw @ v, q) @ v
            I_w = R @ ca.DM(inertia) @ R.T
            tau = tau + Jc.T @ (mass * (acc - g))
            tau = tau + Jw.T @ (I_w @ alpha + ca.cross(omega, I_w @ omega))
        return tau

    def center_of_mass(self, q):
        """The whole model's centre of mass (3) at q."""
        bodies = self._bodies(q)
        total = sum(mass for mass, *_ in bodies)
        return sum(mass * com for mass, com, *_ in bodies) / total
