"""Stepping a plant under a controller, recording what a robot would feel, and stopping with a
reason when it fails: a non-finite or diverging state, or what a walker's fall criteria see.

A controller gives, for each control step k, the actuator commands (see
:mod:`cpgtool.plant.mujoco_model` for their meaning) from what it measures
(:mod:`cpgtool.plant.measurement`: the state and the feet's ground forces, delayed and
noisy as the run's sensors are). Pushes (:class:`~cpgtool.plant.settings.Push`) act on the
plant's push body as a constant force along world x over their duration. The rollout
records, per step and for the state at the start of that step: qpos, qvel, the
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

from cpgtool.plant.measurement import Measured, SensorModel, Sensors
from cpgtool.plant.mujoco_model import Plant
from cpgtool.plant.native_rollout import FAILURES, TICK_FAILED, WATCHED, NativeSteps, Watched
from cpgtool.plant.settings import Push

#: The true state, at once.
IDEAL_SENSORS = SensorModel()
#: the most control steps of one compiled call (a Ctrl-C is heard between calls)
NATIVE_BLOCK = 2000


class Controller(Protocol):
    plant: Plant

    def initial_state(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(qpos, qvel) to start from at step k: the reference's."""

    def apply(self, k: int, seen: Measured, ctrl: np.ndarray) -> None:
        """Write the actuator commands for step k into ``ctrl``, given what the controller
        measures at step k."""


