"""Task-space circles for a serial arm, by inverse kinematics with IPOPT (casadi.nlpsol).

For each circle, the joint path is found as one NLP over N samples around the circle: the frame
pose at every sample equals the circle point with the fixed tool orientation (equality
constraints), every joint stays inside its limits by a margin (bounds), and the redundancy is
resolved by minimising the distance to the posture at the circle's centre plus the joint motion
between consecutive samples (least joint motion, closed loop). The samples are then fitted by a
truncated Fourier series; the *series* is what the library stores and what
:func:`verify_pose_tracking` checks with pinocchio on a dense grid.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.motion import Motion
from cpgtool.robots.kinematics import CasadiKinematics


@dataclass(frozen=True)
class Circle:
    """Frame origin on c + r (cos th u + sin th v), v = n x u, th = 2 pi phi / T_n."""

    name: str
    center: tuple[float, float, float]
    normal: tuple[float, float, float]
    start: tuple[float, float, float]
    radius: float
    nominal_period: float

    def frame(self) -> tuple[np.ndarray, np.ndarray]:
        n = np.asarray(self.normal, float)
        n = n / np.linalg.norm(n)
        u = np.asarray(self.start, float)
        u = u - n * (u @ n)
        if np.linalg.norm(u) < 1e-9:
            raise CpgtoolError("start direction is parallel to the normal", field=self.name)
        u = u / np.linalg.norm(u)
        return u, np.cross(n, u)

    def points(self, phi) -> np.ndarray:
        u, v = self.frame()
        th = 2 * np.pi * np.asarray(phi, float) / self.nominal_period
        return (np.asarray(self.center, float)[None, :]
                + self.radius * (np.cos(th)[:, None] * u + np.sin(th)[:, None] * v))


def rotation_error(R_des, R):
    """Three independent components of the orientation error, zero iff R = R_des for angles
    under pi (the pi branch is excluded by a separate trace inequality)."""
    E = R_des.T @ R - R.T @ R_des
    return 0.5 * ca.vertcat(E[2, 1], E[0, 2], E[1, 0])


class ArmInverseKinematics:
    """IPOPT problems on one arm frame, with the arm's joint limits less a margin."""

    def __init__(self, model: pin.Model, frame: str, lower, upper, *, margin: float,
                 orientation: np.ndarray, reference: np.ndarray, samples: int = 128,
                 harmonics: int = 8, smoothness: float = 1.0, tol: float = 1e-10):
        self.model, self.frame = model, frame
        self.kin = CasadiKinematics(model)
        self.fk, _ = self.kin.functions(frame)
        self.lo = np.asarray(lower, float) + margin
        self.hi = np.asarray(upper, float) - margin
        self.orientation = np.asarray(orientation, float)
        self.reference = np.asarray(reference, float)
        self.samples, self.harmonics = samples, harmonics
        self.smoothness, self.tol = smoothness, tol

    def _solve(self, x, f, g, x0, lbx, ubx, lbg, ubg, what):
        nlp = {"x": x, "f": f, "g": g}
        opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                "ipopt.tol": self.tol, "ipopt.max_iter": 500}
        solver = ca.nlpsol("ik", "ipopt", nlp, opts)
        res = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        stats = solver.stats()
        if not stats["success"]:
            raise CpgtoolError(f"IPOPT did not converge ({stats['return_status']})", field=what)
        info = {"solver": "ipopt via casadi.nlpsol (exact Hessian)",
                "solver_status": stats["return_status"], "iterations": stats["iter_count"]}
        return np.asarray(res["x"]).ravel(), info

    def _pose_constraints(self, q, point):
        p, R = self.fk(q)
        return [p - point, rotation_error(ca.DM(self.orientation), R)], \
            ca.trace(ca.DM(self.orientation).T @ R)

    def posture(self, position, name: str) -> tuple[np.ndarray, dict]:
        """The joint posture closest to the reference that puts the frame at ``position``."""
        q = ca.SX.sym("q", self.model.nq)
        eqs, tr = self._pose_constraints(q, np.asarray(position, float))
        g = ca.vertcat(*eqs, tr)
        lbg = np.r_[np.zeros(6), 1.0]
        ubg = np.r_[np.zeros(6), np.inf]
        return self._solve(q, ca.sumsqr(q - self.reference), g, self.reference, self.lo,
                           self.hi, lbg, ubg, name)

    def circle(self, circle: Circle, q_center: np.ndarray) -> Motion:
        """The Fourier motion that runs the frame around ``circle``, near ``q_center``."""
        N, nq = self.samples, self.model.nq
        Q = ca.SX.sym("Q", nq, N)
        phi = np.arange(N) * circle.nominal_period / N
        pts = circle.points(phi)
        g, f = [], 0
        step_scale = (N / (2 * np.pi)) ** 2
        for k in range(N):
            eqs, tr = self._pose_constraints(Q[:, k], pts[k])
            g += [*eqs, tr]
            f += ca.sumsqr(Q[:, k] - q_center) / N
            f += self.smoothness * step_scale * ca.sumsqr(Q[:, (k + 1) % N] - Q[:, k]) / N
        lbg = np.tile(np.r_[np.zeros(6), 1.0], N)
        ubg = np.tile(np.r_[np.zeros(6), np.inf], N)
        x, info = self._solve(ca.vec(Q), f, ca.vertcat(*g), np.tile(q_center, N),
                              np.tile(self.lo, N), np.tile(self.hi, N), lbg, ubg, circle.name)
        samples = x.reshape(N, nq)
        meta = {"method": "inverse kinematics of sampled circle, then least-squares Fourier fit",
                "task": {"type": "circle", **asdict(circle)}, "samples": N,
                "harmonics": self.harmonics, "regularisation_posture": q_center, **info}
        return Motion.fit(circle.name, samples, circle.nominal_period, self.harmonics, meta)


