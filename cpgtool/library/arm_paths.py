"""Task-space paths of any serial arm, by inverse kinematics with IPOPT (casadi.nlpsol):
the ``arm_paths`` builder (``arm_circles`` is the same builder under its first name).

For each closed path (:mod:`cpgtool.library.task_paths`), the joint path is found as one NLP
over N samples around it: the frame's position at every sample equals the path point and,
unless the orientation is ``"free"``, its orientation the fixed tool orientation (equality
constraints); every joint stays inside its limits by a margin (bounds); the redundancy is
resolved by minimising the distance to the posture at the path's centre plus the joint motion
between consecutive samples (least joint motion, closed loop). The samples are then fitted by
a truncated Fourier series; the *series* is what the library stores and what
:func:`verify_pose_tracking` checks with pinocchio on a dense grid, refusing a path the series
misses by more than ``path_tolerance_mm``. Recorded joint motions (``joint_samples``) are fitted
directly (:mod:`cpgtool.library.recorded_motion`). The robot is a shipped name or any URDF,
reduced to ``[joints] names`` (the others held); limits come from the URDF unless the recipe
overrides them (``docs/recipe_format.md``).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.motion import Motion
from cpgtool.core.names import name_key
from cpgtool.files.input_files import (
    check_input_file,
    decoded_text,
    parse_yaml,
    read_bytes,
    resolved,
)
from cpgtool.files.native_output import native_output_caught
from cpgtool.library.solver_budget import SolverBudget
from cpgtool.library.task_paths import PATHS, TaskPath, path_from_entry
from cpgtool.robots.kinematics import CasadiKinematics


def rotation_error(R_des, R):
    """Three independent components of the orientation error, zero iff R = R_des for angles
    under pi (the pi branch is excluded by a separate trace inequality)."""
    E = R_des.T @ R - R.T @ R_des
    return 0.5 * ca.vertcat(E[2, 1], E[0, 2], E[1, 0])


#: The default budget of one inverse-kinematics solve (recipe: library.max_solver_*).
IK_ITERATIONS, IK_SECONDS = 500, 300.0


class ArmInverseKinematics:
    """IPOPT problems on one arm frame, with the arm's joint limits less a margin."""

    def __init__(
        self,
        model: pin.Model,
        frame: str,
        lower,
        upper,
        *,
        margin: float | np.ndarray,
        orientation: np.ndarray | None,
        reference: np.ndarray,
        samples: int = 128,
        harmonics: int = 8,
        smoothness: float = 1.0,
        tol: float = 1e-10,
        budget: SolverBudget | None = None,
    ):
        """``orientation`` None: the frame's position only (an arm with fewer than six
        joints, or a task that does not care)."""
        self.model, self.frame = model, frame
        self.kin = CasadiKinematics(model)
        self.fk, _ = self.kin.functions(frame)
        self.lo = np.asarray(lower, float) + margin
        self.hi = np.asarray(upper, float) - margin
        self.orientation = None if orientation is None else np.asarray(orientation, float)
        self.reference = np.asarray(reference, float)
        self.samples, self.harmonics = samples, harmonics
        self.smoothness, self.tol = smoothness, tol
        self.budget = budget or SolverBudget(IK_ITERATIONS, IK_SECONDS)

    def _solve(self, x, f, g, x0, lbx, ubx, lbg, ubg, what):
        nlp = {"x": x, "f": f, "g": g}
        opts = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": self.tol,
            **self.budget.ipopt_options(),
        }
        solver = ca.nlpsol("ik", "ipopt", nlp, opts)
        with native_output_caught():
            res = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        stats = solver.stats()
        self.budget.check(stats["return_status"], what)
        if not stats["success"]:
            raise CpgtoolError(f"IPOPT did not converge ({stats['return_status']})", field=what)
        info = {
            "solver": "ipopt via casadi.nlpsol (exact Hessian)",
            "solver_status": stats["return_status"],
            "iterations": stats["iter_count"],
        }
        return np.asarray(res["x"]).ravel(), info

    def _pose_constraints(self, q, point) -> tuple[list, np.ndarray, np.ndarray]:
        """(constraints, lower, upper): the position equals ``point``; with a fixed
        orientation also the rotation error is zero and trace(R_des^T R) >= 1 (excludes the
        pi branch)."""
        p, R = self.fk(q)
        if self.orientation is None:
            # a planar arm cannot move its frame out of its plane: that coordinate is a
            # constant, not a constraint (IPOPT would see a row without variables)
            rows = [i for i in range(3) if ca.depends_on(p[i], q)]
            for i in set(range(3)) - set(rows):
                const = float(ca.Function("c", [q], [p[i]])(self.reference))
                if abs(const - point[i]) > 1e-9:
                    raise CpgtoolError(
                        f"the frame cannot leave the plane where its "
                        f"coordinate {'xyz'[i]} = {const:.6g} m (the path asks "
                        f"{point[i]:.6g})",
                        field="ik.frame",
                    )
            return [p[rows] - point[rows]], np.zeros(len(rows)), np.zeros(len(rows))
        return (
            [
                p - point,
                rotation_error(ca.DM(self.orientation), R),
                ca.trace(ca.DM(self.orientation).T @ R),
            ],
            np.r_[np.zeros(6), 1.0],
            np.r_[np.zeros(6), np.inf],
        )

    def reach_gap(self, points: np.ndarray) -> str:
        """Why the frame cannot be put on ``points`` (k, 3): per point, the nearest pose the
        arm reaches inside its bounds less the margin (least squares of the position error,
        and of 0.1 m per rad of orientation error), and of the worst point how far it is,
        where the frame gets instead and which joints sit on a bound there."""
        q, pt = ca.SX.sym("q", self.model.nq), ca.SX.sym("pt", 3)
        pos, R = self.fk(q)
        f = ca.sumsqr(pos - pt)
        if self.orientation is not None:
            f += 0.01 * ca.sumsqr(rotation_error(ca.DM(self.orientation), R))
        opts: dict[str, Any] = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": 200,
            "ipopt.tol": 1e-12,
        }
        nearest = ca.nlpsol("reach", "ipopt", {"x": q, "p": pt, "f": f}, opts)
        fk = ca.Function("fk", [q], [pos])
        worst, k_worst = -1.0, 0
        where, q_worst = np.zeros(3), self.reference
        x0 = self.reference
        for k, point in enumerate(np.atleast_2d(points)):
            with native_output_caught():
                res = nearest(x0=x0, p=point, lbx=self.lo, ubx=self.hi)
            x0 = np.asarray(res["x"]).ravel()
            reached = np.asarray(fk(x0)).ravel()
            gap = float(np.linalg.norm(reached - point))
            if gap > worst:
                worst, where, q_worst, k_worst = gap, reached, x0, k
        if worst < 1e-6:
            return (
                "every point is reachable on its own, so the path as a whole is not (a joint "
                "would have to wrap or pass a singularity): try a reference_posture_deg "
                "nearer the path, a smaller path, or a free orientation"
            )
        names = list(self.model.names[1:])
        tight = 1e-6 * np.maximum(1.0, self.hi - self.lo)
        on_bound = [
            names[j]
            for j in range(self.model.nq)
            if q_worst[j] - self.lo[j] < tight[j] or self.hi[j] - q_worst[j] < tight[j]
        ]
        target = np.atleast_2d(points)[k_worst]
        return (
            f"point {k_worst} {np.round(target, 4).tolist()} m is {1e3 * worst:.3g} mm out of "
            f"reach (the nearest the frame gets is {np.round(where, 4).tolist()} m"
            + (f", with {', '.join(on_bound)} on a bound" if on_bound else "")
            + "): move or shrink the path, or loosen the joint margin or the orientation"
        )

    def posture(self, position, name: str) -> tuple[np.ndarray, dict]:
        """The joint posture closest to the reference that puts the frame at ``position``."""
        q = ca.SX.sym("q", self.model.nq)
        eqs, lbg, ubg = self._pose_constraints(q, np.asarray(position, float))
        return self._solve(
            q,
            ca.sumsqr(q - self.reference),
            ca.vertcat(*eqs),
            self.reference,
            self.lo,
            self.hi,
            lbg,
            ubg,
            name,
        )

    def sampled(self, path: TaskPath) -> np.ndarray:
        """The path's points (samples, 3) at the IK samples, evenly over its period."""
        return path.points(np.arange(self.samples) * path.nominal_period / self.samples)

    def path(self, path: TaskPath, q_center: np.ndarray) -> Motion:
        """The Fourier motion that runs the frame around ``path``, near ``q_center``."""
        N, nq = self.samples, self.model.nq
        Q = ca.SX.sym("Q", nq, N)
        pts = self.sampled(path)
        g, f, lbg, ubg = [], 0, [], []
        step_scale = (N / (2 * np.pi)) ** 2
        for k in range(N):
            eqs, lo, hi = self._pose_constraints(Q[:, k], pts[k])
            g += eqs
            lbg.append(lo)
            ubg.append(hi)
            f += ca.sumsqr(Q[:, k] - q_center) / N
            f += self.smoothness * step_scale * ca.sumsqr(Q[:, (k + 1) % N] - Q[:, k]) / N
        x, info = self._solve(
            ca.vec(Q),
            f,
            ca.vertcat(*g),
            np.tile(q_center, N),
            np.tile(self.lo, N),
            np.tile(self.hi, N),
            np.concatenate(lbg),
            np.concatenate(ubg),
            path.name,
        )
        samples = x.reshape(N, nq)
        meta = {
            "method": f"inverse kinematics of the sampled {path.kind}, then "
            "least-squares Fourier fit",
            "task": {"type": path.kind, **path.spec},
            "samples": N,
            "harmonics": self.harmonics,
            "regularisation_posture": q_center,
            **info,
        }
        return Motion.fit(path.name, samples, path.nominal_period, self.harmonics, meta)


