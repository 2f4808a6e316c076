"""Robot models as pinocchio models built from URDFs: the two shipped with cpgtool (by name),
or any URDF file (by path), optionally reduced to some of its joints with the others held.

A ``continuous`` joint (an unbounded revolute joint, as vendors ship wrist and base joints)
is read as a revolute joint with one coordinate, its angle, as MuJoCo reads it: pinocchio
would give it two (cos, sin), which no joint-space generator can bound. Its bounds are the
``lower``/``upper`` its ``<limit>`` gives where they form an interval (the URDF standard
ignores them, vendors often write +-2 pi), else one turn each way
(:data:`CONTINUOUS_RANGE`); a recipe narrows them (``lower_deg``, ``upper_deg``), and a
held continuous joint may be held at any angle.

A ``<mimic>`` joint (a gripper's second finger) follows the joint it mimics; cpgtool holds
mimic joints: one left out of ``hold`` is held where its master is held (multiplier x
master + offset), and one whose master the CPG drives, or held elsewhere, is refused.

What cpgtool refuses in a URDF, in one line naming the URDF and the joint or link, before any
solve: a ``floating`` or ``planar`` joint (a joint-space generator drives and holds joints of
one coordinate), a negative or non-finite mass on any link, and, on every link a driven
joint moves, an inertia that no body has (a principal moment below zero:
:func:`inertia_problem`). A link of mass 0 is a massless frame, as vendors write sensor and
tool frames.
"""

from __future__ import annotations

import functools
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pinocchio as pin

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.names import check_names
from cpgtool.files.input_files import (
    check_input_file,
    decoded_text,
    file_sha256,
    read_bytes,
    resolved,
)
from cpgtool.files.native_output import native_output_caught

SHIPPED = ("iiwa14", "biped7")


def urdf_path(robot: str, base: str | Path | None = None) -> Path:
    """The URDF of ``robot``: a shipped name (``iiwa14``, ``biped7``), or a path to a
    ``.urdf`` file, absolute or relative to ``base`` (a recipe's folder)."""
    if robot in SHIPPED:
        return Path(str(resources.files("cpgtool.robots") / f"{robot}.urdf"))
    path = Path(robot).expanduser()
    if not path.is_absolute() and base is not None:
        path = Path(base) / path
    if path.suffix.lower() != ".urdf" or not os.path.lexists(path):
        raise CpgtoolError(
            f"unknown robot {robot!r}: a shipped name ({', '.join(SHIPPED)}) "
            "or the path of a .urdf file",
            field="robot",
        )
    return check_input_file(resolved(path), "urdf")


def urdf_digest(robot: str, base: str | Path | None = None) -> str:
    return file_sha256(urdf_path(robot, base), "urdf")


#: The bounds of a continuous joint whose URDF gives none (rad): one turn each way.
CONTINUOUS_RANGE = (-2 * math.pi, 2 * math.pi)


@dataclass(frozen=True)
class UrdfJoints:
    """What cpgtool reads of a URDF's joints beyond pinocchio: the URDF text with its
    continuous joints as revolute ones (None when it has none), their names, and the mimic
    joints (name -> (the joint it mimics, multiplier, offset))."""

    revolute_text: str | None
    continuous: tuple[str, ...]
    mimics: Mapping[str, tuple[str, float, float]]
    #: joint name -> its URDF type
    types: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))
    #: link name -> its 3 x 3 rotational inertia, for links with an <inertial> (whose mass is
    #: checked when the URDF is read)
    inertials: Mapping[str, np.ndarray] = field(default_factory=lambda: MappingProxyType({}))


#: Rounding allowed in an inertia's principal moments: this share of its largest moment, plus
#: an absolute kg m^2 (vendors' CAD exports carry residues of 1e-20).
INERTIA_RTOL, INERTIA_ATOL = 1e-6, 1e-12


def inertia_problem(inertia: np.ndarray) -> str | None:
    """Why a rotational inertia (3 x 3, kg m^2, at the centre of mass) is no body's, or None:
    finite, and no principal moment below zero (to rounding). The triangle inequality (each
    moment at most the sum of the other two) is left to the plant, which repairs the small
    links vendors write breaking it (:func:`cpgtool.plant.mujoco_model.repaired_inertias`)."""
    if not np.all(np.isfinite(inertia)):
        return "is not finite"
    moments = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    slack = INERTIA_RTOL * float(np.abs(moments).max()) + INERTIA_ATOL
    if moments[0] < -slack:
        return (
            f"has a negative principal moment ({', '.join(f'{m:.3g}' for m in moments)} "
            "kg m^2): no body has one"
        )
    return None


