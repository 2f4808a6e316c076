"""Forward kinematics in CasADi generated from a pinocchio model (any chain of revolute or
prismatic one-degree-of-freedom joints), so optimisation problems and pinocchio share one
source of truth: the URDF. Tests hold the two to 1e-9."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin


def _skew(a):
    return ca.vertcat(
        ca.horzcat(0, -a[2], a[1]), ca.horzcat(a[2], 0, -a[0]), ca.horzcat(-a[1], a[0], 0)
    )


def axis_rotation(axis: np.ndarray, angle):
    """Rodrigues' rotation about a unit axis by a (symbolic) angle."""
    K = _skew(ca.DM(axis))
    return ca.DM.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K)


class CasadiKinematics:
    """Symbolic frame placements and Jacobians of a pinocchio model.

    ``placement(q, frame)`` gives (R, p) of a frame in the world; ``jacobian(q, frame)`` the 6 x nv
    Jacobian in pinocchio's LOCAL_WORLD_ALIGNED convention (linear velocity of the frame origin,
    then angular velocity, both in world axes).
    """

    def __init__(self, model: pin.Model):
        self.model = model
        self._joints = []
        for i in range(1, model.njoints):
            jm = model.joints[i]
            if jm.nq != 1 or jm.nv != 1:
                raise ValueError(f"joint {model.names[i]} is not a one-dof joint")
            jd = jm.createData()
            jm.calc(jd, np.zeros(1))
            S = np.array(jd.S).reshape(6)
            kind = "revolute" if np.linalg.norm(S[3:]) > 0.5 else "prismatic"
            axis = S[3:] if kind == "revolute" else S[:3]
            M = model.jointPlacements[i]
            self._joints.append(
                dict(
                    parent=model.parents[i],
                    R=np.array(M.rotation),
                    p=np.array(M.translation),
                    axis=axis,
                    kind=kind,
                    iq=jm.idx_q,
                    iv=jm.idx_v,
                )
            )

    @property
    def nq(self) -> int:
        return self.model.nq

    def joint_placements(self, q):
        """World placements (R, p) of every joint, index 0 being the universe."""
        out = [(ca.DM.eye(3), ca.DM.zeros(3))]
        for j in self._joints:
            R0, p0 = out[j["parent"]]
            R = R0 @ ca.DM(j["R"])
            p = p0 + R0 @ ca.DM(j["p"])
            qi = q[j["iq"]]
            if j["kind"] == "revolute":
                R = R @ axis_rotation(j["axis"], qi)
            else:
                p = p + R @ ca.DM(j["axis"]) * qi
            out.append((R, p))
        return out

    def frame_id(self, frame: str) -> int:
        if not self.model.existFrame(frame):
            raise KeyError(f"no frame {frame!r} in model {self.model.name}")
        return self.model.getFrameId(frame)

    def placement(self, q, frame: str):
        f = self.model.frames[self.frame_id(frame)]
        R0, p0 = self.joint_placements(q)[f.parentJoint]
        return R0 @ ca.DM(np.array(f.placement.rotation)), p0 + R0 @ ca.DM(
            np.array(f.placement.translation)
        )

    def jacobian(self, q, frame: str):
        f = self.model.frames[self.frame_id(frame)]
        placements = self.joint_placements(q)
        _, p = self.placement(q, frame)
        J = ca.SX.zeros(6, self.model.nv) if isinstance(q, ca.SX) else ca.MX.zeros(6, self.model.nv)
        i = f.parentJoint
        while i > 0:
            j = self._joints[i - 1]
            R, pj = placements[i]
            a = R @ ca.DM(j["axis"])
            if j["kind"] == "revolute":
                J[:3, j["iv"]] = ca.cross(a, p - pj)
                J[3:, j["iv"]] = a
            else:
                J[:3, j["iv"]] = a
            i = j["parent"]
        return J

    def functions(self, frame: str) -> tuple[ca.Function, ca.Function]:
        """(fk: q -> (p, R), jac: q -> J) as CasADi Functions for one frame."""
        q = ca.SX.sym("q", self.nq)
        R, p = self.placement(q, frame)
        fk = ca.Function("frame_placement", [q], [p, R], ["q"], ["p", "R"])
        jac = ca.Function("frame_jacobian", [q], [self.jacobian(q, frame)], ["q"], ["J"])
        return fk, jac


def planar_root(model: pin.Model) -> tuple[str, ...]:
    """The root chain: joints from the world while they move massless links, and the first
    joint that moves a body with mass (x, z, pitch for a planar walker)."""
    root = []
    for j in range(1, model.njoints):
        root.append(model.names[j])
        if model.inertias[j].mass > 0:
            break
    if len(root) < 2:
        raise ValueError("the URDF has no massless planar root chain")
    return tuple(root)
