"""Your arm from its URDF: a recipe names the URDF, the frame to move and the task paths;
cpgtool solves the inverse kinematics with pinocchio and CasADi, fits each path's joint motion
as a Fourier series, verifies it against the path and stores a library. Then the CPG plays it
from wherever the arm is. The URDF here is a 3-link planar arm written by this script; put
your own path in ``robot`` (or a ``package://`` URI, or a shipped name such as ``iiwa14``).

    python examples/03_your_arm_from_urdf.py [FOLDER]
"""

import sys
import tempfile
from pathlib import Path

import numpy as np

from cpgtool import Gains, OnlineCPG
from cpgtool.library.build import build_library_file

folder = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="cpgtool-arm-"))
links = "".join(
    f"""
  <joint name="j{i}" type="revolute"><parent link="{"base" if i == 1 else f"l{i - 1}"}"/>
    <child link="l{i}"/><origin xyz="{0 if i == 1 else 0.3} 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" velocity="2.0" effort="50"/></joint>
  <link name="l{i}"><inertial><origin xyz="0.15 0 0"/><mass value="1.0"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0085" iyz="0" izz="0.0085"/></inertial></link>"""
    for i in (1, 2, 3)
)
(folder / "arm.urdf").write_text(
    f'<robot name="arm"><link name="base"/>{links}\n  <joint name="tip_joint" type="fixed">'
    '<parent link="l3"/><child link="tip"/><origin xyz="0.3 0 0"/></joint><link name="tip"/>'
    "</robot>\n"
)
(folder / "arm.toml").write_text("""
[library]
name = "arm_paths"
builder = "arm_paths"
robot = "arm.urdf"

[ik]
frame = "tip"
orientation = "free"      # position only: a planar arm cannot hold an orientation too
joint_margin_deg = 5

[[motion]]
name = "circle"
type = "circle"
center = [0.5, 0.2, 0.0]
normal = [0, 0, 1]
start = [1, 0, 0]
radius = 0.1
nominal_period = 8.0

[[motion]]
name = "rest"
type = "posture"
center_of = "circle"
""")
library = build_library_file(folder / "arm.toml", folder / "arm.h5", progress=lambda m: None)
print(f"library {folder / 'arm.h5'}: {library.names}, joints {library.joint_names}")
achieved = library["circle"].metadata["achieved"]  # measured with pinocchio on 4000 phases
print(f"the stored series misses the circle by {achieved['max_position_error_m'] * 1e3:.1e} mm")

gains = Gains(B=15, K=10, D=25, gamma=10)
cpg = OnlineCPG(library.limits, gains, library["circle"], y0=[0.3, 1.0, -0.8])
y = np.array([cpg.step(0.001)[0] for _ in range(20_000)])  # 20 s from an arbitrary posture
f, _, _ = library["circle"].evaluate([cpg.phi])
print(f"after 20 s the arm is {np.abs(y[-1] - f[0]).max():.2e} rad from the circle's motion")
