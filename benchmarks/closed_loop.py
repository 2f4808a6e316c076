"""Closed-loop benchmark: simulated seconds per wall second (run: python benchmarks/closed_loop.py).

Simulates the shipped smooth-switching experiments (``iiwa_rehab``: the iiwa, 120 s;
``biped_walk``: the biped, 95 s), then drives each robot through MuJoCo at 1 kHz two ways in
the same process:

* cpgtool: the feedforward computed once along the whole reference (RNEA; for the biped, the
  vectorised load-shared ground-wrench solve), the PD inside MuJoCo's actuators, per step only
  the torso term and the recording; the feet's ground wrenches from MuJoCo's external forces;
* naive: what one writes first: per step, pinocchio's RNEA of the reference (for the biped
  also the foot Jacobians and the wrench solve), the PD in Python, and every contact's force
  from ``mj_contactForce``.

Both run the ideal loop (``servo = "implicit"``, no delay: the PD inside MuJoCo's actuators),
start on the reference and must agree (their final states are compared, over the steps
cpgtool's rollout ran: without the weight feedback, which the naive loop does not have, the
ideal loop's biped falls at 27.3 s). Then the default, realistic loop end to end
(``cpgtool closed-loop --no-switches`` without writing: explicit servo torques from 1 ms late
measurements, the walker's weight feedback, ankle limits, capture point feedback and swing
foot hold, the arm's online load estimate), and for the biped also with the CPG in the loop
(``--cpg online``). The realistic loop's rollout alone is also timed two ways: in compiled
blocks (the controller's generated tick with MuJoCo's step, no Python between steps: the
default) and the same tick stepped from Python each step (the baseline; their states are
compared). Times are the best of three repeats, the setup (reference, feedforward) reported
separately.
"""

from __future__ import annotations

import dataclasses
import platform
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from cpgtool.closed_loop.run import prepare
from cpgtool.runs.simulate_file import simulate_file

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def naive_rollout(setup, model, steps: int) -> tuple[float, np.ndarray]:
    """Per-step Python computed torque (and ground-wrench split for a walker), ``steps``
    steps."""
    plant = setup.plant
    m = plant.model
    d = mujoco.MjData(m)
    ref = setup.controller.reference
    kp, kd = plant.kp.copy(), plant.kd.copy()
    # the same actuators used as plain motors: ctrl such that force = tau
    data = model.createData()
    d.qpos[:], d.qvel[:] = ref.q[0], ref.qd[0]
    mujoco.mj_forward(m, d)
    qa, va = plant.qpos_index, plant.dof_index
    walker = bool(plant.root)
    feet = [model.getFrameId(f) for f in plant.feet]
    shares = getattr(setup.controller, "shares", None)  # (N, 2) for a walker
    weights = np.array([1.0, 1.0, 0.15**2])
    force = np.zeros(6)
    total = np.zeros(3)
    t0 = time.perf_counter()
    for k in range(steps):
        tau = pin.rnea(model, data, ref.q[k], ref.qd[k], ref.qdd[k])
        if walker:
            pin.computeJointJacobians(model, data, ref.q[k])
            pin.updateFramePlacements(model, data)
            Js = [
                pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED)[[0, 2, 4]]
                for f in feet
            ]
            A = np.hstack([J[:, :3].T for J in Js])
            W = np.concatenate([s * weights for s in shares[k]])
            w = W * (A.T @ np.linalg.solve((A * W) @ A.T, tau[:3]))
            for i, J in enumerate(Js):
                tau = tau - J.T @ w[3 * i : 3 * i + 3]
        ff = tau[va]
        pd = kp * (ref.q[k, qa] - d.qpos[qa]) + kd * (ref.qd[k, va] - d.qvel[va])
        if walker:  # torso pitch through the loaded hips, as the controller does
            c = setup.controller
            u = c._torso.kp * (d.qpos[2] - ref.q[k, 2]) + c._torso.kd * (d.qvel[2] - ref.qd[k, 2])
            pd[list(c._hips)] += shares[k] * u
        # the actuator is kp (ctrl - q) - kd qd: choose ctrl so it applies ff + pd
        d.ctrl[:] = d.qpos[qa] + (ff + pd + kd * d.qvel[va]) / kp
        mujoco.mj_step(m, d)
        for i in range(d.ncon):
            mujoco.mj_contactForce(m, d, i, force)
            total += force[:3]
    return time.perf_counter() - t0, d.qpos.copy()


def ours(setup) -> tuple[float, np.ndarray, int]:
    from cpgtool.plant.rollout import run_plant

    t0 = time.perf_counter()
    ro = run_plant(setup.controller, setup.controller.reference.t.size, setup.new_checks())
    # the rollout records the state before each step: its last is after steps - 1 steps
    return time.perf_counter() - t0, ro.qpos[-1], ro.t.size - 1


def end_to_end(run: Path, cpg: str | None = None) -> float:
    """What ``cpgtool closed-loop --no-switches [--cpg CPG]`` computes, without writing: read
    the run, build the reference, plant and controller, simulate, evaluate."""
    from cpgtool.closed_loop.run import closed_loop

    t0 = time.perf_counter()
    closed_loop(run, prepared=prepare(run, cpg=cpg))
    return time.perf_counter() - t0


