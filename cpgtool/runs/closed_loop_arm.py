"""The closed loop of a fixed-base arm: computed torque along the CPG output, judged on the
task frame's error (pinocchio forward kinematics of the measured joints against the
reference's) and on torque saturation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from cpgtool.core.errors import CpgtoolError
from cpgtool.plant.arm_control import ComputedTorque
from cpgtool.plant.mujoco_model import Plant, fixed_base_plant
from cpgtool.plant.rollout import Rollout
from cpgtool.plant.servo_gains import ServoGains
from cpgtool.plant.settings import PlantSettings
from cpgtool.robots.kinematics import CasadiKinematics
from cpgtool.robots.shipped import load_model, urdf_path
from cpgtool.runs.closed_loop_result import (
    ClosedLoopResult,
    ControllerClock,
    segment_windows,
    verdict_line,
)
from cpgtool.runs.simulation import SimulationResult

KIND = "arm"


@dataclass
class ArmSetup:
    result: SimulationResult
    settings: PlantSettings
    clock: ControllerClock
    model: object
    plant: Plant
    controller: ComputedTorque
    frame: str

    def new_checks(self) -> tuple:
        return ()


def setup(result: SimulationResult, settings: PlantSettings) -> ArmSetup:
    lib = result.schedule.library
    model = load_model(lib.robot)
    names = list(model.names[1:])
    if list(lib.joint_names) != names:
        raise CpgtoolError(f"the library's joints {lib.joint_names} are not the joints of "
                           f"{lib.robot}'s URDF {names}", field="robot")
    frame = str(lib.metadata.get("frame", model.frames[-1].name))
    clock = ControllerClock.of(result, settings.timestep)
    g = ServoGains.from_settings(settings, model, clock.reference.q[0], np.arange(model.nv))
    plant = fixed_base_plant(urdf_path(lib.robot), g.kp, g.kd, frames=(frame,),
                             timestep=settings.timestep)
    return ArmSetup(result, settings, clock, model, plant,
                    ComputedTorque(plant, model, clock.reference), frame)


def evaluate(s: ArmSetup, ro: Rollout, planned: tuple[int, int]) -> ClosedLoopResult:
    """The table, summary and verdict of a rollout asked to cover steps ``planned``."""
    n, rows = ro.t.size, ro.rows
    ref = s.clock.reference
    fk, _ = CasadiKinematics(s.model).functions(s.frame)
    p_sim = np.asarray(fk.map(n)(ro.qpos.T)[0]).T if n else np.empty((0, 3))
    p_ref = np.asarray(fk.map(n)(ref.q[rows].T)[0]).T if n else np.empty((0, 3))
    flange = np.linalg.norm(p_sim - p_ref, axis=1)
    joint_err = ro.qpos - ref.q[rows]
    limit = s.plant.effort_limit
    ratio = np.abs(ro.force) / limit
    saturated = np.any(np.abs(ro.demand) > limit * (1 + 1e-9), axis=1)
    names = s.plant.actuated
    seg_names = np.array([seg.motion.name for seg in s.result.trajectory.segments])
    cols = {"t": ro.t, "segment": s.clock.segment[rows],
            "motion": seg_names[s.clock.segment[rows]],
            "flange_error_m": flange}
    for j, name in enumerate(names):
        cols[f"{name}_error_rad"] = joint_err[:, j]
    for j, name in enumerate(names):
        cols[f"{name}_torque_Nm"] = ro.force[:, j]
    cols["peak_torque_ratio"] = ratio.max(axis=1) if n else np.empty(0)
    cols["saturated"] = saturated.astype(int)
    table = pd.DataFrame(cols)
    lines = []
    end = ro.t[-1] if n else 0.0
    for w in segment_windows(s.result, ro.t[0] if n else 0.0, end):
        r = (ro.t >= w["start_s"]) & (ro.t < w["end_s"])
        if not r.any():
            continue
        row = dict(w)
        row["max_flange_error_mm"] = 1e3 * float(flange[r].max())
        row["max_joint_error_rad"] = float(np.abs(joint_err[r]).max())
        row["peak_torque_ratio"] = float(ratio[r].max())
        row["saturated_samples"] = int(saturated[r].sum())
        lines.append(row)
    summary = pd.DataFrame(lines)
    peak = ratio.max(axis=0) if n else np.zeros(len(names))
    headline = {"max_flange_error_mm": 1e3 * float(flange.max()) if n else float("nan"),
                "max_joint_error_rad": float(np.abs(joint_err).max()) if n else float("nan"),
                "saturated_samples": int(saturated.sum()),
                "peak_torque_ratio": {nm: round(float(p), 4) for nm, p in
                                      zip(names, peak, strict=True)},
                "peak_torque_Nm": {nm: round(float(p), 1) for nm, p in
                                   zip(names, np.abs(ro.force).max(axis=0) if n else
                                       np.zeros(len(names)), strict=True)}}
    holds = (ro.completed and headline["max_flange_error_mm"] <= 1e3 *
             s.settings.max_flange_error and headline["saturated_samples"] == 0)
    parts = [f"max flange error {headline['max_flange_error_mm']:.4f} mm "
             f"(limit {1e3 * s.settings.max_flange_error:g})",
             f"{headline['saturated_samples']} saturated samples",
             "peak torque / limit " + ", ".join(f"{nm} {p:.0%}" for nm, p in
                                                zip(names, peak, strict=True))]
    verdict = verdict_line(holds, parts, ro.failure, ro.failure_time)
    return ClosedLoopResult("arm", s.result, s.settings, ro, table, summary, headline, holds,
                            verdict, {"flange": flange, "ratio": ratio,
                                      "limit": limit, "names": names})