class FailureCheck(Protocol):
    def __call__(self, k: int, data: mujoco.MjData) -> str | None:
        """A one-line cause if the robot failed at step k, else None."""

    def scan(self, k: int, qpos: np.ndarray, contacts: np.ndarray) -> tuple[int, str] | None:
        """The same over the steps k, k + 1, ... of a compiled block at once, from the state
        after each (qpos, (steps, nq)) and its contacts ((steps, 2): how many, the deepest
        one's distance): (the first failing step's offset, its cause), or None. A check
        without it, or without :meth:`watch`, keeps its rollout in Python."""

    def watch(self) -> Watched:
        """What the compiled blocks watch for this check (they stop at a step where it may
        have failed, and :meth:`scan` says)."""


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
    sensors: SensorModel = IDEAL_SENSORS,
    pushes: tuple[Push, ...] = (),
    native: bool = True,
) -> Rollout:
    """Step ``controller.plant`` n_steps times (one control step each) from the controller's
    step ``start``, where the plant starts on the reference, measured by ``sensors`` and
    pushed by ``pushes`` (their times on the controller's clock).

    A controller whose whole step is a compiled :class:`~cpgtool.plant.controller_tick.
    ControllerTick` (its ``native_tick``) runs in compiled blocks
    (:mod:`cpgtool.plant.native_rollout`) where every check can ``watch`` and ``scan`` a
    block, unless ``native=False``: the same steps, the same numbers, no Python between
    them (Python acts between blocks: the checks' causes, progress, a Ctrl-C)."""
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
    FT = np.empty((n_steps, feet.size, 3))
    now = np.zeros((feet.size, 3))
    if feet.size:
        mujoco.mj_rnePostConstraint(m, d)
        foot_forces(d.cfrc_ext[feet], d.subtree_com[root], now)
    sense = Sensors(sensors, plant.qpos_index, plant.dof_index)
    sense.start(d.qpos, d.qvel, now)
    push_force = _push_forces(pushes, dt, start, n_steps)
    if push_force is not None and plant.push_body < 0:
        raise ValueError("this plant has no body to push")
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
    call = getattr(controller, "native_tick", None)
    blocks = None
    scanned = all(hasattr(c, "scan") and hasattr(c, "watch") for c in checks)
    if native and call is not None and call.native and scanned:
        watched = tuple(c.watch() for c in checks)
        blocks = NativeSteps(call, plant, sensors, start, n_steps, push_force, watched)
        blocks.start(d, now)
        CT = np.empty((n_steps, 2))
    step, post = mujoco.mj_step, mujoco.mj_rnePostConstraint
    try:
        if blocks is not None:
            # blocks of the progress's interval (at most NATIVE_BLOCK steps), so it is said
            # at the steps the Python loop says it, and a Ctrl-C is heard between blocks
            block = min(report_every, NATIVE_BLOCK)
            a = 0
            while a < n_steps:
                count = min((a // block + 1) * block, n_steps) - a
                steps, code = blocks.run(d, a, count, Q, V, U, F, FT, CT, now)
                done = a + steps
                if code == TICK_FAILED:
                    raise FloatingPointError("generated function reported an error")
                after = np.vstack([Q[a + 1 : done], d.qpos[None, :]])  # after each step
                diverged = code not in (0, WATCHED)
                found: list[tuple[int, str]] = []
                for check in checks:
                    f = check.scan(start + a, after, CT[a:done])
                    if f is not None and (f[0] < steps - 1 or not diverged):  # MuJoCo's first
                        found.append(f)
                if found:  # the first step a check fails at (the first check at a tie)
                    offset, said = min(found, key=lambda f: f[0])
                    done = a + offset + 1
                    failure, when = said, (start + done) * dt
                    break
                if diverged:
                    failure = f"the simulation diverged (non-finite {FAILURES[code]})"
                    when = (start + done - 1) * dt
                    break
                if progress and (done - 1) // report_every != (a - 1) // report_every:
                    progress(done - 1, n_steps)  # a step Python would say it at has passed
                a = done  # after a watch's early stop its checks did not fail: go on
        else:
            for k in range(n_steps):
                Q[k], V[k] = d.qpos, d.qvel
                controller.apply(start + k, sense.read(d.qpos, d.qvel, now), d.ctrl)
                U[k] = d.ctrl
                if push_force is not None:
                    d.xfrc_applied[plant.push_body, 0] = push_force[k]
                step(m, d)
                F[k] = d.actuator_force
                if feet.size:
                    post(m, d)
                    now = foot_forces(d.cfrc_ext[feet], d.subtree_com[root], FT[k])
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
    Q, V, F, U, FT = Q[:done], V[:done], F[:done], U[:done], FT[:done]
    if not (np.isfinite(Q).all() and np.isfinite(V).all()):
        failure = failure or "the simulation diverged (non-finite state)"
    demand = plant.servo_force(U, Q[:, plant.qpos_index], V[:, plant.dof_index])
    return Rollout(
        dt * (start + np.arange(done)),
        Q,
        V,
        F,
        demand,
        FT,
        failure,
        when,
        interrupted,
        start=start,
    )


def _push_forces(
    pushes: tuple[Push, ...], dt: float, start: int, n_steps: int
) -> np.ndarray | None:
    """(n_steps,) the force along x during each step, or None without pushes. A push covers
    the whole steps from round(time / dt) for round(duration / dt) steps (at least one),
    with its force set so the impulse is exact."""
    if not pushes:
        return None
    force = np.zeros(n_steps)
    for p in pushes:
        first = int(round(p.time / dt))
        steps = max(1, int(round(p.duration / dt)))
        a, b = max(first - start, 0), min(first + steps - start, n_steps)
        if a < b:
            force[a:b] += p.impulse / (steps * dt)
    return force


def foot_forces(W: np.ndarray, P: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Into ``out`` (feet, 3) and returned: each foot's ground force along x and z and its
    centre of pressure x on the floor (z = 0), from MuJoCo's external wrench W (feet, 6) on
    the foot body (torque, force about the subtree centre of mass P (feet, 3)):
    x = c_x - (tau_y + c_z f_x) / f_z; NaN without force. Scalar arithmetic: it runs every
    step."""
    for i in range(out.shape[0]):
        fx, fz = W[i, 3], W[i, 5]
        out[i, 0], out[i, 1] = fx, fz
        out[i, 2] = P[i, 0] - (W[i, 1] + P[i, 2] * fx) / fz if fz > 1e-9 else np.nan
    return out
