"""The 3-link planar arm tests write as a URDF: links of 0.3 m about z, 1 kg each."""

from __future__ import annotations

from pathlib import Path

BOUNDS = ((-2.6, 2.6), (-2.4, 2.4), (-2.4, 2.4))


def planar_urdf(
    path: Path,
    types=("revolute",) * 3,
    *,
    effort: float = 50.0,
    continuous_bounds: str = "",
) -> Path:
    """Write the arm to ``path``: joint i of type ``types[i]`` (its revolute bounds
    :data:`BOUNDS`; a continuous joint's <limit> has ``continuous_bounds``, none by
    default), every joint 2 rad/s (or m/s) and ``effort``, then a fixed ``tip`` frame."""
    parts, parent = [], "base"
    for i, (kind, (lo, hi)) in enumerate(zip(types, BOUNDS, strict=True), start=1):
        origin = "0 0 0" if i == 1 else "0.3 0 0"
        bounds = f'lower="{lo}" upper="{hi}" ' if kind != "continuous" else continuous_bounds
        parts.append(f"""
  <joint name="j{i}" type="{kind}">
    <parent link="{parent}"/><child link="l{i}"/>
    <origin xyz="{origin}" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit {bounds}velocity="2.0" effort="{effort:g}"/>
  </joint>
  <link name="l{i}">
    <inertial><origin xyz="0.15 0 0"/><mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0085" iyz="0" izz="0.0085"/></inertial>
  </link>""")
        parent = f"l{i}"
    parts.append("""
  <joint name="tip_joint" type="fixed"><parent link="l3"/><child link="tip"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/></joint>
  <link name="tip"/>""")
    path.write_text(
        '<?xml version="1.0"?>\n<robot name="planar3">\n  <link name="base"/>'
        + "".join(parts)
        + "\n</robot>\n"
    )
    return path


def planar_recipe(urdf: str, joints: str = "", ik: str = "", radius: float = 0.1) -> str:
    """An ``arm_paths`` recipe for the arm at ``urdf`` (a path from the recipe's folder): one
    circle of ``radius`` m traced by the tip, position only; ``joints`` a ``[joints]`` table and
    ``ik`` more ``[ik]`` keys, as TOML text."""
    return f"""
[library]
name = "planar"
builder = "arm_paths"
robot = "{urdf}"
{joints}
[ik]
frame = "tip"
orientation = "free"
joint_margin_deg = 5
{ik}
[[motion]]
name = "circle"
type = "circle"
center = [0.5, 0.2, 0.0]
normal = [0, 0, 1]
start = [1, 0, 0]
radius = {radius}
nominal_period = 8.0
"""