def verify_pose_tracking(
    model: pin.Model, frame: str, motion: Motion, orientation, targets, phi
) -> dict[str, float]:
    """Pinocchio check of a stored motion: frame position error against ``targets`` (m) and
    orientation error (deg; 0 for a free orientation, ``orientation`` None) at the phases
    ``phi``."""
    data = model.createData()
    fid = model.getFrameId(frame)
    q, _, _ = motion.evaluate(phi)
    pos_err, ang_err = 0.0, 0.0
    for k in range(q.shape[0]):
        pin.framesForwardKinematics(model, data, q[k])
        M = data.oMf[fid]
        pos_err = max(pos_err, float(np.linalg.norm(M.translation - targets[k])))
        if orientation is not None:
            rot = pin.log3(np.asarray(orientation).T @ M.rotation)
            ang_err = max(ang_err, float(np.degrees(np.linalg.norm(rot))))
    return {"max_position_error_m": pos_err, "max_orientation_error_deg": ang_err}


VERIFY_SAMPLES = 4000
#: Largest IK sample count and Fourier harmonics per joint a recipe may ask (300 harmonics once
#: compiled 39 MB of C; the shipped libraries use 128 samples and 8 harmonics).
MAX_SAMPLES = 4096
MAX_HARMONICS = 64


