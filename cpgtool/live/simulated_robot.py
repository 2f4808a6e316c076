"""``cpgtool simulated-robot``: an arm in MuJoCo standing in for a real one on ROS 2 topics.

It does what a ros2_control robot with a joint_trajectory_controller (or a forward command
controller) and a joint_state_broadcaster does, in real time at the plant's rate: takes the
newest command on ``/CONTROLLER/joint_trajectory`` (the first point's positions, velocities,
accelerations) or ``/CONTROLLER/commands`` (positions, or velocities), tracks it with
computed torque (RNEA of the reference with the URDF's joint losses, and the servo's PD on
the measured joints, as ``closed-loop`` does; the schedule's ``[plant]`` gives the servo,
its delay, noise and model error), and publishes ``sensor_msgs/JointState`` (positions,
velocities, efforts) on ``/joint_states`` each step. Until the first command it holds the
schedule's initial posture. It measures the tool frame's distance from where the reference
puts it (pinocchio's forward kinematics of the measured joints and of the reference's).
``silent_after`` stops its joint states (a broken link, a crashed driver) to test what the
stream does without feedback.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from cpgtool.core.errors import CpgtoolError
from cpgtool.library.robot_kinds import kind_hook
from cpgtool.live import cdr_codec
from cpgtool.live.dds_bus import SENSOR_QOS, WRITER_QOS, DdsBus, take_raw, write_raw
from cpgtool.live.ros2_messages import Float64MultiArray, JointState, JointTrajectory
from cpgtool.live.stream import StreamSettings
from cpgtool.live.tick_clock import TickClock, TickStats, steady_heap
from cpgtool.plant.arm_control import arm_plant, joint_loss_torques
from cpgtool.plant.measurement import Sensors
from cpgtool.runs.schedule import Schedule


@dataclass(frozen=True)
class RobotReport:
    seconds: float
    commands: int
    max_flange_error_m: float
    worst_at_s: float  # when, from the robot's start
    max_torque_share: float  # of the effort limit
    timing: TickStats
    rate: float

    def lines(self) -> list[str]:
        return [
            f"simulated robot: {self.seconds:.3f} s, {self.commands} commands heard; flange "
            f"within {1e3 * self.max_flange_error_m:.3f} mm of the reference while "
            f"commanded (worst at {self.worst_at_s:.3f} s); torque at most "
            f"{100 * self.max_torque_share:.1f} % of the effort limit",
            "timing: " + self.timing.line(self.rate),
        ]


class _Commands:
    """The newest command as (q_ref, qd_ref, qdd_ref) in the plant's joint order."""

    def __init__(self, bus: DdsBus, settings: StreamSettings, names: tuple[str, ...], dt: float):
        self.interface = settings.interface
        kind = JointTrajectory if self.interface == "trajectory" else Float64MultiArray
        self._reader = bus.reader(settings.topic, kind, SENSOR_QOS)
        self.names = names
        self.order = (
            np.arange(len(names))
            if settings.joints is None
            else np.array([settings.joints.index(n) for n in names])
        )
        self._dt = dt
        self.heard = 0
        self.ref: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._history: list[np.ndarray] = []  # the last two position commands
        self.lead = dt  # s: the newest point's time_from_start (a tick for a command array)
        self.at = 0  # monotonic ns of the newest command

    def reference(self, hold):
        """The reference now: the newest command's, or, once it is older than its own
        ``time_from_start`` and a tick, its position held at rest (as joint_trajectory_
        controller holds the end of a trajectory); ``hold`` before any command. And
        whether it is fresh."""
        if self.ref is None:
            return hold, False
        if (time.monotonic_ns() - self.at) * 1e-9 > self.lead + self._dt:
            n = self.ref[0].size
            return (self.ref[0], np.zeros(n), np.zeros(n)), False
        return self.ref, True

    def poll(self) -> None:
        samples = take_raw(self._reader, 64)
        if not samples:
            return
        self.heard += len(samples)
        self.at = time.monotonic_ns()
        n = len(self.names)
        try:
            if self.interface == "trajectory":
                names, point, self.lead = cdr_codec.read_joint_trajectory(samples[-1])
                if point is None or sorted(names) != sorted(self.names):
                    return  # not these joints: a controller refuses it too
                at = np.array([names.index(j) for j in self.names])  # by name, as JTC maps
                q, qd, qdd = (np.asarray(v)[at] if v.size else np.zeros(n) for v in point)
                self.ref = (q, qd, qdd)
                return
            arrays = [cdr_codec.read_float64_multi_array(b) for b in samples[-2:]]
        except (cdr_codec.CdrError, UnicodeDecodeError, IndexError):
            return  # a malformed message: ignored, as a controller would
        if any(a.size != n for a in arrays):
            return
        value = arrays[-1][self.order]
        if self.interface == "position":
            # the rate between consecutive commands (one a tick) for the feedforward; no
            # acceleration (a second difference of commands sent with jitter is noise)
            h = self._history = (self._history + [a[self.order] for a in arrays])[-2:]
            qd = (h[-1] - h[-2]) / self._dt if len(h) > 1 else np.zeros(n)
            self.ref = (value, qd, np.zeros(n))
        elif self.ref is not None:
            self.ref = (self.ref[0] + self._dt * value, value, np.zeros(n))


