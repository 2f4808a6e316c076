"""The seven-link planar biped of Table III in the paper's coordinates, on a pinocchio model.

Coordinates q = [theta1, theta2, theta3, theta4, theta5, theta0] (``scenarios.md`` section B):
absolute link directions follow from the stance foot, which is flat (a_F = 0) and fixes the
world frame. :func:`to_pinocchio` maps (q, stance foot, stance ankle x) to the configuration of
``robots/biped7.urdf`` (planar root at the hip: x, z, pitch; then hip, knee, ankle of each leg),
symbolically, so velocities and accelerations follow by automatic differentiation.

Zero moment point two ways: eq. (21) with point masses at the link centres (positions from
the pinocchio model, generated into CasADi), and from pinocchio's rate of change of centroidal
momentum with the full link inertias. Joint torques by RNEA on the floating model with the
stance foot's ground wrench solved so that the root carries no force.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from cpgtool.core.limits import JointLimits
from cpgtool.engine.row_map import ROW_BLOCK, RowMap
from cpgtool.robots.kinematics import CasadiKinematics
from cpgtool.robots.shipped import load_model

JOINT_NAMES = ("theta1", "theta2", "theta3", "theta4", "theta5", "theta0")
GRAVITY = 9.81
#: the paper's bounds of [theta1..theta5, theta0] (rad) and its speed limit (rad/s)
LOWER = np.radians([0, 0, 90, 180, 0, 60])
UPPER = np.radians([180, 180, 270, 360, 180, 120])
SPEED_LIMIT = np.radians(180.0)
#: the knee's flexion range (rad), the spec's
KNEE_FLEXION = (np.radians(5.0), np.radians(100.0))


@dataclass(frozen=True)
class BipedGeometry:
    """Table III and the spec's choices (m, kg)."""

    shank: float = 0.4428  # l1 = l3
    thigh: float = 0.441  # l2 = l4
    torso: float = 0.846  # l0
    torso_com: float = 0.423  # above the hip
    heel: float = 0.10  # b1, behind the ankle
    toe: float = 0.205  # b2, ahead of the ankle
    m_shank: float = 3.72
    m_thigh: float = 8.0
    m_torso: float = 46.24
    m_foot: float = 1.16

    @property
    def total_mass(self) -> float:
        return 2 * (self.m_shank + self.m_thigh + self.m_foot) + self.m_torso


GEOMETRY = BipedGeometry()


def _u(a):
    return ca.vertcat(ca.cos(a), ca.sin(a))


def absolute_angles(q, stance: int) -> dict:
    """Directions (rad, counter-clockwise from +x) of the links, stance foot flat."""
    t1, t2, t3, t4, t5, t0 = (q[i] for i in range(6))
    if stance == 1:
        aF1 = 0
        aS1 = aF1 + t1
        aT1 = aS1 + np.pi - t2
        aT2 = aT1 + t3
        aS2 = aT2 + np.pi - t4
        aF2 = aS2 + np.pi - t5
    elif stance == 2:
        aF2 = 2 * np.pi
        aS2 = aF2 - np.pi + t5
        aT2 = aS2 - np.pi + t4
        aT1 = aT2 - t3
        aS1 = aT1 - np.pi + t2
        aF1 = aS1 - t1
    else:
        raise ValueError("stance foot is 1 or 2")
    return {"F1": aF1, "S1": aS1, "T1": aT1, "T2": aT2, "S2": aS2, "F2": aF2, "torso": t0}


def points(q, stance: int, x0=0.0, g: BipedGeometry = GEOMETRY) -> dict:
    """Joint and foot points (x, z) from the spec's formulas, stance ankle at (x0, 0)."""
    a = absolute_angles(q, stance)
    if stance == 1:
        ankle1 = ca.vertcat(x0, 0)
        knee1 = ankle1 + g.shank * _u(a["S1"])
        hip = knee1 + g.thigh * _u(a["T1"])
        knee2 = hip + g.thigh * _u(a["T2"])
        ankle2 = knee2 + g.shank * _u(a["S2"])
    else:
        ankle2 = ca.vertcat(x0, 0)
        knee2 = ankle2 - g.shank * _u(a["S2"])
        hip = knee2 - g.thigh * _u(a["T2"])
        knee1 = hip - g.thigh * _u(a["T1"])
        ankle1 = knee1 - g.shank * _u(a["S1"])
    return {
        "ankle1": ankle1,
        "knee1": knee1,
        "hip": hip,
        "knee2": knee2,
        "ankle2": ankle2,
        "heel1": ankle1 - g.heel * _u(a["F1"]),
        "toe1": ankle1 + g.toe * _u(a["F1"]),
        "heel2": ankle2 - g.heel * _u(a["F2"]),
        "toe2": ankle2 + g.toe * _u(a["F2"]),
        "head": hip + g.torso * _u(a["torso"]),
    }


