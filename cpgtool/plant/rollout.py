"""Stepping a plant under a controller, recording what a robot would feel, and stopping with a
reason when it fails: a non-finite or diverging state, or what a walker's fall criteria see.

A controller gives, for each control step k, the actuator commands (see
:mod:`cpgtool.plant.mujoco_model` for their meaning); it may read the measured state. The
rollout records, per step and for the state at the start of that step: qpos, qvel, the
actuator forces MuJoCo applied (after the effort limits) and the forces the controller asked
for (before them), and for every contact with the floor its point, normal force, force along
x and which foot it belongs to.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import mujoco
import numpy as np

from cpgtool.plant.mujoco_model import Plant

MAX_CONTACTS = 16


class Controller(Protocol):
    plant: Plant

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(qpos, qvel) at the first step."""

    def command(self, k: int, data: mujoco.MjData) -> np.ndarray:
        """Actuator commands for step k, given the measured state in ``data``."""


class FailureCheck(Protocol):
    def __call__(self, k: int, data: mujoco.MjData) -> str | None:
        """A one-line cause if the robot failed at step k, else None."""


@dataclass
class Rollout:
    """What a closed-loop run recorded (arrays cut at the last completed step)."""

    t: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    force: np.ndarray                 # applied actuator forces (N m)
    demand: np.ndarray                # requested, before the effort limits
    contacts: np.ndarray              # (N, MAX_CONTACTS, 4): x, normal force, x force, foot
    failure: str | None = None        # cause of an early stop
    failure_time: float | None = None
    interrupted: bool = False
    stats: dict = field(default_factory=dict)

    @property
    def completed(self) -> bool:
        return self.failure is None and not self.interrupted


def run_plant(controller: Controller, n_steps: int, checks: tuple[FailureCheck, ...] = (),
              progress: Callable[[int, int], None] | None = None) -> Rollout:
    """Step ``controller.plant`` n_steps times (one control step each)."""
    plant = controller.plant
    m = plant.model
    d = mujoco.MjData(m)
    qpos0, qvel0 = controller.initial_state()
    d.qpos[:], d.qvel[:] = qpos0, qvel0
    mujoco.mj_forward(m, d)
    dt = plant.timestep
    nq, nv, nu = m.nq, m.nv, m.nu
    Q, V = np.empty((n_steps, nq)), np.empty((n_steps, nv))
    F, C = np.empty((n_steps, nu)), np.empty((n_steps, nu))
    contacts = np.zeros((n_steps, MAX_CONTACTS, 4))
    contacts[:, :, 3] = -1
    foot_of_geom = np.full(m.ngeom, -1.0)
    for i, gid in enumerate(plant.feet.values()):
        foot_of_geom[gid] = i
    kp = m.actuator_gainprm[:, 0].copy()
    kd = -m.actuator_biasprm[:, 2].copy()
    qa, va = plant.qpos_index, plant.dof_index
    bad = int(mujoco.mjtWarning.mjWARN_BADQACC)
    failure, when, done, interrupted = None, None, 0, False
    report_every = max(1, n_steps // 200)
    try:
        for k in range(n_steps):
            Q[k], V[k] = d.qpos, d.qvel
            ctrl = controller.command(k, d)
            d.ctrl[:] = ctrl
            mujoco.mj_step(m, d)
            F[k] = d.actuator_force
            C[k] = kp * (ctrl - Q[k, qa]) - kd * V[k, va]
            n = d.ncon
            if n:
                _record_contacts(d, n, foot_of_geom, contacts[k])
            done = k + 1
            if d.warning[bad].number or not np.isfinite(d.qacc).all():
                failure, when = "the simulation diverged (non-finite acceleration)", k * dt
                break
            for check in checks:
                cause = check(k, d)
                if cause:
                    failure, when = cause, (k + 1) * dt
                    break
            if failure:
                break
            if progress and k % report_every == 0:
                progress(k, n_steps)
    except KeyboardInterrupt:
        interrupted = True
    if not np.isfinite(Q[:done]).all():
        failure = failure or "the simulation diverged (non-finite state)"
    return Rollout(dt * np.arange(done), Q[:done], V[:done], F[:done], C[:done],
                   contacts[:done], failure, when, interrupted)


def _record_contacts(d: mujoco.MjData, n: int, foot_of_geom: np.ndarray,
                     out: np.ndarray) -> None:
    c = d.contact
    n = min(n, MAX_CONTACTS)
    adr = c.efc_address[:n]
    live = adr >= 0
    if not live.any():
        return
    adr = adr[live]
    frame = c.frame[:n][live]
    fn, f1, f2 = d.efc_force[adr], d.efc_force[adr + 1], d.efc_force[adr + 2]
    rows = int(live.sum())
    geoms = c.geom[:n][live]
    # the force on the foot: the contact normal points from geom 1 to geom 2
    sign = np.where(foot_of_geom[geoms[:, 1]] >= 0, 1.0, -1.0)
    out[:rows, 0] = c.pos[:n, 0][live]
    out[:rows, 1] = sign * (fn * frame[:, 2] + f1 * frame[:, 5] + f2 * frame[:, 8])
    out[:rows, 2] = sign * (fn * frame[:, 0] + f1 * frame[:, 3] + f2 * frame[:, 6])
    out[:rows, 3] = np.maximum(foot_of_geom[geoms[:, 0]], foot_of_geom[geoms[:, 1]])