def _limits(joints, model, names, base: Path, urdf_joints, urdf: Path):
    """(the CPG's bounds, where they came from): the URDF's (asymmetric, per joint), a
    ros2_control joint_limits.yaml (``limits_file``; its path and SHA-256 are the second
    item, else None), then the recipe's overrides, in that order. The ``_deg`` keys are in
    degrees for revolute joints and in metres (m/s) for prismatic ones."""
    from cpgtool.core.limits import JointLimits, from_shown
    from cpgtool.robots.shipped import joint_kinds, model_limits

    n = len(names)
    kinds = joint_kinds(model)
    prismatic = np.array([k == "prismatic" for k in kinds])

    def si(key: str) -> np.ndarray:
        return from_shown(joints.vector(key, n, allow_scalar=True), prismatic)

    lower, upper, velocity = model_limits(model)
    acceleration = np.full(n, np.nan)  # none unless a limits file or the recipe gives them
    source = None
    # where each joint's bounds and speed limit come from, for the error that blames them
    bounds_from: list[str | None] = [None] * n
    speed_from: list[str | None] = [None] * n
    if joints.has("limits_file"):
        lower, upper, velocity, acceleration, source = _ros2_limits(
            joints, base, names, lower, upper, velocity, urdf_joints
        )
    if joints.has("position_limit_deg"):
        if joints.has("lower_deg") or joints.has("upper_deg"):
            raise joints.error(
                "give position_limit_deg (symmetric) or lower_deg/upper_deg, not both",
                "position_limit_deg",
            )
        upper = si("position_limit_deg")
        lower = -upper
        bounds_from = ["position_limit_deg"] * n
    if joints.has("lower_deg"):
        lower = si("lower_deg")
        bounds_from = ["lower_deg"] * n
    if joints.has("upper_deg"):
        upper = si("upper_deg")
        bounds_from = ["upper_deg"] * n
    if joints.has("velocity_limit_deg"):
        velocity = si("velocity_limit_deg")
        speed_from = ["velocity_limit_deg"] * n
    if joints.has("acceleration_limit_deg"):
        acceleration = si("acceleration_limit_deg")
        if not np.all(acceleration > 0):
            raise joints.error("acceleration limits must be positive", "acceleration_limit_deg")

    def refuse(j: int, what: str, source: str | None, keys: str):
        """The error for joint j's limit: on the recipe key it came from, else on the URDF."""
        if source is not None:
            return joints.error(f"joint {names[j]}: {what}", source)
        return CpgtoolError(
            f"its <limit> gives {what} (fix the URDF, or set [joints] {keys} in "
            f"{Path(joints.file).name})",
            file=str(urdf),
            field=f"joint {names[j]!r}",
        )

    for j in range(n):
        unit = "m" if prismatic[j] else "rad"
        if not (np.isfinite(lower[j]) and np.isfinite(upper[j]) and lower[j] < upper[j]):
            what = f"[{lower[j]:.6g}, {upper[j]:.6g}] {unit}, not a finite interval"
            raise refuse(j, what, bounds_from[j], "lower_deg and upper_deg")
        if not (np.isfinite(velocity[j]) and velocity[j] > 0):
            what = f"speed limit {velocity[j]:.6g} {unit}/s, not positive and finite"
            raise refuse(j, what, speed_from[j], "velocity_limit_deg")
    given = np.isfinite(acceleration)
    if given.any() and not given.all():
        j = int(np.argmin(given))
        raise joints.error(
            f"joint {names[j]} has no acceleration limit where others have one (the limits "
            "file gives it for some joints only): set acceleration_limit_deg",
            "acceleration_limit_deg",
        )
    return (
        JointLimits(lower, upper, velocity, names, kinds, acceleration if given.all() else None),
        source,
    )


