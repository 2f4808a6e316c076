"""Four arms of example-robot-data as vendors ship them, and a recipe for each: an ellipse
and a figure eight around the tool's position at a reference posture, its orientation held,
and a posture (``benchmarks/vendor_robots.py`` and the vendor-robot tests)."""

from __future__ import annotations

import sysconfig
import textwrap
from pathlib import Path

import numpy as np
import pinocchio as pin

from cpgtool.robots.shipped import load_model

ROBOTS = (
    Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data"
) / "robots"
#: name -> (URDF under ROBOTS, joints, tool frame, reference postures (deg), period (s))
ARMS = {
    "ur5": (
        "ur_description/urdf/ur5_robot.urdf",
        ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"]
        + ["wrist_1_joint", "wrist_2_joint", "wrist_3_joint"],
        "ee_link",
        [[0, -70, 90, -110, -90, 0]],
        10.0,
    ),
    "kinova": (
        "kinova_description/robots/kinova.urdf",
        [f"j2s6s200_joint_{i}" for i in range(1, 7)],
        "j2s6s200_end_effector",
        [[270, 160, 57, 240, 83, 75]],
        16.0,
    ),
    "baxter": (
        "baxter_description/urdf/baxter.urdf",
        ["left_s0", "left_s1", "left_e0", "left_e1", "left_w0", "left_w1", "left_w2"],
        "left_gripper",
        [[0, -30, 0, 60, 0, 60, 0], [0, 45, 0, 45, 0, 60, 0]],
        10.0,
    ),
    "tiago": (
        "tiago_description/robots/tiago.urdf",
        [f"arm_{i}_joint" for i in range(1, 8)],
        "arm_tool_link",
        [[40, -20, -60, 100, -90, 60, 0]],
        10.0,
    ),
}


def recipe(folder: Path, name: str, posture: list[float]) -> Path:
    """``folder/NAME.toml``: the arm's recipe around its tool at ``posture`` (deg)."""
    urdf, joints, frame, _, period = ARMS[name]
    model = load_model(str(ROBOTS / urdf), joints=joints)
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.radians(posture))
    pose = data.oMf[model.getFrameId(frame)]
    rpy = [round(float(v), 3) for v in np.degrees(pin.rpy.matrixToRpy(pose.rotation))]
    centre = [round(float(v), 4) for v in pose.translation]
    path = folder / f"{name}.toml"
    path.write_text(
        textwrap.dedent(f"""
        [library]
        name = "{name}"
        builder = "arm_paths"
        robot = "{ROBOTS / urdf}"
        [joints]
        names = {joints}
        [ik]
        frame = "{frame}"
        orientation_rpy_deg = {rpy}
        reference_posture_deg = {posture}
        joint_margin_deg = 5
        [[motion]]
        name = "ellipse"
        type = "ellipse"
        center = {centre}
        normal = [0, 0, 1]
        start = [1, 0, 0]
        radii = [0.06, 0.04]
        nominal_period = {period}
        [[motion]]
        name = "eight"
        type = "figure_eight"
        center = {centre}
        normal = [0, 0, 1]
        start = [0, 1, 0]
        size = [0.10, 0.05]
        nominal_period = {period * 1.2}
        [[motion]]
        name = "rest"
        type = "posture"
        center_of = "ellipse"
        """)
    )
    return path
