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


class Controller(Protocol):
    plant: Plant

    def initial_state(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(qpos, qvel) to start from at step k: the reference's."""

    def apply(self, k: int, data: mujoco.MjData) -> None:
        """Write the actuator commands for step k into ``data.ctrl``, given the measured
        state in ``data``."""


class FailureCheck(Protocol):
    def __call__(self, k: int, data: mujoco.MjData) -> str | None:
        """A one-line cause if the robot failed at step k, else None."""


@dataclass
class Rollout:
    """What a closed-loop run recorded (arrays cut at the last completed step)."""

    t: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    force: np.ndarray  # applied actuator forces (N m)
    demand: np.ndarray  # requested, before the effort limits
    feet: np.ndarray  # (N, feet, 3): ground force x, z; centre of pressure x
    failure: str | None = None  # cause of an early stop
    failure_time: float | None = None
    interrupted: bool = False
    stats: dict = field(default_factory=dict)
    start: int = 0  # the controller step of the first sample

    @property
    def rows(self) -> np.ndarray:
        """The controller steps recorded (indices into the controller's reference)."""
        return self.start + np.arange(self.t.size)

    @property
    def completed(self) -> bool:
        return self.failure is None and not self.interrupted


def run_plant(
    controller: Controller,
    n_steps: int,
    checks: tuple[FailureCheck, ...] = (),
    progress: Callable[[int, int], None] | None = None,
    start: int = 0,
) -> Rollout:
    """Step ``controller.plant`` n_steps times (one control step each) from the controller's
    step ``start``, where the plant starts on the reference."""
    plant = controller.plant
    m = plant.model
    d = mujoco.MjData(m)
    qpos0, qvel0 = controller.initial_state(start)
    d.qpos[:], d.qvel[:] = qpos0, qvel0
    mujoco.mj_forward(m, d)
    dt = plant.timestep
    Q, V = np.empty((n_steps, m.nq)), np.empty((n_steps, m.nv))
    F, U = np.empty((n_steps, m.nu)), np.empty((n_steps, m.nu))
    feet = np.array([m.geom_bodyid[g] for g in plant.feet.values()], dtype=int)
    root = m.body_rootid[feet] if feet.size else feet
    W = np.empty((n_steps, feet.size, 6))
    P = np.empty((n_steps, feet.size, 3))
    # MuJoCo resets a simulation whose state or command is not finite, and says so here
    warnings = [
        (d.warning[int(w)], what)
        for w, what in (
            (mujoco.mjtWarning.mjWARN_BADQACC, "acceleration"),
            (mujoco.mjtWarning.mjWARN_BADQVEL, "velocity"),
            (mujoco.mjtWarning.mjWARN_BADQPOS, "position"),
            (mujoco.mjtWarning.mjWARN_BADCTRL, "actuator command"),
        )
    ]
    failure, when, done, interrupted = None, None, 0, False
    report_every = max(1, n_steps // 200)
    step, post = mujoco.mj_step, mujoco.mj_rnePostConstraint
    try:
        for k in range(n_steps):
            Q[k], V[k] = d.qpos, d.qvel
            controller.apply(start + k, d)
            U[k] = d.ctrl
            step(m, d)
            F[k] = d.actuator_force
            if feet.size:
                post(m, d)
                W[k], P[k] = d.cfrc_ext[feet], d.subtree_com[root]
            done = k + 1
            bad = [what for w, what in warnings if w.number]
            if bad:
                failure = f"the simulation diverged (non-finite {bad[0]})"
                when = (start + k) * dt
                break
            for check in checks:
                cause = check(start + k, d)
                if cause:
                    failure, when = cause, (start + k + 1) * dt
                    break
            if failure:
                break
            if progress and k % report_every == 0:
                progress(k, n_steps)
    except KeyboardInterrupt:
        interrupted = True
    Q, V, F, U, W, P = Q[:done], V[:done], F[:done], U[:done], W[:done], P[:done]
    if not (np.isfinite(Q).all() and np.isfinite(V).all()):
        failure = failure or "the simulation diverged (non-finite state)"
    demand = plant.servo_force(U, Q[:, plant.qpos_index], V[:, plant.dof_index])
    return Rollout(
        dt * (start + np.arange(done)),
        Q,
        V,
        F,
        demand,
        foot_wrenches(W, P),
        failure,
        when,
        interrupted,
        start=start,
    )


def foot_wrenches(W: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(N, feet, 3): each foot's ground force along x and z and its centre of pressure x on
    the floor (z = 0), from MuJoCo's external wrench on the foot body (torque, force about
    the subtree centre of mass c): x = c_x - (tau_y + c_z f_x) / f_z; NaN without force."""
    fx, fz = W[..., 3], W[..., 5]
    with np.errstate(invalid="ignore", divide="ignore"):
        cop = np.where(fz > 1e-9, P[..., 0] - (W[..., 1] + P[..., 2] * fx) / fz, np.nan)
    return np.stack([fx, fz, cop], axis=-1)