def _inertial(link: ET.Element, file: str) -> np.ndarray | None:
    """The rotational inertia of a link's ``<inertial>`` (None without one), its mass refused
    in one line where it is negative or not finite."""
    inertial = link.find("inertial")
    if inertial is None:
        return None
    name = str(link.get("name"))
    mass, inertia = inertial.find("mass"), inertial.find("inertia")
    try:
        m = float(mass.get("value", "nan")) if mass is not None else 0.0
        keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        v = dict.fromkeys(keys, 0.0)
        if inertia is not None:
            v = {k: float(inertia.get(k, "0")) for k in keys}
    except ValueError:
        raise CpgtoolError(
            "<mass> and <inertia> values must be numbers", file=file, field=f"link {name!r}"
        ) from None
    matrix = np.array(
        [
            [v["ixx"], v["ixy"], v["ixz"]],
            [v["ixy"], v["iyy"], v["iyz"]],
            [v["ixz"], v["iyz"], v["izz"]],
        ]
    )
    if not (math.isfinite(m) and m >= 0):
        raise CpgtoolError(
            f"mass {m:g} kg: a link's mass is positive (0 for a massless frame)",
            file=file,
            field=f"link {name!r}",
        )
    return matrix


def parsed_joints(text: str, file: str = "") -> UrdfJoints:
    """:class:`UrdfJoints` of the URDF ``text`` (see the module's docstring); text that is
    not XML has none of them (urdfdom then says why)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError:
        return UrdfJoints(None, (), MappingProxyType({}))
    continuous, mimics, types, inertials = [], {}, {}, {}
    for link in root.iter("link"):
        inertial = _inertial(link, file)
        if inertial is not None:
            inertials[str(link.get("name"))] = inertial
    for joint in root.iter("joint"):  # a transmission's <joint> has no type
        name = str(joint.get("name"))
        if joint.get("type") is not None:
            types[name] = str(joint.get("type"))
        mimic = joint.find("mimic")
        if joint.get("type") is not None and mimic is not None:
            try:
                factor = float(mimic.get("multiplier", "1"))
                offset = float(mimic.get("offset", "0"))
            except ValueError:
                raise CpgtoolError(
                    f"joint {name!r}: <mimic> multiplier and offset must be numbers", file=file
                ) from None
            mimics[name] = (str(mimic.get("joint")), factor, offset)
        if joint.get("type") != "continuous":
            continue
        joint.set("type", "revolute")
        limit = joint.find("limit")
        if limit is None:
            limit = ET.SubElement(joint, "limit")
        try:
            lo, hi = float(limit.get("lower", "nan")), float(limit.get("upper", "nan"))
        except ValueError:
            lo = hi = math.nan
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            limit.set("lower", repr(CONTINUOUS_RANGE[0]))
            limit.set("upper", repr(CONTINUOUS_RANGE[1]))
        continuous.append(name)
    revolute = ET.tostring(root, encoding="unicode") if continuous else None
    return UrdfJoints(
        revolute,
        tuple(continuous),
        MappingProxyType(mimics),
        MappingProxyType(types),
        MappingProxyType(inertials),
    )


def urdf_joints(path: str | Path) -> UrdfJoints:
    """:class:`UrdfJoints` of the URDF file ``path``, read and parsed once while the file
    is unchanged (a build asks for it from several places)."""
    path = check_input_file(path, "urdf")
    st = os.stat(path)
    return _urdf_joints(str(path), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=8)
def _urdf_joints(path: str, mtime_ns: int, size: int) -> UrdfJoints:
    return parsed_joints(decoded_text(read_bytes(path, "urdf"), path), path)


def continuous_joints(path: str | Path) -> tuple[str, ...]:
    """The names of the URDF's continuous joints (read as revolute, see the module)."""
    return urdf_joints(path).continuous


def urdf_model(path: str | Path) -> pin.Model:
    """pinocchio's model of the URDF file ``path`` (continuous joints as revolute ones, see
    the module); a file pinocchio (urdfdom) cannot read, or one whose joint names break the
    name rule (:mod:`cpgtool.core.names`), is one line naming the file, with urdfdom's own
    messages as the reason."""
    path = check_input_file(path, "urdf")
    revolute = urdf_joints(path).revolute_text
    with native_output_caught() as caught:
        try:
            if revolute is None:
                model = pin.buildModelFromUrdf(str(path))
            else:
                model = pin.buildModelFromXML(revolute)
        except (RuntimeError, ValueError) as err:
            model, reason = None, " ".join(str(err).split())
    if model is None:
        detail = caught.summary() or reason
        raise CpgtoolError(f"not a URDF pinocchio can read ({detail})", file=str(path))
    check_names([str(n) for n in model.names[1:]], what="joint", file=str(path), field="joint")
    types = urdf_joints(path).types
    for name, joint in zip(model.names[1:], model.joints[1:], strict=True):
        if joint.nq != 1 or joint.nv != 1:
            kind = types.get(str(name), joint.shortname())
            raise CpgtoolError(
                f"a {kind} joint ({joint.nq} coordinates): cpgtool drives and holds joints "
                "of one coordinate (revolute, continuous, prismatic, fixed)",
                file=str(path),
                field=f"joint {str(name)!r}",
            )
    return model