def verify_pose_tracking(model: pin.Model, frame: str, motion: Motion, orientation,
                         targets, phi) -> dict[str, float]:
    """Pinocchio check of a stored motion: frame position error against ``targets`` (m) and
    orientation error (deg) at the phases ``phi``."""
    data = model.createData()
    fid = model.getFrameId(frame)
    q, _, _ = motion.evaluate(phi)
    pos_err, ang_err = 0.0, 0.0
    for k in range(q.shape[0]):
        pin.framesForwardKinematics(model, data, q[k])
        M = data.oMf[fid]
        pos_err = max(pos_err, float(np.linalg.norm(M.translation - targets[k])))
        rot = pin.log3(np.asarray(orientation).T @ M.rotation)
        ang_err = max(ang_err, float(np.degrees(np.linalg.norm(rot))))
    return {"max_position_error_m": pos_err, "max_orientation_error_deg": ang_err}


VERIFY_SAMPLES = 4000
#: Largest IK sample count and Fourier harmonics per joint a recipe may ask (300 harmonics once
#: compiled 39 MB of C; the shipped libraries use 128 samples and 8 harmonics).
MAX_SAMPLES = 4096
MAX_HARMONICS = 64


def build_arm_circle_library(recipe, text: str, progress=print):
    """Build a :class:`~cpgtool.library.store.MotionLibrary` from an ``arm_circles`` recipe."""
    from cpgtool.core.conditions import check_motion
    from cpgtool.core.limits import JointLimits
    from cpgtool.library.store import MotionLibrary
    from cpgtool.robots.shipped import load_model

    recipe.reject_unknown({"library", "joints", "ik", "motion"})
    lib = recipe.subtable("library")
    lib.reject_unknown({"name", "builder", "robot", "description"})
    robot = lib.string("robot")
    model = load_model(robot)
    n = model.nq
    joints = recipe.subtable("joints")
    joints.reject_unknown({"names", "position_limit_deg", "velocity_limit_deg"})
    names = joints.strings("names", [str(nm) for nm in model.names[1:]])
    pos_deg = joints.vector("position_limit_deg", n, allow_scalar=True) if joints.has(
        "position_limit_deg") else np.degrees(model.upperPositionLimit)
    vel = np.radians(joints.vector("velocity_limit_deg", n, allow_scalar=True))
    limits = JointLimits(-np.radians(pos_deg), np.radians(pos_deg), vel, names)
    ik = recipe.subtable("ik")
    ik.reject_unknown({"frame", "orientation_rpy_deg", "reference_posture_deg",
                       "joint_margin_deg", "samples", "harmonics", "smoothness_weight"})
    frame = ik.string("frame")
    if not model.existFrame(frame):
        raise ik.error(f"no frame {frame!r} in robot {robot}", "frame")
    orientation = pin.rpy.rpyToMatrix(*np.radians(ik.vector("orientation_rpy_deg", 3)))
    margin = np.radians(ik.number("joint_margin_deg", positive=True))
    if margin >= limits.half_range.min():
        j = int(np.argmin(limits.half_range))
        raise ik.error(f"{np.degrees(margin):g} deg leaves no room inside joint {names[j]}'s "
                       f"half-range of {np.degrees(limits.half_range[j]):g} deg",
                       "joint_margin_deg")
    samples = ik.integer("samples", 128, minimum=16, maximum=MAX_SAMPLES)
    harmonics = ik.integer("harmonics", 8, minimum=1, maximum=MAX_HARMONICS)
    if 2 * harmonics >= samples:
        raise ik.error(f"{harmonics} harmonics need more than {2 * harmonics} samples "
                       f"(samples = {samples})", "harmonics")
    solver = ArmInverseKinematics(
        model, frame, limits.lower, limits.upper, margin=margin,
        orientation=orientation,
        reference=np.radians(ik.vector("reference_posture_deg", n)),
        samples=samples, harmonics=harmonics,
        smoothness=ik.number("smoothness_weight", 1.0, minimum=0.0))
    circles: dict[str, Circle] = {}
    motions = []
    entries = recipe.tables("motion")
    for entry in entries:
        entry.reject_unknown({"name", "type", "description", "center", "normal", "start",
                              "radius", "nominal_period", "position", "center_of"})
        if entry.string("type") == "circle":
            c = Circle(entry.string("name"), tuple(entry.vector("center", 3)),
                       tuple(entry.vector("normal", 3)), tuple(entry.vector("start", 3)),
                       entry.number("radius", positive=True),
                       entry.number("nominal_period", positive=True))
            circles[c.name] = c
    for k, entry in enumerate(entries, 1):
        name, kind = entry.string("name"), entry.string("type")
        progress(f"[{k}/{len(entries)}] solving {name} ({kind}, IPOPT)")
        if kind == "circle":
            c = circles[name]
            q_c, _ = solver.posture(c.center, name)
            motion = solver.circle(c, q_c)
            phi = motion.phase_grid(VERIFY_SAMPLES)
            targets = c.points(phi)
        elif kind == "posture":
            if entry.has("center_of"):
                of = entry.string("center_of")
                if of not in circles:
                    raise entry.error(f"no circle named {of!r}", "center_of")
                position = np.asarray(circles[of].center)
            else:
                position = entry.vector("position", 3)
            q, info = solver.posture(position, name)
            motion = Motion.constant(name, q, {
                "method": "inverse kinematics of a posture", **info,
                "task": {"type": "posture", "position": position,
                         **({"center_of": entry.string("center_of")}
                            if entry.has("center_of") else {})}})
            phi, targets = np.zeros(1), position[None, :]
        else:
            raise entry.error(f"unknown motion type {kind!r} (circle or posture)", "type")
        errors = verify_pose_tracking(model, frame, motion, orientation, targets, phi)
        report = check_motion(motion, limits)
        f, df, _ = motion.evaluate(motion.phase_grid(VERIFY_SAMPLES))
        margin = np.minimum(f - limits.lower, limits.upper - f).min()
        errors.update({"verify_samples": int(phi.size),
                       "min_joint_limit_margin_deg": float(np.degrees(margin)),
                       "max_speed_at_nominal_period_deg_s": float(np.degrees(np.abs(df).max())),
                       "condition16_worst_margin": report.condition16_margin})
        meta = dict(motion.metadata)
        meta["achieved"] = errors
        meta["description"] = entry.string("description", "")
        motions.append(Motion(motion.name, motion.kind, motion.a0, motion.a, motion.b,
                              motion.nominal_period, meta))
        progress(f"  {name}: position error {errors['max_position_error_m'] * 1e3:.2e} mm, "
                 f"orientation error {errors['max_orientation_error_deg']:.2e} deg, joint "
                 f"margin {errors['min_joint_limit_margin_deg']:.1f} deg")
    return MotionLibrary(lib.string("name"), robot, limits, motions,
                         description=lib.string("description", ""), recipe=text,
                         metadata={"builder": "arm_circles", "frame": frame,
                                   "tool_orientation_matrix": orientation})