#: The keys of a joint in ros2_control's joint_limits.yaml (joint_limits/joint_limits_rosparam.hpp):
#: cpgtool reads the position, velocity and acceleration limits; the others are accepted and
#: not used.
ROS2_LIMIT_KEYS = {
    "has_position_limits",
    "min_position",
    "max_position",
    "has_velocity_limits",
    "max_velocity",
    "has_acceleration_limits",
    "max_acceleration",
    "has_deceleration_limits",
    "max_deceleration",
    "has_jerk_limits",
    "max_jerk",
    "has_effort_limits",
    "max_effort",
    "angle_wraparound",
    "has_soft_limits",
    "k_position",
    "k_velocity",
    "soft_lower_limit",
    "soft_upper_limit",
}


def _ros2_limits(joints, base: Path, names, lower, upper, velocity, urdf_joints):
    """ros2_control's joint_limits.yaml: joint_limits: {NAME: {has_position_limits,
    min_position, max_position, has_velocity_limits, max_velocity, ...}}; returns the
    limits and the file's path and SHA-256."""
    path = Path(joints.string("limits_file"))
    path = path if path.is_absolute() else base / path  # named as given in errors
    # faults of the limits file name the limits file (and the key in it), not the recipe
    raw = read_bytes(path, "yaml")
    try:
        doc = parse_yaml(
            decoded_text(raw, path), path, {"!degrees": lambda text: math.radians(float(text))}
        )
    except ValueError as err:  # a !degrees scalar that is not a number
        raise CpgtoolError(f"!degrees: {err}", file=str(path)) from None
    table = doc.get("joint_limits") if isinstance(doc, dict) else None
    if not isinstance(table, dict):
        raise CpgtoolError("expected a joint_limits table", file=str(path), field="joint_limits")
    lower, upper, velocity = lower.copy(), upper.copy(), velocity.copy()
    acceleration = np.full(len(names), np.nan)
    stray = [k for k in table if k not in urdf_joints]
    if stray:
        raise CpgtoolError(
            f"no joint {stray[0]!r} in the robot's URDF (it has {', '.join(urdf_joints)})",
            file=str(path),
            field=f"joint_limits.{stray[0]}",
        )
    for j, name in enumerate(names):
        entry = table.get(name, {})
        if not isinstance(entry, dict):
            raise CpgtoolError("expected a table", file=str(path), field=f"joint_limits.{name}")
        stray_keys = sorted(set(entry) - ROS2_LIMIT_KEYS)
        if stray_keys:
            raise CpgtoolError(
                f"unknown key {stray_keys[0]!r} (ros2_control's joint_limits keys: "
                f"{', '.join(sorted(ROS2_LIMIT_KEYS))})",
                file=str(path),
                field=f"joint_limits.{name}.{stray_keys[0]}",
            )
        for key, value in entry.items():  # every key of its type, used by cpgtool or not
            flag = key.startswith("has_") or key == "angle_wraparound"
            if flag and not isinstance(value, bool):
                problem = "expected true or false"
            elif not flag and (isinstance(value, bool) or not isinstance(value, int | float)):
                problem = "expected a number"
            else:
                continue
            raise CpgtoolError(
                f"{problem}, got {value!r}", file=str(path), field=f"joint_limits.{name}.{key}"
            )

        def number(key: str, entry=entry, name=name) -> float:
            field = f"joint_limits.{name}.{key}"
            if key not in entry:
                raise CpgtoolError("missing", file=str(path), field=field)
            value = entry[key]
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CpgtoolError(f"expected a number, got {value!r}", file=str(path), field=field)
            return float(value)

        if entry.get("has_position_limits"):
            lower[j], upper[j] = number("min_position"), number("max_position")
        if entry.get("has_velocity_limits"):
            velocity[j] = number("max_velocity")
        if entry.get("has_acceleration_limits"):
            acceleration[j] = number("max_acceleration")
        if entry.get("has_position_limits") and not (
            np.isfinite(lower[j]) and np.isfinite(upper[j]) and lower[j] < upper[j]
        ):
            raise CpgtoolError(
                f"[{lower[j]:.6g}, {upper[j]:.6g}] is not a finite interval "
                "(min_position < max_position)",
                file=str(path),
                field=f"joint_limits.{name}.max_position",
            )
        if entry.get("has_velocity_limits") and not (np.isfinite(velocity[j]) and velocity[j] > 0):
            raise CpgtoolError(
                f"{velocity[j]:.6g} is not a positive finite speed",
                file=str(path),
                field=f"joint_limits.{name}.max_velocity",
            )
        if entry.get("has_acceleration_limits") and not (
            np.isfinite(acceleration[j]) and acceleration[j] > 0
        ):
            raise CpgtoolError(
                f"{acceleration[j]:.6g} is not a positive finite acceleration",
                file=str(path),
                field=f"joint_limits.{name}.max_acceleration",
            )
    return (
        lower,
        upper,
        velocity,
        acceleration,
        {"path": str(resolved(path)), "sha256": hashlib.sha256(raw).hexdigest()},
    )


