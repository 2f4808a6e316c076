"""``cpgtool export ros2``: a run as a ROS 2 ``trajectory_msgs/JointTrajectory`` in YAML, with
the URDF's joint names and, per point, positions, velocities and accelerations (what
ros2_control's joint_trajectory_controller needs to interpolate with quintic splines, so the
acceleration stays continuous between points).

For an arm whose library joints are its URDF joints the run's y, ydot, yddot are written as
they are. A robot kind with coordinates of its own maps them with its ``urdf_joint_samples``
hook: for the biped the paper's coordinates become the URDF's six actuated joints (hip,
knee, ankle of each leg) through the walking view and the model's map
(:func:`cpgtool.walking.hooks.urdf_joint_samples`).

``chunk`` splits the run into messages of that many seconds for streaming: each is stamped
(``header.stamp``) with its start time from the run's start and its points' time_from_start
count from that stamp; the first point of a chunk follows the last point of the previous one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.names import yaml_string
from cpgtool.files.atomic_files import write_text
from cpgtool.files.output_paths import check_output_file
from cpgtool.library.robot_kinds import kind_hook
from cpgtool.runs.simulation import SimulationResult, load_result

#: the longest chunk and the finest (s)
CHUNK_RANGE = (1e-3, 1e6)


@dataclass(frozen=True)
class JointSamples:
    """Joint-space samples in the URDF's joints: names, times (N,), and (N, n) arrays."""

    names: tuple[str, ...]
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


def urdf_joint_samples(result: SimulationResult) -> JointSamples:
    """The run's output in the robot's URDF joints (see the module docstring)."""
    lib = result.schedule.library
    tr = result.trajectory
    in_urdf = kind_hook(lib.kind, "urdf_joint_samples")
    if in_urdf is not None:  # coordinates of its own (the biped's: cpgtool.walking.hooks)
        return in_urdf(result)
    model = lib.robot_model()
    names = tuple(model.names[1:])
    if tuple(lib.joint_names) != names:
        raise CpgtoolError(
            f"the library's joints {list(lib.joint_names)} are not the joints "
            f"of {lib.robot}'s URDF {list(names)}",
            field="robot",
        )
    return JointSamples(names, tr.t, tr.y, tr.ydot, tr.yddot)


def _duration(t: float) -> str:
    """A builtin_interfaces Duration / Time as YAML: whole seconds and nanoseconds."""
    ns = int(round(t * 1e9))
    return f"{{sec: {ns // 1_000_000_000}, nanosec: {ns % 1_000_000_000}}}"


def _numbers(v: np.ndarray) -> str:
    return "[" + ", ".join(repr(float(x)) for x in v) + "]"


def trajectory_yaml(samples: JointSamples, chunk: float | None = None) -> str:
    """The YAML text: one JointTrajectory document, or one per chunk (``---`` between)."""
    t = samples.t - samples.t[0]
    if chunk is None:
        starts = [0]
    else:
        if not (CHUNK_RANGE[0] <= chunk <= CHUNK_RANGE[1]) or not math.isfinite(chunk):
            raise CpgtoolError(
                f"must be in [{CHUNK_RANGE[0]:g}, {CHUNK_RANGE[1]:g}] s, got {chunk:g}",
                field="--chunk",
            )
        edges = np.arange(0.0, t[-1], chunk)
        starts = sorted({int(np.searchsorted(t, e - 1e-9)) for e in edges})
    bounds = [*starts, t.size]
    docs = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        stamp = 0.0 if chunk is None else t[a - 1] if a > 0 else 0.0
        lines = [
            "header:",
            f"  stamp: {_duration(stamp)}",
            "  frame_id: ''",
            "joint_names: [" + ", ".join(map(yaml_string, samples.names)) + "]",
            "points:",
        ]
        for k in range(a, b):
            lines += [
                f"- positions: {_numbers(samples.q[k])}",
                f"  velocities: {_numbers(samples.qd[k])}",
                f"  accelerations: {_numbers(samples.qdd[k])}",
                "  effort: []",
                f"  time_from_start: {_duration(t[k] - stamp)}",
            ]
        docs.append("\n".join(lines) + "\n")
    return "---\n".join(docs)


def export_ros2(
    run: SimulationResult | str | Path, out: str | Path, chunk: float | None = None
) -> Path:
    """Write a run (a result, or a run folder) as JointTrajectory YAML to ``out``
    (atomically; the path is checked before any work)."""
    out = check_output_file(out)
    result = run if isinstance(run, SimulationResult) else load_result(run)
    write_text(out, trajectory_yaml(urdf_joint_samples(result), chunk))
    return out