def realistic_rollouts(run: Path) -> tuple[float, float, float, float]:
    """(compiled, Python, simulated s, largest state difference): the default realistic loop's
    rollout alone (no read, prepare or evaluate), in compiled blocks (the default) and
    stepped from Python, the same generated controller tick each step (the baseline in the
    same run: what every closed loop did before the compiled blocks)."""
    from cpgtool.plant.rollout import run_plant

    module, setup = prepare(run)
    settings = setup.settings
    times, finals = {}, {}
    for native in (True, False):
        best, ro = float("inf"), None
        for _ in range(3 if native else 1):
            setup.controller.initial_state(0)
            t0 = time.perf_counter()
            ro = run_plant(
                setup.controller,
                setup.controller.reference.t.size,
                setup.new_checks(),
                sensors=settings.sensors(),
                pushes=settings.push,
                native=native,
            )
            best = min(best, time.perf_counter() - t0)
        times[native], finals[native] = best, ro.qpos
    gap = float(np.abs(finals[True] - finals[False]).max())
    return times[True], times[False], (finals[True].shape[0] - 1) * settings.timestep, gap


def mujoco_alone(run: Path, cpg: str | None = None) -> tuple[float, float]:
    """(wall, simulated): MuJoCo stepping the realistic run's plant, its contacts included,
    with the commands the realistic loop sent replayed (no controller, no Python per step
    but the command's copy): what the physics alone costs."""
    from cpgtool.closed_loop.run import closed_loop

    module, setup = prepare(run, cpg=cpg)
    ro = closed_loop(run, prepared=(module, setup)).rollout
    plant = setup.plant
    m, d = plant.model, mujoco.MjData(plant.model)
    assert plant.explicit, "the realistic loop's servo is explicit: its commands are torques"
    commands = np.ascontiguousarray(ro.demand)  # explicit: the command is the torque
    d.qpos[:], d.qvel[:] = ro.qpos[0], ro.qvel[0]
    mujoco.mj_forward(m, d)
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for u in commands:
        d.ctrl[:] = u
        step(m, d)
    return time.perf_counter() - t0, (len(commands) - 1) * plant.timestep


def main():
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("iiwa_rehab", "biped_walk"):
            run = Path(tmp) / name
            simulate_file(EXPERIMENTS / f"{name}.toml", run)
            t0 = time.perf_counter()
            plant = prepare(run)[1].settings
            ideal = dataclasses.replace(  # the naive loop has none of the walker's feedbacks
                plant,
                servo="implicit",
                delay=0.0,
                weight_feedback=False,
                cop_feedback=0.0,
                swing_feedback=0.0,
                step_feedback=0.0,
            )
            module, setup = prepare(run, settings=ideal)
            t_setup = time.perf_counter() - t0
            model = _model(setup)
            simulated = (setup.controller.reference.t.size - 1) * setup.plant.timestep
            best = {}
            # the ideal loop of the biped falls at 27.3 s (without the weight feedback, which
            # the naive loop does not have): both are compared over the steps ours ran
            steps = ours(setup)[2]
            compared = steps * setup.plant.timestep
            for label, fn, args in (
                ("cpgtool", lambda s: ours(s)[:2], (setup,)),
                ("naive", naive_rollout, (setup, model, steps)),
            ):
                times, final = [], None
                for _ in range(3):
                    wall, final = fn(*args)
                    times.append(wall)
                best[label] = (min(times), final)
            gap = float(np.abs(best["cpgtool"][1] - best["naive"][1]).max())
            whole = min(end_to_end(run) for _ in range(3))
            for label in ("cpgtool", "naive"):
                wall = best[label][0]
                rows.append(
                    (
                        name,
                        label,
                        compared,
                        wall,
                        compared / wall,
                        t_setup if label == "cpgtool" else 0.0,
                        gap,
                    )
                )
            rows.append(
                (
                    name,
                    "cpgtool end to end, the realistic loop (read, prepare, simulate, evaluate)",
                    simulated,
                    whole,
                    simulated / whole,
                    0.0,
                    0.0,
                )
            )
            fast, slow, span_r, gap_r = realistic_rollouts(run)
            for label, wall in (
                ("the realistic loop's rollout alone, compiled blocks (native_rollout.c)", fast),
                ("the realistic loop's rollout alone, the same tick stepped from Python", slow),
            ):
                rows.append((name, label, span_r, wall, span_r / wall, 0.0, gap_r))
            physics, span = min(mujoco_alone(run) for _ in range(3))
            rows.append(
                (
                    name,
                    "MuJoCo alone: the same plant and contacts, the realistic loop's commands "
                    "replayed (no controller)",
                    span,
                    physics,
                    span / physics,
                    0.0,
                    0.0,
                )
            )
            if setup.plant.root:  # a walker: also with the CPG in the loop
                online = min(end_to_end(run, "online") for _ in range(3))
                rows.append(
                    (
                        name,
                        "cpgtool end to end, the realistic loop with the CPG in the loop "
                        "(--cpg online: the oscillator, the sample and the feedforward per step)",
                        simulated,
                        online,
                        simulated / online,
                        0.0,
                        0.0,
                    )
                )
    print(
        f"closed loop at 1 kHz, {platform.processor() or platform.machine()}, "
        f"MuJoCo {mujoco.__version__}"
    )
    print("| run | rollout | simulated (s) | wall (s) | real-time factor | setup (s) | state gap |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r[0]} | {r[1]} | {r[2]:.0f} | {r[3]:.2f} | {r[4]:.1f}x | "
            f"{r[5]:.1f} | " + (f"{r[6]:.1e} |" if r[6] else "|")
        )


def _model(setup):
    from cpgtool.robots.shipped import load_model

    return load_model(setup.result.schedule.library.robot)


if __name__ == "__main__":
    main()
