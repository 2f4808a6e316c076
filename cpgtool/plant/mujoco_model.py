"""MuJoCo models built from a robot's URDF (the file pinocchio reads), with what a URDF does
not say: a floor, contact geometry for the feet, actuators and the integrator.

Two shapes of plant:

* :func:`fixed_base_plant`: an arm bolted to the world (the URDF as it is).
* :func:`planar_walker_plant`: a walker whose URDF root is a planar chain of joints (slide x,
  slide z, hinge about y, on massless links). MuJoCo refuses massless moving bodies, so the
  three root joints are moved onto the first body with mass, in the same order, which is the
  same kinematics; each foot gets a box from heel to toe whose underside is the sole.

Every actuated joint gets one actuator, clipped to the URDF's effort limit, in one of two
servo modes (``Plant.servo``):

* ``explicit`` (the default of a closed loop): a torque source. The controller computes
  ``tau_ff + kp (q_ref - q_m) + kd (qdot_ref - qdot_m)`` from its *measured* signals (delayed,
  noisy: :mod:`cpgtool.plant.measurement`), as a drive does, and MuJoCo applies it over the
  step.
* ``implicit`` (the ideal loop): a ``general`` actuator that is a PD servo plus a
  feedforward, ``force = kp (ctrl - q) - kd qdot`` on the true state. The controller sets
  ``ctrl = q_ref + (tau_ff + kd qdot_ref) / kp`` so that the force is
  ``tau_ff + kp (q_ref - q) + kd (qdot_ref - qdot)``; the damping term is integrated
  implicitly (``implicitfast``), which no real drive does, and which keeps any damping
  stable.

What the controller's model does not know can be put into the plant (:class:`Unmodelled`):
every link's mass and rotational inertia scaled (uniform density), per link or all
together, and a payload at an arm's tool frame.

A link whose URDF inertia MuJoCo refuses (a principal moment not positive, or breaking the
triangle inequality A + B >= C, as some vendors' small links do) is repaired
(:func:`repaired_inertias`: the least change of its principal moments that makes it valid,
its axes kept) and named in the plant's ``notes``; pinocchio keeps the URDF's values. The
URDF's joint damping and Coulomb friction (``<dynamics>``), which MuJoCo imports, are named
in the notes too; the arm's feedforward models them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from cpgtool.core.errors import CpgtoolError
from cpgtool.files.native_output import native_output_caught
from cpgtool.plant.settings import Unmodelled
from cpgtool.robots.kinematics import planar_root
from cpgtool.robots.shipped import urdf_model


@dataclass(frozen=True)
class ContactSettings:
    """Floor and foot contact (SI units; see ``docs/closed_loop.md``)."""

    friction: float = 1.0  # Coulomb coefficient, foot on floor
    time_constant: float = 0.004  # s, MuJoCo solref: stiff contact (>= 2 timesteps)
    damping_ratio: float = 1.0
    foot_thickness: float = 0.02  # m, box above the sole
    foot_width: float = 0.10  # m, across the sagittal plane


#: The plant as the controller's model has it.
AS_MODELLED = Unmodelled()


def scaled_masses(spec: mujoco.MjSpec, unmodelled: Unmodelled, urdf) -> list[str]:
    """Scale the links' masses and rotational inertias in place; one note per change. A link
    named in ``link_mass_scale`` that the URDF does not have is refused."""
    bodies = {b.name: b for b in spec.bodies if b.name != "world"}
    scales = dict(unmodelled.link_mass_scale)
    for name in scales:
        if name not in bodies:
            raise CpgtoolError(  # a key of the schedule's [plant]: located there
                f"no link {name!r} in the robot's URDF {Path(urdf).name} (links: "
                f"{', '.join(sorted(bodies))})",
                field=f"mass_scale.{name}",
            )
    if not scales and unmodelled.mass_scale != 1.0:
        scales = {name: unmodelled.mass_scale for name, b in bodies.items() if b.mass > 0}
    notes = []
    for name, factor in scales.items():
        body = bodies[name]
        if factor == 1.0 or body.mass <= 0:
            continue
        body.mass = body.mass * factor
        full = np.asarray(body.fullinertia, dtype=float)
        if np.all(np.isfinite(full)) and np.any(full != 0):
            body.fullinertia = full * factor
        else:
            body.inertia = np.asarray(body.inertia, dtype=float) * factor
    if unmodelled.link_mass_scale:
        notes.append(
            "unmodelled: link masses and inertias times "
            + ", ".join(f"{n} {f:g}" for n, f in scales.items())
        )
    elif unmodelled.mass_scale != 1.0:
        notes.append(f"unmodelled: every link's mass and inertia times {unmodelled.mass_scale:g}")
    return notes


@dataclass
class Plant:
    """A compiled MuJoCo model with the names cpgtool needs to drive and read it."""

    model: mujoco.MjModel
    actuated: tuple[str, ...]  # joint names, in actuator order
    qpos_index: np.ndarray  # per actuated joint, its qpos address
    dof_index: np.ndarray  # per actuated joint, its dof address
    effort_limit: np.ndarray  # N m (or N), from the URDF
    sites: dict[str, int] = field(default_factory=dict)  # pinocchio frame -> site id
    feet: dict[str, int] = field(default_factory=dict)  # foot body name -> geom id
    root: tuple[str, ...] = ()  # planar root joints (x, z, pitch) if any
    held: dict[int, float] = field(default_factory=dict)  # qpos address -> held value
    notes: tuple[str, ...] = ()  # what the plant changed or modelled of the URDF
    kp: np.ndarray = field(default_factory=lambda: np.zeros(0))  # N m / rad per actuator
    kd: np.ndarray = field(default_factory=lambda: np.zeros(0))  # N m s / rad
    servo: str = "implicit"  # see the module docstring
    push_body: int = -1  # where pushes act: the walker's torso, the arm's tool link

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def explicit(self) -> bool:
        return self.servo == "explicit"

    def servo_command(self, q_ref, qd_ref, tau) -> np.ndarray:
        """The implicit servo's command that makes it apply tau + kp (q_ref - q) +
        kd (qd_ref - qd) (see the module docstring); arrays (..., actuators)."""
        return q_ref + (tau + self.kd * qd_ref) / self.kp

    def drive(self, ctrl, q_ref, qd_ref, tau, q_seen, qd_seen, kp=None, kd=None) -> None:
        """Write into ``ctrl`` the command for the servo force tau + kp (q_ref - q) +
        kd (qd_ref - qd). Explicit: from the measured (q_seen, qd_seen) and the gains given
        (default the plant's); implicit: MuJoCo closes the PD on the true state with the
        plant's own gains, so the seen state and the gains are not used."""
        if self.explicit:
            ctrl[:] = self.servo_torque(q_ref, qd_ref, tau, q_seen, qd_seen, kp, kd)
        else:
            ctrl[:] = q_ref + (tau + self.kd * qd_ref) / self.kp

    def servo_torque(self, q_ref, qd_ref, tau, q_seen, qd_seen, kp=None, kd=None) -> np.ndarray:
        """The explicit servo's torque tau + kp (q_ref - q_seen) + kd (qd_ref - qd_seen)."""
        kp = self.kp if kp is None else kp
        kd = self.kd if kd is None else kd
        return tau + kp * (q_ref - q_seen) + kd * (qd_ref - qd_seen)

    def servo_force(self, ctrl, q, qd) -> np.ndarray:
        """The force the servo asks for at command ctrl and actuated state (q, qd), before
        the effort limits."""
        if self.explicit:
            return np.asarray(ctrl, dtype=float).copy()
        return self.kp * (ctrl - q) - self.kd * qd

    def full_state(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(qpos, qvel) of the whole model from the actuated joints' (q, qd), the held
        joints at their values and at rest."""
        qpos, qvel = np.zeros(self.model.nq), np.zeros(self.model.nv)
        qpos[self.qpos_index], qvel[self.dof_index] = q, qd
        for adr, value in self.held.items():
            qpos[adr] = value
        return qpos, qvel


def _spec(urdf: Path, timestep: float) -> mujoco.MjSpec:
    with native_output_caught() as caught:
        try:
            spec = mujoco.MjSpec.from_file(str(urdf))
        except ValueError as err:
            spec, reason = None, " ".join(str(err).split())
    if spec is None:
        raise CpgtoolError(
            f"MuJoCo cannot read this URDF ({caught.summary() or reason})", file=str(urdf)
        )
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.compiler.balanceinertia = False
    return spec


#: The smallest principal moment a repaired link keeps, relative to its largest.
SMALLEST_MOMENT = 1e-6


def repaired_inertias(spec: mujoco.MjSpec) -> list[str]:
    """Make every body's full inertia one MuJoCo accepts, in place: principal moments of at
    least SMALLEST_MOMENT times the largest (and 1e-12 kg m^2), then the smallest raised so
    the two smaller sum to the largest; axes kept. Returns one line per changed link."""
    notes = []
    for body in spec.bodies:
        I6 = np.asarray(body.fullinertia, dtype=float)
        if not body.explicitinertial or not np.all(np.isfinite(I6)) or body.mass <= 0:
            continue
        ixx, iyy, izz, ixy, ixz, iyz = I6
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        lam, axes = np.linalg.eigh(inertia)  # ascending
        if lam[0] > 0 and lam[0] + lam[1] >= lam[2]:
            continue  # physical: MuJoCo takes it as it is
        fixed = np.maximum(lam, max(1e-12, SMALLEST_MOMENT * abs(lam).max()))
        fixed[0] = max(fixed[0], fixed[2] - fixed[1] + SMALLEST_MOMENT * fixed[2])  # A + B > C
        new = axes @ np.diag(fixed) @ axes.T
        body.fullinertia = [new[0, 0], new[1, 1], new[2, 2], new[0, 1], new[0, 2], new[1, 2]]
        notes.append(
            f"link {body.name}: the URDF's inertia (principal moments "
            f"{', '.join(f'{v:.3g}' for v in lam)} kg m^2) is not a physical one; MuJoCo plays "
            f"it as {', '.join(f'{v:.3g}' for v in fixed)} kg m^2"
        )
    return notes


def joint_losses(spec: mujoco.MjSpec, joints, kp) -> list[str]:
    """One line per joint with URDF damping or friction (MuJoCo plays them); for friction,
    how far off it can hold the joint against the servo's stiffness kp (f / kp)."""
    notes = []
    for name, stiffness in zip(joints, kp, strict=True):
        j = spec.joint(name)
        damping, friction = float(np.max(j.damping)), float(j.frictionloss)
        losses = [
            f"{what} {value:g} {unit}"
            for what, value, unit in (
                ("damping", damping, "N m s/rad"),
                ("friction", friction, "N m"),
            )
            if value > 0
        ]
        if not losses:
            continue
        note = (
            f"joint {name}: the URDF's {' and '.join(losses)} are in the plant and in the "
            "feedforward"
        )
        if friction > 0:
            note += (
                f"; where the joint barely moves, friction can hold it up to f / kp = "
                f"{friction / stiffness:.2g} rad off (kp = {stiffness:.3g} N m/rad"
                + (
                    ""
                    if friction / stiffness <= 1.001e-3
                    else "; a higher [plant] bandwidth or kp lowers it"
                )
                + ")"
            )
        notes.append(note)
    return notes


def _add_sites(spec: mujoco.MjSpec, model: pin.Model, frames: tuple[str, ...]) -> None:
    """A site at each named pinocchio frame, on the body of the link its parent joint moves
    (a URDF link's frame is its joint's frame), where pinocchio places it."""
    for name in frames:
        f = model.frames[model.getFrameId(name)]
        link = _child_link(model, model.names[f.parentJoint])
        spec.body(link).add_site(name=name, pos=np.array(f.placement.translation))


def _add_actuators(
    spec: mujoco.MjSpec,
    joints: tuple[str, ...],
    model: pin.Model,
    kp: np.ndarray,
    kd: np.ndarray,
    servo: str,
) -> np.ndarray:
    if servo not in ("explicit", "implicit"):
        raise ValueError(f"unknown servo {servo!r}")
    limits = []
    for j, name in enumerate(joints):
        effort = float(model.effortLimit[model.joints[model.getJointId(name)].idx_v])
        limits.append(effort)
        pd = servo == "implicit"
        spec.add_actuator(
            name=name,
            target=name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE if pd else mujoco.mjtBias.mjBIAS_NONE,
            gainprm=[kp[j] if pd else 1.0] + [0] * 9,
            biasprm=([0, -kp[j], -kd[j]] if pd else [0, 0, 0]) + [0] * 7,
            forcelimited=True,
            forcerange=[-effort, effort],
            ctrllimited=False,
        )
    return np.array(limits)


def _add_payload(spec: mujoco.MjSpec, model: pin.Model, frame: str, mass: float) -> list[str]:
    """A point mass (a 2 cm sphere's inertia) welded at the pinocchio frame. Its inertial
    frame is given (at the body's origin): left unset, MuJoCo's compiler puts it at the
    body's ``pos`` again, relative to the body, so the mass sat at twice the offset (4.6 cm
    beyond the iiwa's flange)."""
    if mass <= 0:
        return []
    f = model.frames[model.getFrameId(frame)]
    link = _child_link(model, model.names[f.parentJoint])
    inertia = 0.4 * mass * 0.02**2
    spec.body(link).add_body(
        name="payload",
        pos=np.array(f.placement.translation),
        mass=mass,
        ipos=np.zeros(3),
        iquat=np.array([1.0, 0.0, 0.0, 0.0]),
        inertia=[inertia] * 3,
        explicitinertial=True,
    )
    return [f"unmodelled: a {mass:g} kg payload at {frame}"]


def _compiled(
    spec, urdf, joints, limits, sites, gains, feet=None, root=(), held=None, notes=(), push=None
) -> Plant:
    with native_output_caught() as caught:
        try:
            m = spec.compile()
        except ValueError as err:
            m, reason = None, " ".join(str(err).split())
    if m is None:
        raise CpgtoolError(
            f"MuJoCo cannot build the plant from this URDF ({caught.summary() or reason})",
            file=str(urdf),
        )

    def joint_id(name):
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

    ids = [joint_id(n) for n in joints]
    site_ids = {n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in sites}
    foot_ids = {
        n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{n}_sole") for n in (feet or {})
    }
    held_adr = {int(m.jnt_qposadr[joint_id(n)]): v for n, v in (held or {}).items()}
    kp, kd, servo = gains
    return Plant(
        m,
        tuple(joints),
        m.jnt_qposadr[ids].copy(),
        m.jnt_dofadr[ids].copy(),
        limits,
        site_ids,
        foot_ids,
        tuple(root),
        held_adr,
        tuple(notes),
        np.array(kp, dtype=float),
        np.array(kd, dtype=float),
        servo,
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, push) if push else -1,
    )


def fixed_base_plant(
    urdf: str | Path,
    kp,
    kd,
    *,
    frames: tuple[str, ...] = (),
    timestep: float = 0.001,
    joints: tuple[str, ...] | None = None,
    held: dict[str, float] | None = None,
    servo: str = "implicit",
    unmodelled: Unmodelled = AS_MODELLED,
) -> Plant:
    """The URDF's robot on a fixed base, gravity on, no contacts (its visual and collision
    geometry is dropped, so meshes are never loaded). ``joints`` are actuated (default:
    all); every other joint is held at ``held`` (0 where not given) by a joint equality
    constraint, as the library's reduced model holds it. The first of ``frames`` is the tool
    frame (a payload goes there)."""
    model = urdf_model(urdf)
    joints = tuple(model.names[1:]) if joints is None else tuple(joints)
    spec = _spec(Path(urdf), timestep)
    for g in list(spec.geoms):
        spec.delete(g)
    for mesh in list(spec.meshes):
        spec.delete(mesh)
    kp, kd = np.broadcast_to(kp, len(joints)), np.broadcast_to(kd, len(joints))
    notes = repaired_inertias(spec) + joint_losses(spec, joints, kp)
    notes += scaled_masses(spec, unmodelled, urdf)
    tool = None
    if frames:
        tool = _child_link(
            model, model.names[model.frames[model.getFrameId(frames[0])].parentJoint]
        )
        notes += _add_payload(spec, model, frames[0], unmodelled.payload)
    elif unmodelled.payload > 0:
        raise CpgtoolError("a payload needs a tool frame", field="payload")
    others = [n for n in model.names[1:] if n not in joints]
    held = {n: float((held or {}).get(n, 0.0)) for n in others}
    for name, value in held.items():
        spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=name, data=[value] + [0.0] * 11)
    _add_sites(spec, model, frames)
    limits = _add_actuators(spec, joints, model, kp, kd, servo)
    return _compiled(
        spec, urdf, joints, limits, frames, (kp, kd, servo), held=held, notes=notes, push=tool
    )