def simulated_robot(
    schedule: Schedule,
    settings: StreamSettings | None = None,
    *,
    duration: float | None = None,
    silent_after: float | None = None,
    bus: DdsBus | None = None,
    say: Callable[[str], None] = lambda line: None,
    interrupted: Callable[[], bool] = lambda: False,
) -> RobotReport:
    """Run the schedule's robot on DDS for ``duration`` s (the schedule's by default)."""
    lib = schedule.library
    settings = (settings or StreamSettings()).checked(lib)
    for key, value in (("duration", duration), ("silent_after", silent_after)):
        lo = 0.0 if key == "silent_after" else 1e-3
        if value is not None and not (lo <= value <= 1e6):
            raise CpgtoolError(f"must be in [{lo:g}, 1e6] s, got {value!r}", field=key)
    if kind_hook(lib.kind, "closed_loop") is not None:
        raise CpgtoolError(
            f"the simulated robot is a fixed-base arm; {lib.name} is a {lib.kind}",
            field="library",
        )
    model = lib.robot_model()
    names = tuple(model.names[1:])
    if tuple(lib.joint_names) != names:
        raise CpgtoolError(
            f"the library's joints {list(lib.joint_names)} are not its robot's {list(names)}",
            field="robot",
        )
    if settings.joints is not None and sorted(settings.joints) != sorted(names):
        raise CpgtoolError(
            f"the controller's joints {list(settings.joints)} are not the robot's {list(names)}",
            field="joints",
        )
    ps = schedule.plant
    frame = str(lib.metadata.get("frame", model.frames[-1].name))
    n = len(names)
    lim = lib.limits
    q0 = lim.center + lim.half_range * np.tanh(schedule.x0[:n])
    # the servo held stable at its delay over every motion's postures (as closed-loop holds
    # it over the run's): 50 samples a cycle of each
    postures = np.vstack([_cycle(motion) for motion in lib])
    plant = arm_plant(lib, model, ps, frame, q0, postures)
    dt = plant.timestep
    total = schedule.duration if duration is None else float(duration)
    own_bus = bus is None
    bus = DdsBus(settings.domain) if bus is None else bus
    try:
        commands = _Commands(bus, settings, names, dt)
        states = bus.writer(settings.joint_states, JointState, WRITER_QOS)
        m, d = plant.model, mujoco.MjData(plant.model)
        d.qpos[:], d.qvel[:] = plant.full_state(q0, np.zeros(n))
        mujoco.mj_forward(m, d)
        sensors = Sensors(ps.sensors(), plant.qpos_index, plant.dof_index)
        no_feet = np.zeros((0, 3))
        sensors.start(d.qpos, d.qvel, no_feet)
        data, tool = model.createData(), model.getFrameId(frame)
        clock = TickClock(1.0 / dt, int(total / dt) + 1)
        worst = torque = worst_at = 0.0
        hold = (q0, np.zeros(n), np.zeros(n))
        say(f"simulated {lib.robot} on {settings.topic}, joint states on {settings.joint_states}")
        heap = steady_heap()  # entered in the try below, left in its finally
        clock.start()
        t0_ns = time.time_ns()  # the stamps: the wall clock, as ROS 2 stamps joint states
        try:
            heap.__enter__()
            while clock.elapsed() < total - 0.5 * dt and not interrupted():
                steps = clock.wait()
                commands.poll()
                (q_ref, qd_ref, qdd_ref), fresh = commands.reference(hold)
                for _ in range(steps):  # after a late tick the physics catches the clock up
                    seen = sensors.read(d.qpos, d.qvel, no_feet)
                    q, qd = seen.qpos[plant.qpos_index], seen.qvel[plant.dof_index]
                    tau = pin.rnea(model, data, q_ref, qd_ref, qdd_ref)
                    tau = tau + joint_loss_torques(model, qd_ref[None, :])[0]
                    plant.drive(d.ctrl, q_ref, qd_ref, tau, q, qd)
                    mujoco.mj_step(m, d)
                    share = np.abs(d.actuator_force) / plant.effort_limit
                    torque = max(torque, float(share.max()))
                q_now = d.qpos[plant.qpos_index]
                if fresh:  # tracking: the tool against the reference it is given
                    e = _tool_distance(model, data, tool, q_now, q_ref)
                    if e > worst:
                        worst, worst_at = e, clock.elapsed()
                if silent_after is None or clock.elapsed() < silent_after:
                    ns = t0_ns + int(clock.elapsed() * 1e9)
                    write_raw(
                        states,
                        cdr_codec.joint_state(
                            names,
                            q_now,
                            d.qvel[plant.dof_index],
                            d.actuator_force,
                            (ns // 1_000_000_000, ns % 1_000_000_000),
                        ),
                    )
                clock.done()
        except KeyboardInterrupt:
            pass
        finally:
            heap.__exit__(None, None, None)
        return RobotReport(
            clock.elapsed(), commands.heard, worst, worst_at, torque, clock.stats(), 1 / dt
        )
    finally:
        if own_bus:
            bus.close()


def _cycle(motion, samples: int = 50) -> np.ndarray:
    if motion.is_constant:
        return motion.a0[None, :]
    P = motion.period(None)
    return motion.evaluate(np.arange(samples) * (P / samples), P)[0]


def _tool_distance(model, data, tool: int, q: np.ndarray, q_ref: np.ndarray) -> float:
    pin.framesForwardKinematics(model, data, q)
    p = data.oMf[tool].translation.copy()
    pin.framesForwardKinematics(model, data, q_ref)
    return float(np.linalg.norm(p - data.oMf[tool].translation))