def to_pinocchio(q, stance: int, x0=0.0):
    """The configuration of ``biped7.urdf``: [x_hip, z_hip, pitch, hip1, knee1, ankle1, hip2,
    knee2, ankle2] (every revolute axis is -y, so angles are counter-clockwise)."""
    a = absolute_angles(q, stance)
    hip = points(q, stance, x0)["hip"]
    t1, t2, t4, t5, t0 = q[0], q[1], q[3], q[4], q[5]
    return ca.vertcat(
        hip[0],
        hip[1],
        t0 - np.pi / 2,
        a["T1"] - t0,
        t2 - np.pi,
        np.pi / 2 - t1,
        a["T2"] - t0 - np.pi,
        np.pi - t4,
        np.pi / 2 - t5,
    )


class BipedModel:
    """The pinocchio biped with CasADi functions generated from it (see module docstring)."""

    def __init__(self):
        self.model = load_model("biped7")
        self.data = self.model.createData()
        self.kin = CasadiKinematics(self.model)
        self.mass = float(sum(I.mass for I in self.model.inertias))
        q, qd, qdd = (ca.SX.sym(n, 6) for n in ("q", "qd", "qdd"))
        x0 = ca.SX.sym("x0")
        self._map, self._zmp_terms, self._frames = {}, {}, {}
        self._foot_motion = {}

        def rate(e):
            """d/dt of an expression of (q, qd) along (qd, qdd)."""
            return ca.jtimes(e, q, qd) + ca.jtimes(e, qd, qdd)

        for stance in (1, 2):
            qp = to_pinocchio(q, stance, x0)
            vp = ca.jtimes(qp, q, qd)
            ap = ca.jtimes(vp, q, qd) + ca.jtimes(qp, q, qdd)
            self._map[stance] = ca.Function(f"map{stance}", [q, qd, qdd, x0], [qp, vp, ap])
            num = 0
            den = 0
            spin = 0
            for m, c, R, inertia in self.bodies(qp):
                acc = rate(rate(c))
                num += m * ((acc[2] + GRAVITY) * c[0] - acc[0] * c[2])
                den += m * (acc[2] + GRAVITY)
                # the body's own angular momentum about its centre, R I R^T omega (world
                # axes), omega from skew(omega) = Rdot R^T; its rate enters the moment
                Rdot = ca.reshape(rate(ca.vec(R)), 3, 3)
                W = Rdot @ R.T
                omega = ca.vertcat(W[2, 1], W[0, 2], W[1, 0])
                spin += rate((R @ ca.DM(inertia) @ R.T @ omega)[1])
            self._zmp_terms[stance] = ca.Function(
                f"zmp_terms{stance}", [q, qd, qdd, x0], [ca.vertcat(num, spin, den)]
            )
            frames = {}
            for name in (
                "heel1",
                "toe1",
                "heel2",
                "toe2",
                "ankle1",
                "ankle2",
                "knee1",
                "knee2",
                "hip1",
            ):
                _, p = self.kin.placement(qp, name)
                frames[name] = p[[0, 2]]
            self._frames[stance] = ca.Function(
                f"frames{stance}", [q, x0], [ca.horzcat(*frames.values())]
            )
            self.frame_names = tuple(frames)
            other = 3 - stance
            sole = frames[f"toe{other}"] - frames[f"heel{other}"]
            pose = ca.vertcat(frames[f"ankle{other}"], ca.atan2(sole[1], sole[0]))
            self._foot_motion[stance] = ca.Function(
                f"foot_motion{stance}",
                [q, qd, qdd, x0],
                [ca.horzcat(pose, rate(pose), rate(rate(pose)))],
            )

    def bodies(self, qp) -> list[tuple[float, ca.SX, ca.SX, np.ndarray]]:
        """(mass, centre of mass in the world, rotation to the world, rotational inertia about
        the centre in body axes) of every body of the pinocchio model that has mass."""
        placements = self.kin.joint_placements(qp)
        out = []
        for i in range(1, self.model.njoints):
            inertia = self.model.inertias[i]
            if inertia.mass > 0:
                R, p = placements[i]
                out.append(
                    (
                        float(inertia.mass),
                        p + R @ ca.DM(np.array(inertia.lever)),
                        R,
                        np.array(inertia.inertia),
                    )
                )
        return out

    # -- symbolic -----------------------------------------------------------------------
    def zmp_expression(self, q, qd, qdd, stance: int, x0=0.0):
        """zmp_x of eq. (21) (point masses) as a CasADi expression."""
        terms = self._zmp_terms[stance](q, qd, qdd, x0)
        return terms[0] / terms[2]

    def zmp_terms_expression(self, q, qd, qdd, stance: int, x0=0.0):
        """(num, spin, den) with zmp_x = num / den (eq. 21) and (num - spin) / den (full
        inertia); den = sum_i m_i (zdd_i + g) is the vertical ground force. A bound
        lo <= zmp_x reads num - lo den >= 0 (den > 0), which is cheaper for second-order
        optimisation than the ratio."""
        return self._zmp_terms[stance](q, qd, qdd, x0)

    def pinocchio_state_expression(self, q, qd, qdd, stance: int, x0=0.0):
        """(qp, vp, ap): :meth:`pinocchio_state` as CasADi expressions."""
        return self._map[stance](q, qd, qdd, x0)

    def foot_motion_expression(self, q, qd, qdd, stance: int, x0=0.0):
        """(3, 3): the other foot's pose in the stance foot's frame, [ankle x, ankle z, sole
        angle (rad, 0 = flat)], in column 0, its velocity in column 1, its acceleration in
        column 2. In double support the pose must be constant: the last two columns zero."""
        return self._foot_motion[stance](q, qd, qdd, x0)

    def frame_expression(self, q, stance: int, x0=0.0):
        """(2, 9) matrix of the (x, z) of heel1, toe1, heel2, toe2, ankle1, ankle2, knee1,
        knee2, hip (pinocchio frames), as a CasADi expression."""
        return self._frames[stance](q, x0)

    # -- numeric, along arrays of samples (N, 6) ------------------------------------------
    def _along(self, name: str, fn: ca.Function, *tables) -> list[np.ndarray] | None:
        """``fn`` along the rows of ``tables`` (x0: a number or one per row) in generated
        code, a block of rows a call (:class:`~cpgtool.engine.row_map.RowMap`, compiled once
        per function), for long trajectories (a closed loop's 1 kHz reference); None for a
        few rows (CasADi's virtual machine is quicker there than a call's setup)."""
        n = np.shape(tables[0])[0]
        if n < 4 * ROW_BLOCK:
            return None
        maps = self.__dict__.setdefault("_row_maps", {})
        if name not in maps:
            maps[name] = RowMap(f"biped_{name}", fn)
        columns = [
            np.broadcast_to(np.reshape(np.asarray(t, float), (n, -1)), (n, fn.numel_in(i)))
            for i, t in enumerate(tables)
        ]
        return maps[name].along(*columns)

    def _terms(self, q, qd, qdd, stance, x0) -> np.ndarray:
        """(3, N): num, spin and den of :meth:`zmp_terms_expression` along samples (x0 one
        number, or one per sample)."""
        fn = self._zmp_terms[stance]
        x = np.broadcast_to(np.asarray(x0, float).reshape(-1), (len(q),)) if np.ndim(q) == 2 else x0
        rows = self._along(f"zmp_terms_{stance}", fn, q, qd, qdd, x) if np.ndim(q) == 2 else None
        if rows is not None:
            return rows[0].T
        return np.asarray(fn(q.T, qd.T, qdd.T, _row(x0)))

    def zmp_point_mass(self, q, qd, qdd, stance, x0=0.0) -> np.ndarray:
        return self.zmps(q, qd, qdd, stance, x0)[0]

    def zmp_full(self, q, qd, qdd, stance, x0=0.0) -> np.ndarray:
        """zmp_x with the rotational inertias (the CasADi expression; pinocchio's centroidal
        computation, :meth:`zmp_centroidal`, is the independent check)."""
        return self.zmps(q, qd, qdd, stance, x0)[1]

    def zmps(self, q, qd, qdd, stance, x0=0.0) -> tuple[np.ndarray, np.ndarray]:
        """(point-mass, full-inertia) zmp_x from one evaluation of the terms."""
        num, spin, den = self._terms(q, qd, qdd, stance, x0)
        return num / den, (num - spin) / den

    def foot_motion(self, q, qd, qdd, stance, x0=0.0) -> np.ndarray:
        """(N, 3, 3): per sample, the other foot's pose, velocity and acceleration in the
        stance foot's frame (see :meth:`foot_motion_expression`)."""
        q, qd, qdd = (np.atleast_2d(a) for a in (q, qd, qdd))
        n = q.shape[0]
        fn = self._foot_motion[stance]
        rows = self._along(f"foot_motion_{stance}", fn, q, qd, qdd, np.full(n, float(x0)))
        if rows is not None:  # (N, 9): each sample's 3 x 3 column by column
            return rows[0].reshape(n, 3, 3).transpose(0, 2, 1)
        res = np.asarray(fn.map(n)(q.T, qd.T, qdd.T, x0))
        return res.reshape(3, n, 3).transpose(1, 0, 2)

    def frames(self, q, stance, x0=0.0) -> dict[str, np.ndarray]:
        """Per frame name, an (N, 2) array of (x, z) (x0 one number, or one per sample)."""
        q = np.atleast_2d(q)
        f = self._frames[stance]
        n = q.shape[0]
        rows = self._along(f"frames_{stance}", f, q, np.broadcast_to(np.asarray(x0, float), (n,)))
        if rows is not None:  # (N, 2 x frames): each frame's (x, z)
            return {name: rows[0][:, 2 * i : 2 * i + 2] for i, name in enumerate(self.frame_names)}
        res = np.asarray((f if n == 1 else f.map(n))(q.T, _row(x0)))
        k = len(self.frame_names)
        return {name: res[:, i::k].T for i, name in enumerate(self.frame_names)}

    def pinocchio_state(self, q, qd, qdd, stance, x0=0.0):
        qp, vp, ap = (np.asarray(v).ravel() for v in self._map[stance](q, qd, qdd, x0))
        return qp, vp, ap

    def pinocchio_trajectory(self, q, qd, qdd, stance, stance_x):
        """(qp, vp, ap), each (N, 9): the configuration, velocity and acceleration of the
        URDF model along samples, per sample the given stance foot (1 or 2) and stance ankle
        x."""
        stance, stance_x = np.asarray(stance), np.asarray(stance_x, dtype=float)
        out = [np.empty((len(q), self.model.nq)) for _ in range(3)]
        for s in (1, 2):
            rows = np.flatnonzero(stance == s)
            if rows.size:
                args = (q[rows], qd[rows], qdd[rows], stance_x[rows])
                res = self._along(f"pinocchio_state_{s}", self._map[s], *args)
                if res is None:
                    mapped = self._map[s].map(rows.size)(*(a.T for a in args[:3]), args[3][None, :])
                    res = [np.asarray(r).T for r in mapped]
                for o, r in zip(out, res, strict=True):
                    o[rows] = r
        return tuple(out)

    def zmp_centroidal(self, q, qd, qdd, stance, x0=0.0) -> np.ndarray:
        """zmp_x from pinocchio's centroidal momentum rate (full link inertias)."""
        out = np.empty(len(q))
        for k in range(len(q)):
            qp, vp, ap = self.pinocchio_state(q[k], qd[k], qdd[k], stance, x0)
            pin.computeCentroidalMomentumTimeVariation(self.model, self.data, qp, vp, ap)
            pin.centerOfMass(self.model, self.data, qp, vp, ap)
            c = self.data.com[0]
            F = self.mass * self.data.acom[0] + self.mass * np.array([0, 0, GRAVITY])
            dL_y = self.data.dhg.angular[1]
            out[k] = c[0] - (dL_y + c[2] * F[0]) / F[2]
        return out

    def joint_torques(self, q, qd, qdd, stance, x0=0.0) -> np.ndarray:
        """Actuator torques (N m) of hip1, knee1, ankle1, hip2, knee2, ankle2, from RNEA with
        the whole ground wrench on the stance foot (in double support this assigns it all to
        the reference foot: the indeterminate split is not resolved)."""
        foot = self.model.getFrameId(f"foot{stance}")
        out = np.empty((len(q), 6))
        for k in range(len(q)):
            qp, vp, ap = self.pinocchio_state(q[k], qd[k], qdd[k], stance, x0)
            tau = pin.rnea(self.model, self.data, qp, vp, ap)
            pin.computeJointJacobians(self.model, self.data, qp)
            pin.updateFramePlacements(self.model, self.data)
            J = pin.getFrameJacobian(self.model, self.data, foot, pin.LOCAL_WORLD_ALIGNED)
            Jc = J[[0, 2, 4], :]  # x, z force; moment about y, planar
            f = np.linalg.solve(Jc[:, :3].T, tau[:3])
            out[k] = (tau - Jc.T @ f)[3:]
        return out


def _row(x0):
    """A stance position for CasADi: a number, or a 1 x N row of them."""
    x0 = np.asarray(x0, dtype=float)
    return float(x0) if x0.ndim == 0 else x0.reshape(1, -1)


@functools.lru_cache(maxsize=1)
def biped_model() -> BipedModel:
    return BipedModel()


def biped_limits() -> JointLimits:
    """The paper's bounds of [theta1..theta5, theta0] and the 180 deg/s speed limit."""
    return JointLimits(LOWER, UPPER, np.full(6, SPEED_LIMIT), JOINT_NAMES)