def planar_walker_plant(
    urdf: str | Path,
    kp,
    kd,
    *,
    feet: dict[str, tuple[float, float]],
    frames: tuple[str, ...] = (),
    timestep: float = 0.001,
    contact: ContactSettings = ContactSettings(),
    servo: str = "implicit",
    unmodelled: Unmodelled = AS_MODELLED,
) -> Plant:
    """A walker with a planar root (slide x, slide z, hinge) on a floor at z = 0.

    ``feet`` maps each foot link to (heel, toe): how far the sole reaches behind and ahead of
    the link's origin along its x axis; the sole is the link's z = 0 plane."""
    model = urdf_model(urdf)
    spec = _spec(Path(urdf), timestep)
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC  # efc rows: normal, then tangents
    root = planar_root(model)
    body = spec.body(_child_link(model, root[-1]))
    for name in root:
        joint = spec.joint(name)
        jtype, axis, rng = joint.type, np.array(joint.axis), np.array(joint.range)
        spec.delete(joint)
        body.add_joint(
            name=name, type=jtype, axis=axis, range=rng, limited=mujoco.mjtLimited.mjLIMITED_FALSE
        )
    # feet touch the floor, never each other (the legs of a planar walker share a plane)
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0, 0, 0.05],
        friction=[contact.friction, 0.005, 0.0001],
        contype=1,
        conaffinity=2,
    )
    for foot, (heel, toe) in feet.items():
        spec.body(foot).add_geom(
            name=f"{foot}_sole",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[(heel + toe) / 2, contact.foot_width / 2, contact.foot_thickness / 2],
            pos=[(toe - heel) / 2, 0, contact.foot_thickness / 2],
            density=0,
            contype=2,
            conaffinity=1,
            friction=[contact.friction, 0.005, 0.0001],
        )
    for g in spec.geoms:
        g.solref = [contact.time_constant, contact.damping_ratio]
    joints = tuple(n for n in model.names[1:] if n not in root)
    if unmodelled.payload > 0:
        raise CpgtoolError(
            "a payload is for arms (a walker's extra load: mass_scale of its torso)",
            field="payload",
        )
    notes = scaled_masses(spec, unmodelled, urdf)
    _add_sites(spec, model, frames)
    kp, kd = np.broadcast_to(kp, len(joints)), np.broadcast_to(kd, len(joints))
    limits = _add_actuators(spec, joints, model, kp, kd, servo)
    return _compiled(
        spec,
        urdf,
        joints,
        limits,
        frames,
        (kp, kd, servo),
        feet,
        root,
        notes=notes,
        push=body.name,
    )


def _child_link(model: pin.Model, joint: str) -> str:
    """The URDF link a joint moves (pinocchio's BODY frame attached to that joint)."""
    jid = model.getJointId(joint)
    for f in model.frames:
        if f.parentJoint == jid and f.type == pin.FrameType.BODY:
            return f.name
    raise KeyError(joint)
