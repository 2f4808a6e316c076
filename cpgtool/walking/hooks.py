"""What walking gives the generic layers through the ``biped`` robot kind
(:mod:`cpgtool.library.robot_kinds`): a commanded gait in a schedule, the check of the
transitions a schedule plays, the joint torques along a run, the run in the URDF's joints and
the switching figure's panels. Each is a few lines over the walking rooms below."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.motion import Motion
from cpgtool.export.ros2_trajectory import JointSamples
from cpgtool.files.fields import Fields
from cpgtool.library.store import MotionLibrary
from cpgtool.robots.kinematics import planar_root
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.simulation import SimulationResult
from cpgtool.walking.design.transition_check import stored_transition_report, transition_failures
from cpgtool.walking.gait_family import GaitFamily
from cpgtool.walking.model import biped_model
from cpgtool.walking.walks.walking_view import walking_view


def commanded_motion(
    table: Fields, library: MotionLibrary
) -> tuple[GaitFamily, tuple[float, float], Motion]:
    """A schedule segment's ``motion = {step_length = L, step_time = T}`` (and optionally
    ``family``): the library's gait family, the command (L, T) and the member there."""
    table.reject_unknown({"step_length", "step_time", "family"})
    L = table.number("step_length", positive=True)
    T = table.number("step_time", positive=True)
    name = table.string("family") if table.has("family") else None
    try:
        family = GaitFamily.from_library(library, name)
        family.require_inside(L, T)
    except CpgtoolError as err:
        raise table.error(err.message) from None
    return family, (L, T), family.gait(L, T)


def transition_rows(
    schedule: Schedule, progress: Callable[[str], None] | None = None
) -> list[dict]:
    """Every change of gait through a transition, checked again on a fine grid for balance
    (both zero moment points, in double support in both feet's frames), feet sliding or
    sinking, swing clearance, torques and accelerations against the gaits
    (:func:`~cpgtool.walking.design.transition_check.stored_transition_report`): the rows of
    ``validate``'s transition table."""
    motions = {m.name: m for m in schedule.library}
    reports: dict[str, dict[str, float]] = {}  # a transition played twice is checked once
    rows = []
    for i, seg in enumerate(schedule.segments):
        window = seg.motion.transition
        if window is None or not window.stances:
            continue
        if seg.motion.name not in reports:
            if progress:
                progress(f"checking the transition of segment {i} ({seg.motion.name})")
            reports[seg.motion.name] = stored_transition_report(motions, seg.motion)
        report = reports[seg.motion.name]
        failures = transition_failures(report)
        rows.append(
            {
                "segment": i,
                "transition": seg.motion.name,
                "source": window.source,
                "target": window.target,
                "start": seg.start,
                "window": window.window,
                "zmp_margin": min(
                    report["zmp_min_margin_m"],
                    report["zmp_double_support_other_frame_min_margin_m"],
                ),
                "clearance": report["swing_foot_mid_swing_clearance_m"],
                "torque_ratio": report["torque_peak_ratio"],
                "acceleration_ratio": report["acceleration_peak_ratio"],
                "ok": not failures,
                "verdict": "ok"
                if not failures
                else "; ".join(failures) + " (rebuild it with more steps, or through an "
                "intermediate gait)",
            }
        )
    return rows


def joint_torques(result: SimulationResult) -> np.ndarray:
    """tau(t) of the biped's six actuators along the CPG output (N m): inverse dynamics with
    the stance foot and its place from the walking view."""
    view = walking_view(result)
    tr = result.trajectory
    bm = biped_model()
    tau = np.empty((tr.t.size, 6))
    for s in (1, 2):
        for x0 in np.unique(view.stance_x[view.stance == s]):
            idx = np.flatnonzero((view.stance == s) & (view.stance_x == x0))
            tau[idx] = bm.joint_torques(tr.y[idx], tr.ydot[idx], tr.yddot[idx], s, x0)
    return tau


def urdf_joint_samples(result: SimulationResult) -> JointSamples:
    """The run in the URDF's six actuated joints (hip, knee, ankle of each leg): the paper's
    coordinates through the walking view and the model's map, rates and accelerations by
    automatic differentiation (the floating root is not a joint a controller commands)."""
    tr = result.trajectory
    bm = biped_model()
    view = walking_view(result)
    qp, vp, ap = bm.pinocchio_trajectory(tr.y, tr.ydot, tr.yddot, view.stance, view.stance_x)
    n_root = len(planar_root(bm.model))
    names = tuple(bm.model.names[1 + n_root :])
    return JointSamples(names, tr.t, qp[:, n_root:], vp[:, n_root:], ap[:, n_root:])


def switching_panels(result: SimulationResult) -> list[tuple[str, np.ndarray, bool]]:
    """The switching figure's walking panels: the zero moment point's margin (eq. 21, cm,
    clipped to +-50) and max_j |torque_j| along the run."""
    view = walking_view(result)
    return [
        ("ZMP margin (cm,\nclipped to +-50)", np.clip(view.margin, -0.5, 0.5) * 100, True),
        ("max |torque| (N m)", np.abs(view.torques()).max(axis=1), False),
    ]