def check_inertias(path: str | Path, model: pin.Model, driven: Sequence[str]) -> None:
    """Every link a joint of ``driven`` moves (in the full ``model`` of the URDF ``path``)
    has an inertia a body can have (:func:`inertia_problem`); else one line naming it."""
    inertials = urdf_joints(path).inertials
    driven_ids = {model.getJointId(name) for name in driven}
    for frame in model.frames:
        if frame.type != pin.FrameType.BODY or frame.name not in inertials:
            continue
        if not driven_ids.intersection(model.supports[frame.parentJoint]):
            continue
        problem = inertia_problem(inertials[frame.name])
        if problem:
            raise CpgtoolError(
                f"its <inertia> {problem}", file=str(path), field=f"link {frame.name!r}"
            )


def load_model(
    robot: str,
    base: str | Path | None = None,
    *,
    joints: Sequence[str] | None = None,
    held: Mapping[str, float] | None = None,
) -> pin.Model:
    """The pinocchio model of ``robot`` (see :func:`urdf_path`). With ``joints``, the model
    reduced to those joints (in their URDF order), every other joint held at ``held`` (rad or
    m; 0 where not given)."""
    path = urdf_path(robot, base)
    model = urdf_model(path)
    names = list(model.names[1:])
    check_inertias(path, model, names if joints is None else [j for j in joints if j in names])
    if joints is None:
        return model
    unknown = [j for j in joints if j not in names]
    if unknown:
        raise CpgtoolError(
            f"no joint {unknown[0]!r} in {path.name} (it has {', '.join(names)})",
            field="joints.names",
        )
    held = dict(held or {})
    stray = [j for j in held if j not in names or j in joints]
    if stray:
        raise CpgtoolError(
            f"{stray[0]!r} is not a held joint of {path.name} (held joints are "
            "the URDF joints not in joints.names)",
            field=f"joints.hold.{stray[0]}",
        )
    held = held_values(path, held, joints)
    q = pin.neutral(model)
    locked = []
    for name in names:
        if name in joints:
            continue
        jid = model.getJointId(name)  # one coordinate: urdf_model refuses the others
        q[model.joints[jid].idx_q] = float(held.get(name, 0.0))
        locked.append(jid)
    reduced = pin.buildReducedModel(model, locked, q)
    if list(reduced.names[1:]) != list(joints):  # the data's order is the labels'
        raise CpgtoolError(
            "joints.names must list joints in their URDF order: "
            f"{', '.join(n for n in names if n in joints)}",
            field="joints.names",
        )
    return reduced


def held_values(
    path: str | Path, held: Mapping[str, float], joints: Sequence[str]
) -> dict[str, float]:
    """``held`` with every mimic joint of the URDF ``path`` held where its master is (see the
    module); a mimic joint driven, or held elsewhere, is refused."""
    out = dict(held)
    for name, (master, factor, offset) in urdf_joints(path).mimics.items():
        if name in joints:
            raise CpgtoolError(
                f"joint {name!r} mimics {master!r}: cpgtool holds mimic joints (drive "
                f"{master!r} instead, or hold both)",
                field="joints.names",
            )
        if master in joints:
            raise CpgtoolError(
                f"joint {name!r} mimics {master!r}, which the CPG drives: cpgtool holds mimic "
                f"joints, so hold {master!r} too",
                field="joints.names",
            )
        follows = factor * out.get(master, 0.0) + offset
        if name in held and abs(held[name] - follows) > 1e-12 * max(1.0, abs(follows)):
            raise CpgtoolError(
                f"joint {name!r} mimics {master!r}, so it is held at {follows:g}, not "
                f"{held[name]:g} (give {master!r} only)",
                field=f"joints.hold.{name}",
            )
        out[name] = follows
    return out


def joint_kinds(model: pin.Model) -> tuple[str, ...]:
    """Per joint of a model of one-coordinate joints: "prismatic" (m) or "revolute" (rad)."""
    kinds = []
    for joint in model.joints[1:]:
        short = joint.shortname()
        kinds.append("prismatic" if short.startswith("JointModelP") else "revolute")
    return tuple(kinds)


def model_limits(model: pin.Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, velocity) of a model's joints, from its URDF."""
    return (
        np.array(model.lowerPositionLimit, dtype=float),
        np.array(model.upperPositionLimit, dtype=float),
        np.array(model.velocityLimit, dtype=float),
    )
