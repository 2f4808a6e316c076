"""Fig. 16's experiment: trajectory tracking (AS, gamma = 0) against limit-cycle tracking
(AOS, gamma > 0) at alike control effort.

A schedule with a ``[comparison]`` table runs twice: AOS with its ``[cpg]`` gains, and AS with
gamma = 0 and B, K, D scaled by one factor c (which keeps K D / B^2, so A3.2, unchanged). With
``match_effort = true`` c is found by bisection so that the RMS joint-torque norm over the
first ``window`` seconds (the robot kind's joint torques along the CPG output: for the biped
inverse dynamics with the stance rule of :mod:`cpgtool.walking.walks.walking_view`) equals
the AOS run's. Convergence: the first time after which
|e1| = |s1 - g_p(phi)| stays under ``convergence_tolerance``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.gains import Gains
from cpgtool.library.robot_kinds import kind_hook
from cpgtool.runs.comparison_settings import ComparisonSettings
from cpgtool.runs.convergence import time_to_converge
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.simulation import SimulationResult, simulate


def torque_norm(result: SimulationResult) -> np.ndarray:
    """|tau|(t) of the robot's actuators along the CPG output (N m), from the library's robot
    kind (``joint_torques``: the biped's inverse dynamics along its walking view)."""
    torques = kind_hook(result.schedule.library.kind, "joint_torques")
    if torques is None:
        raise CpgtoolError(
            "the AS/AOS effort comparison needs a library whose robot kind gives joint torques "
            "along a run (biped gaits)",
            field="comparison",
        )
    return np.linalg.norm(torques(result), axis=1)


def e1_norm(result: SimulationResult) -> np.ndarray:
    return np.linalg.norm(result.trajectory.e1, axis=1)


@dataclass
class Comparison:
    settings: ComparisonSettings
    runs: dict[str, SimulationResult]
    torque: dict[str, np.ndarray]
    scale: float

    def table(self) -> pd.DataFrame:
        rows = []
        w = self.settings.window
        for name, r in self.runs.items():
            t = r.t
            inside = t <= w
            tau = self.torque[name]
            g = r.schedule.gains
            rows.append(
                {
                    "mode": name,
                    "gamma": g.gamma,
                    "B": g.B[0],
                    "K": g.K[0],
                    "D": g.D[0],
                    "gain_scale": self.scale if name == "AS" else 1.0,
                    "rms_torque_norm_Nm": float(np.sqrt(np.mean(tau[inside] ** 2))),
                    "peak_torque_norm_Nm": float(tau[inside].max()),
                    "convergence_time_s": time_to_converge(
                        t, e1_norm(r), self.settings.convergence_tolerance, 0.0
                    ),
                    "convergence_tolerance": self.settings.convergence_tolerance,
                    "window_s": w,
                }
            )
        return pd.DataFrame(rows)


def _with_gains(schedule: Schedule, gains: Gains) -> Schedule:
    return dataclasses.replace(schedule, gains=gains)


def run_comparison(schedule: Schedule, settings: ComparisonSettings, progress=None) -> Comparison:
    g = schedule.gains
    aos = simulate(schedule)
    tau_aos = torque_norm(aos)
    inside = aos.t <= settings.window
    target = float(np.sqrt(np.mean(tau_aos[inside] ** 2)))

    def as_run(c):
        gains = Gains(g.B * c, g.K * c, g.D * c, 0.0, g.p)
        r = simulate(_with_gains(schedule, gains))
        tau = torque_norm(r)
        return r, tau, float(np.sqrt(np.mean(tau[inside] ** 2)))

    c = 1.0
    r_as, tau_as, effort = as_run(c)
    if settings.match_effort:
        lo, hi = np.log(settings.scale_range[0]), np.log(settings.scale_range[1])
        if effort > target:
            hi = 0.0
        else:
            lo = 0.0
        for _ in range(40):
            if abs(effort - target) <= settings.effort_rtol * target:
                break
            mid = 0.5 * (lo + hi)
            c = float(np.exp(mid))
            r_as, tau_as, effort = as_run(c)
            if progress:
                progress(f"  AS gain scale {c:.4f}: RMS |tau| {effort:.3f} N m (AOS {target:.3f})")
            if effort > target:
                hi = mid
            else:
                lo = mid
    return Comparison(settings, {"AOS": aos, "AS": r_as}, {"AOS": tau_aos, "AS": tau_as}, c)


def write_comparison(comp: Comparison, out: Path) -> list[Path]:
    from cpgtool.files.tables import write_table

    paths = []
    for name, r in comp.runs.items():
        paths += r.write(out / name)
    paths.append(write_table(comp.table(), out / "comparison.csv"))
    return paths
