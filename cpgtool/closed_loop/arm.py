"""The closed loop of a fixed-base arm: computed torque along the CPG output, judged on the
task frame's error (pinocchio forward kinematics of the measured joints against the
reference's) and on torque saturation."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import pandas as pd

from cpgtool.closed_loop.result import (
    Actuation,
    ClosedLoopResult,
    ControllerClock,
    verdict_line,
    windows_of,
)
from cpgtool.core.errors import CpgtoolError
from cpgtool.engine.row_map import row_map
from cpgtool.plant.arm_control import ComputedTorque, arm_plant
from cpgtool.plant.mujoco_model import Plant
from cpgtool.plant.rollout import Rollout
from cpgtool.plant.settings import PlantSettings
from cpgtool.robots.dynamics import model_fingerprint
from cpgtool.robots.kinematics import CasadiKinematics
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
    if settings.cpg != "planned":
        raise CpgtoolError(
            'the CPG in the loop (cpg = "online") is built for walkers: an arm plays the '
            "written run",
            field="cpg",
        )
    model = lib.robot_model()  # reduced to the library's joints
    names = list(model.names[1:])
    if list(lib.joint_names) != names:
        raise CpgtoolError(
            f"the library's joints {lib.joint_names} are not the joints of its robot model {names}",
            field="robot",
        )
    frame = str(lib.metadata.get("frame", model.frames[-1].name))
    clock = ControllerClock.of(result, settings.timestep)
    ref = clock.reference
    plant = arm_plant(lib, model, settings, frame, ref.q[0], ref.q)
    controller = ComputedTorque(
        plant,
        model,
        clock.reference,
        tool=frame if settings.load_estimation else None,
        delay_steps=settings.delay_steps,
    )
    _require_executable(controller, plant, clock.reference.t)
    return ArmSetup(result, settings, clock, model, plant, controller, frame)


def _require_executable(controller: ComputedTorque, plant: Plant, t: np.ndarray) -> None:
    """Refuse, before simulating, a run whose own feedforward (the torque the reference needs,
    RNEA with the URDF's losses) exceeds an effort limit: no servo can track it."""
    effort = plant.effort_limit
    if not np.all(np.isfinite(effort)) or np.any(effort <= 0):
        return
    need = np.abs(controller.feedforward)
    ratio = need.max(axis=0) / effort
    j = int(np.argmax(ratio))
    if ratio[j] > 1.0:
        k = int(np.argmax(need[:, j]))
        raise CpgtoolError(
            f"the reference needs {need[k, j]:.4g} N m at joint {plant.actuated[j]} (t = "
            f"{t[k]:.3f} s, RNEA of the run), over its effort limit of {effort[j]:.4g} N m: "
            "the arm cannot execute this run (a slower period, or a path nearer the "
            "arm's base)",
        )


def _flange_error_function(model, frame: str) -> ca.Function:
    """(q, q_ref) -> the distance between the frame's positions at the two (pinocchio's
    forward kinematics in CasADi, held to pinocchio to 1e-9)."""
    kin = CasadiKinematics(model)
    q, q_ref = ca.SX.sym("q", model.nq), ca.SX.sym("q_ref", model.nq)
    gap = kin.placement(q, frame)[1] - kin.placement(q_ref, frame)[1]
    return ca.Function("flange_error", [q, q_ref], [ca.norm_2(gap)])


def evaluate(s: ArmSetup, ro: Rollout, planned: tuple[int, int]) -> ClosedLoopResult:
    """The table, summary and verdict of a rollout asked to cover steps ``planned``."""
    n, rows = ro.t.size, ro.rows
    ref = s.clock.reference
    q_sim = ro.qpos[:, s.plant.qpos_index]
    flange = np.zeros(0)
    if n:
        key = (model_fingerprint(s.model), s.frame)
        fk = row_map("arm_flange_error", key, lambda: _flange_error_function(s.model, s.frame))
        (flange,) = fk.along(q_sim, ref.q[rows])
        flange = flange[:, 0]
    act = Actuation(ro, s.plant.actuated, s.plant.effort_limit, q_sim - ref.q[rows])
    names = act.names
    table = pd.DataFrame(
        {
            **s.clock.sample_columns(rows, ro.t),
            "flange_error_m": flange,
            **act.error_columns(),
            **act.torque_columns(),
            **act.limit_columns(),
        }
    )
    lines = []
    for row, r in windows_of(s.result, ro.t):
        row["max_flange_error_mm"] = 1e3 * float(flange[r].max())
        row.update(act.window(r))
        lines.append(row)
    summary = pd.DataFrame(lines)
    peak = act.peak_ratio
    headline = {
        "max_flange_error_mm": 1e3 * float(flange.max()) if n else float("nan"),
        **act.headline(),
    }
    holds = (
        ro.completed
        and headline["max_flange_error_mm"] <= 1e3 * s.settings.max_flange_error
        and headline["saturated_samples"] == 0
    )
    parts = [
        f"max flange error {headline['max_flange_error_mm']:.4f} mm "
        f"(limit {1e3 * s.settings.max_flange_error:g} mm)",
        f"{headline['saturated_samples']} saturated samples",
        "peak torque / limit "
        + ", ".join(f"{nm} {p:.0%}" for nm, p in zip(names, peak, strict=True)),
    ]
    verdict = verdict_line(holds, parts, ro.failure, ro.failure_time)
    return ClosedLoopResult(
        "arm",
        s.result,
        s.settings,
        ro,
        table,
        summary,
        headline,
        holds,
        verdict,
        {"flange": flange, "ratio": act.ratio, "limit": act.limit, "names": names},
    )