def _by_kind(key: str, margin, speed, sliding) -> dict:
    """The smallest bound margin and the largest speed at the nominal period, of the
    revolute joints in deg (deg/s) and, where there are any, of the prismatic ones
    (``sliding``) in m."""
    out = {}
    turning = ~sliding
    if turning.any():
        out[f"{key}_deg"] = float(np.degrees(margin[turning].min()))
        out["max_speed_at_nominal_period_deg_s"] = float(np.degrees(speed[turning].max()))
    if sliding.any():
        out[f"{key}_m"] = float(margin[sliding].min())
        out["max_speed_at_nominal_period_m_s"] = float(speed[sliding].max())
    return out


def build_arm_path_library(recipe, text: str, progress=print):
    """Build a :class:`~cpgtool.library.store.MotionLibrary` from an ``arm_paths`` (or
    ``arm_circles``) recipe."""
    from cpgtool.core.conditions import check_motion
    from cpgtool.core.limits import from_shown
    from cpgtool.library.playability import CPG_MODELS, effort_limits, playability, refusal
    from cpgtool.library.recorded_motion import motion_from_recording
    from cpgtool.library.store import MotionLibrary
    from cpgtool.robots.shipped import (
        SHIPPED,
        continuous_joints,
        held_values,
        load_model,
        urdf_digest,
        urdf_model,
        urdf_path,
    )

    base = Path(recipe.file).parent
    recipe.reject_unknown({"library", "joints", "ik", "motion"})
    lib = recipe.subtable("library")
    lib.reject_unknown(
        {
            "name",
            "builder",
            "robot",
            "description",
            "max_solver_iterations",
            "max_solver_seconds",
            "cpg_model",
        }
    )
    library_name = lib.name("name")
    cpg_model = lib.string("cpg_model", "eq11")
    if cpg_model not in CPG_MODELS:
        raise lib.error(f"expected one of {', '.join(CPG_MODELS)}, got {cpg_model!r}", "cpg_model")
    budget = SolverBudget.from_fields(lib, IK_ITERATIONS, IK_SECONDS)
    robot_spec = lib.string("robot")
    try:
        urdf = urdf_path(robot_spec, base)
    except CpgtoolError as err:
        raise lib.error(err.message, "robot") from None
    robot = robot_spec if robot_spec in SHIPPED else str(urdf)
    joints = recipe.subtable("joints", {})
    joints.reject_unknown(
        {
            "names",
            "hold",
            "position_limit_deg",
            "lower_deg",
            "upper_deg",
            "velocity_limit_deg",
            "acceleration_limit_deg",
            "limits_file",
            "check_effort",
        }
    )
    check_effort = joints.boolean("check_effort", True)
    full = urdf_model(urdf)  # its joints' names (load_model checks what the recipe drives)
    names = joints.names("names", [str(nm) for nm in full.names[1:]])
    if not names:
        raise joints.error("needs at least one joint (omit it for every URDF joint)", "names")
    held_table = joints.subtable("hold", {})  # rad (revolute) or m (prismatic)
    held = {k: held_table.number(k) for k in held_table.table}
    try:
        held = held_values(urdf, held, names)  # mimic joints where their masters are
        model = load_model(robot, joints=names, held=held)
    except CpgtoolError as err:  # a key of [joints] (names or hold), or the URDF itself
        raise err.located(file=joints.file, field=None if err.field else "joints") from None
    n = model.nq
    limits, limits_source = _limits(
        joints, model, names, base, [str(nm) for nm in full.names[1:]], urdf
    )
    effort = effort_limits(model) if check_effort else None
    continuous = [j for j in continuous_joints(urdf) if j in names]
    if continuous:
        progress(
            f"continuous joints {', '.join(continuous)}: bounds "
            + ", ".join(
                f"[{np.degrees(limits.lower[names.index(j)]):g}, "
                f"{np.degrees(limits.upper[names.index(j)]):g}] deg"
                for j in continuous
            )
            + " (set [joints] lower_deg, upper_deg to narrow them)"
        )
    ik = recipe.subtable("ik")
    ik.reject_unknown(
        {
            "frame",
            "orientation",
            "orientation_rpy_deg",
            "reference_posture_deg",
            "joint_margin_deg",
            "joint_margin_mm",
            "samples",
            "harmonics",
            "smoothness_weight",
            "path_tolerance_mm",
            "orientation_tolerance_deg",
        }
    )
    frame = ik.string("frame")
    if not model.existFrame(frame):
        frames = sorted({f.name for f in model.frames})
        raise ik.error(
            f"no frame {frame!r} in robot {urdf.name} (it has "
            f"{', '.join(frames[:12])}{', ...' if len(frames) > 12 else ''})",
            "frame",
        )
    orientation = _orientation(ik)
    margin = np.where(
        limits.prismatic,
        1e-3 * ik.number("joint_margin_mm", 5.0, positive=True),
        np.radians(ik.number("joint_margin_deg", positive=True)),
    )
    if np.any(margin >= limits.half_range):
        j = int(np.argmax(margin >= limits.half_range))
        key = "joint_margin_mm" if limits.prismatic[j] else "joint_margin_deg"
        raise ik.error(
            f"{limits.shown(margin)[j]:g} {limits.unit(j)} leaves no room inside joint "
            f"{names[j]}'s half-range of {limits.shown(limits.half_range)[j]:g} "
            f"{limits.unit(j)}",
            key,
        )
    samples = ik.integer("samples", 128, minimum=16, maximum=MAX_SAMPLES)
    harmonics = ik.integer("harmonics", 8, minimum=1, maximum=MAX_HARMONICS)
    if 2 * harmonics >= samples:
        raise ik.error(
            f"{harmonics} harmonics need more than {2 * harmonics} samples (samples = {samples})",
            "harmonics",
        )
    path_tol = 1e-3 * ik.number("path_tolerance_mm", 0.5, positive=True, maximum=1e3)
    ang_tol = ik.number("orientation_tolerance_deg", 0.5, positive=True, maximum=180.0)
    reference = (
        from_shown(ik.vector("reference_posture_deg", n), limits.prismatic)
        if ik.has("reference_posture_deg")
        else 0.5 * (limits.lower + limits.upper)
    )
    if np.any(reference < limits.lower) or np.any(reference > limits.upper):
        raise ik.error("outside the joint bounds", "reference_posture_deg")
    solver = ArmInverseKinematics(
        model,
        frame,
        limits.lower,
        limits.upper,
        margin=margin,
        orientation=orientation,
        reference=reference,
        samples=samples,
        harmonics=harmonics,
        smoothness=ik.number("smoothness_weight", 1.0, minimum=0.0),
        budget=budget,
    )
    paths: dict[str, TaskPath] = {}
    motions = []
    entries = recipe.tables("motion")
    seen: set[str] = set()
    for entry in entries:  # every entry checked before the first solve
        name, kind = entry.name("name"), entry.string("type")
        if name_key(name) in seen:
            raise entry.error(f"a second motion named {name!r}", "name")
        seen.add(name_key(name))
        if kind in PATHS:
            path = path_from_entry(entry)
            paths[path.name] = path
        elif kind == "posture":
            entry.reject_unknown({"name", "type", "description", "position", "center_of"})
            if entry.has("center_of") == entry.has("position"):
                raise entry.error(
                    "give center_of (a path's name) or position, one of them",
                    "center_of" if entry.has("center_of") else "position",
                )
            if not entry.has("center_of"):
                entry.vector("position", 3)
        elif kind == "joint_samples":
            csv = Path(entry.string("csv"))
            try:
                check_input_file(csv if csv.is_absolute() else base / csv, "csv")
            except CpgtoolError as err:
                raise entry.error(err.one_line(), "csv") from None
        elif kind not in ("posture", "joint_samples"):
            raise entry.error(
                f"unknown motion type {kind!r} (known: "
                f"{', '.join([*PATHS, 'posture', 'joint_samples'])})",
                "type",
            )
    for entry in entries:
        if entry.has("center_of") and entry.string("center_of") not in paths:
            raise entry.error(f"no path named {entry.string('center_of')!r}", "center_of")
    for k, entry in enumerate(entries, 1):
        name, kind = entry.name("name"), entry.string("type")
        progress(
            f"[{k}/{len(entries)}] solving {name} ({kind}"
            f"{', IPOPT' if kind != 'joint_samples' else ''})"
        )
        goal = None  # the points the solve must reach: what an IPOPT failure is explained on
        try:
            if kind in PATHS:
                path = paths[name]
                goal = path.center[None, :]
                q_c, _ = solver.posture(path.center, name)
                goal = solver.sampled(path)
                motion = solver.path(path, q_c)
                phi = motion.phase_grid(VERIFY_SAMPLES)
                targets = path.points(phi)
            elif kind == "posture":
                entry.reject_unknown({"name", "type", "description", "position", "center_of"})
                if entry.has("center_of"):
                    of = entry.string("center_of")
                    position = np.asarray(paths[of].center)
                else:
                    position = entry.vector("position", 3)
                goal = np.asarray(position, float)[None, :]
                q, info = solver.posture(position, name)
                motion = Motion.constant(
                    name,
                    q,
                    {
                        "method": "inverse kinematics of a posture",
                        **info,
                        "task": {
                            "type": "posture",
                            "position": position,
                            **(
                                {"center_of": entry.string("center_of")}
                                if entry.has("center_of")
                                else {}
                            ),
                        },
                    },
                )
                phi, targets = np.zeros(1), position[None, :]
            else:
                motion = motion_from_recording(entry, base, names, harmonics, progress)
                phi, targets = None, None
        except CpgtoolError as err:
            if err.file:
                raise
            if (err.field or "").startswith("library."):
                raise err.located(file=recipe.file) from None
            hint = ""
            if "IPOPT did not converge" in err.message and goal is not None:
                hint = ": " + solver.reach_gap(goal)
            raise entry.error(f"{name}: {err.message}{hint}", "type") from None
        errors = dict(motion.metadata.get("achieved", {}))
        if targets is not None:
            errors.update(verify_pose_tracking(model, frame, motion, orientation, targets, phi))
            if errors["max_position_error_m"] > path_tol:
                raise entry.error(
                    f"{harmonics} harmonics miss the {kind} by "
                    f"{errors['max_position_error_m'] * 1e3:.3g} mm (path_tolerance_mm = "
                    f"{path_tol * 1e3:g}): more harmonics or samples, or a smoother path",
                    "type",
                )
            if errors["max_orientation_error_deg"] > ang_tol:
                raise entry.error(
                    f"the tool orientation is missed by "
                    f"{errors['max_orientation_error_deg']:.3g} deg (orientation_tolerance_deg"
                    f" = {ang_tol:g})",
                    "type",
                )
        report = check_motion(motion, limits)
        play = playability(model if effort is not None else None, motion, limits, VERIFY_SAMPLES)
        why = refusal(motion, limits, play, effort, cpg_model)
        if why is not None:
            raise entry.error(f"{name}: {why[0]}", why[1])
        f, df, _ = motion.evaluate(motion.phase_grid(VERIFY_SAMPLES))
        per_joint = np.minimum(f - limits.lower, limits.upper - f).min(axis=0)
        if per_joint.min() <= 0:
            j = int(np.argmin(per_joint))
            raise entry.error(
                f"joint {names[j]} leaves its bounds by {limits.shown(-per_joint)[j]:.3g} "
                f"{limits.unit(j)}",
                "type",
            )
        errors.update(
            {
                "verify_samples": VERIFY_SAMPLES,
                **_by_kind(
                    "min_joint_limit_margin", per_joint, np.abs(df).max(axis=0), limits.prismatic
                ),
                "condition16_worst_margin": report.condition16_margin,
                **play.record(limits, effort),
            }
        )
        meta = dict(motion.metadata)
        meta["achieved"] = errors
        meta["description"] = entry.string("description", "")
        motions.append(
            Motion(
                motion.name, motion.kind, motion.a0, motion.a, motion.b, motion.nominal_period, meta
            )
        )
        if targets is not None:
            j = int(np.argmin(np.where(limits.prismatic, per_joint * 1e3, np.degrees(per_joint))))
            progress(
                f"  {name}: position error {errors['max_position_error_m'] * 1e3:.2e} mm,"
                f" orientation error {errors['max_orientation_error_deg']:.2e} deg, joint "
                f"margin {limits.shown(per_joint)[j]:.3g} {limits.unit(j)} ({names[j]})"
            )
    metadata = {
        "builder": lib.string("builder"),
        "cpg_model": cpg_model,
        **({"continuous_joints": continuous} if continuous else {}),
        "frame": frame,
        "tool_orientation_matrix": orientation if orientation is not None else "free",
    }
    if limits_source is not None:
        metadata["limits_file"] = limits_source
    if robot not in SHIPPED or list(names) != [str(nm) for nm in full.names[1:]]:
        metadata.update(
            {
                "urdf_sha256": urdf_digest(robot),
                "urdf_joints": list(names),
                "held_joints": {k: float(v) for k, v in held.items()},
            }
        )
    return MotionLibrary(
        library_name,
        robot,
        limits,
        motions,
        description=lib.string("description", ""),
        recipe=text,
        metadata=metadata,
    )


def _orientation(ik) -> np.ndarray | None:
    """The fixed tool orientation (``orientation = [roll, pitch, yaw]`` deg, or the older
    ``orientation_rpy_deg``), or None for ``orientation = "free"``."""
    if ik.has("orientation") and ik.has("orientation_rpy_deg"):
        raise ik.error("give orientation or orientation_rpy_deg, not both", "orientation")
    key = "orientation" if ik.has("orientation") else "orientation_rpy_deg"
    if ik.has(key) and ik.raw(key) == "free":
        return None
    return pin.rpy.rpyToMatrix(*np.radians(ik.vector(key, 3)))
