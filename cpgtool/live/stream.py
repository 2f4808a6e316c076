"""``cpgtool stream``: the CPG live, publishing to a ros2_control controller at the control
rate and hearing the robot.

Each tick (a :class:`~cpgtool.live.tick_clock.TickClock` deadline) the stream

1. takes the newest ``sensor_msgs/JointState`` (by joint name, in any order; extra joints
   ignored) and notes its age;
2. acts on the commands that arrived (:mod:`cpgtool.live.live_commands`), each checked as
   ``OnlineCPG.switch`` checks it, its outcome published on the status topic and printed;
3. plays the schedule's switches that fall due (its segments at their start times, from the
   start of the stream), steps ``OnlineCPG`` by the tick (``step(dt, acceleration=True)``:
   y, ydot, yddot strictly inside the bounds and speed limits whatever it is given);
4. publishes: for joint_trajectory_controller a ``trajectory_msgs/JointTrajectory`` on
   ``/CONTROLLER/joint_trajectory`` with one point (positions, velocities, accelerations,
   ``time_from_start`` one tick; a zero ``header.stamp``, the controller's "start now"); for
   a forward command controller a ``std_msgs/Float64MultiArray`` on ``/CONTROLLER/commands``
   (positions, or velocities), in the controller's joint order.

Feedback. The stream starts from the robot's measured joints (the oscillator's state from
the measured q, qdot, so the first reference is where the robot is and converges to the
motion from there); without joint states within ``start_timeout`` it refuses to start. While
running, joint states older than ``feedback_timeout`` are a loss: the stream stops safely,
blending in ``stop_blend`` seconds (default: the schedule's longest blend, which its
switches allow) to the posture ``on_loss`` names (or holding where it is),
keeps publishing that posture, and says so; ``start`` (a command) resumes from the measured
joints once feedback is back. A robot further than ``resync_error`` rad from the reference
on any joint (stopped by its driver, pushed, faulted) resyncs the oscillator to it
(``OnlineCPG.resync``), at most once every ``RESYNC_HOLD`` seconds. With ``phase_gain`` > 0
the phase follows the measured joint of largest motion (``nearest_phase``, then
``shift_phase``), as the closed loop's phase correction does.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import cast

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.motion import Motion
from cpgtool.engine.online import OnlineCPG
from cpgtool.engine.switches import Switch
from cpgtool.files.fields import Fields
from cpgtool.library.robot_kinds import kind_hook
from cpgtool.library.store import MotionLibrary
from cpgtool.live import cdr_codec
from cpgtool.live.dds_bus import COMMAND_QOS, SENSOR_QOS, DdsBus, ros_topic, take_raw, write_raw
from cpgtool.live.live_commands import LiveCommand, parse_command
from cpgtool.live.ros2_messages import Float64MultiArray, JointState, JointTrajectory, String
from cpgtool.live.stream_record import StreamRecord, stream_provenance
from cpgtool.live.tick_clock import TickClock, TickStats, steady_heap
from cpgtool.runs.schedule import Schedule

#: the controllers' interfaces: what each publishes, on which topic of the controller
INTERFACES = {
    "trajectory": "joint_trajectory",  # joint_trajectory_controller
    "position": "commands",  # forward_command_controller (JointGroupPositionController)
    "velocity": "commands",  # forward_command_controller (JointGroupVelocityController)
}
#: Hz: the documented range of the control rate
RATE_RANGE = (1.0, 10_000.0)
#: the share of a tick's period its work may take, measured before the stream starts
MAX_LOAD = 0.5
#: s: the shortest time between two resyncs
RESYNC_HOLD = 0.5
#: s: what a DDS write and a take and decoding of the joint states add to a tick
WRITE_SECONDS = 40e-6
#: s: a stop's blend when neither the settings nor the schedule give one
STOP_BLEND = 1.0
#: rad/s: a stopped stream is at rest when every joint is slower than this
REST_SPEED = 1e-3
#: s: the longest a final stop may take to come to rest, after its blend
MAX_SETTLE = 30.0
#: s: how long the checking thread may hold the interpreter before the tick takes it back
SWITCH_INTERVAL = 1e-4
#: overruns in a second that end the stream (the machine cannot hold the rate)
MAX_OVERRUN_SHARE = 0.2


@dataclass(frozen=True)
class StreamSettings:
    """How to stream (each a ``cpgtool stream`` option, docs/ros2_live.md)."""

    controller: str = "joint_trajectory_controller"
    interface: str = "trajectory"
    joints: tuple[str, ...] | None = None  # the controller's joints, in its order
    rate: float = 1000.0  # Hz
    duration: float | None = None  # s; the schedule's by default
    domain: int | None = None  # DDS domain; ROS_DOMAIN_ID by default
    joint_states: str = "/joint_states"
    command_topic: str = "/cpgtool/command"
    status_topic: str = "/cpgtool/status"
    feedback: bool = True
    start_timeout: float = 5.0  # s to wait for the robot's first joint states
    feedback_timeout: float = 0.1  # s: older joint states are a loss
    on_loss: str | None = None  # a posture of the library; None: hold where it is
    stop_blend: float | None = None  # s; the schedule's longest blend, else STOP_BLEND
    resync_error: float = 0.2  # rad
    phase_gain: float = 0.0  # 1/s

    def checked(self, library: MotionLibrary) -> StreamSettings:
        if self.interface not in INTERFACES:
            raise CpgtoolError(
                f"unknown interface {self.interface!r} (one of: {', '.join(INTERFACES)})",
                field="interface",
            )
        ros_topic(self.controller, "controller")
        for key in ("joint_states", "command_topic", "status_topic"):
            ros_topic(getattr(self, key), key)
        lo, hi = RATE_RANGE
        if not lo <= self.rate <= hi:
            raise CpgtoolError(f"must be in [{lo:g}, {hi:g}] Hz, got {self.rate!r}", field="rate")
        for spec in (
            ("start_timeout", 0.0, 3600.0),
            ("feedback_timeout", 1.0 / self.rate, 60.0),
            ("stop_blend", 0.0, 600.0) if self.stop_blend is not None else None,
            ("resync_error", 0.0, math.inf),
            ("phase_gain", 0.0, 1e3),
        ):
            if spec is None:
                continue
            key, lo_, hi_ = spec
            v = getattr(self, key)
            if not (lo_ <= v <= hi_) or math.isnan(v):
                raise CpgtoolError(f"must be in [{lo_:g}, {hi_:g}], got {v!r}", field=key)
        if self.duration is not None and not (0 < self.duration <= 1e6):
            raise CpgtoolError(f"must be in (0, 1e6] s, got {self.duration!r}", field="duration")
        if self.on_loss is not None:
            if self.on_loss not in library:
                raise CpgtoolError(
                    f"unknown posture {self.on_loss!r} (library has: {', '.join(library.names)})",
                    field="on_loss",
                )
            if not library[self.on_loss].is_constant:
                raise CpgtoolError(f"{self.on_loss} is not a posture", field="on_loss")
        return self

    @property
    def topic(self) -> str:
        return ros_topic(self.controller, "controller") + "/" + INTERFACES[self.interface]


@dataclass
class StreamReport:
    """What a stream did: ticks and their timing, feedback, commands, how it ended."""

    ended: str  # "done", "quit", "feedback lost", "overrun", "interrupted"
    seconds: float
    timing: TickStats
    published: int
    joint_states: int
    stale_episodes: int
    longest_gap_s: float
    resyncs: int
    accepted: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)
    rate: float = 1000.0
    written: list[Path] = field(default_factory=list)  # the record's files (--record)

    @property
    def ok(self) -> bool:
        return self.ended in ("done", "quit")

    def lines(self) -> list[str]:
        return [
            f"stream: {self.ended} after {self.seconds:.3f} s; {self.published} messages "
            f"published, {self.joint_states} joint states heard (longest gap "
            f"{1e3 * self.longest_gap_s:.1f} ms, {self.stale_episodes} stale), "
            f"{self.resyncs} resyncs, {len(self.accepted)} commands done, "
            f"{len(self.refused)} refused",
            "timing: " + self.timing.line(self.rate),
        ]


@dataclass(frozen=True)
class JointMap:
    """The controller's joints, in its order, as the library's: controller joint i is
    library joint ``order[i]``."""

    names: tuple[str, ...]
    order: np.ndarray

    def of(self, y: np.ndarray) -> np.ndarray:
        return y[self.order]

    def inverse(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The library's order of measured controller joints."""
        y, yd = np.empty_like(q), np.empty_like(qd)
        y[self.order], yd[self.order] = q, qd
        return y, yd


def joint_map(library: MotionLibrary, joints: tuple[str, ...] | None) -> JointMap:
    """The library's joints in the controller's order ``joints`` (default the library's). An
    arm's library joints are its URDF's; a walker's are its own coordinates (the biped's
    are the paper's link angles, published by those names). A controller joint the library
    does not have, or a library joint the controller lacks, is refused in one line."""
    names = tuple(library.joint_names)
    if joints is None:
        return JointMap(names, np.arange(len(names)))
    unknown = [j for j in joints if j not in names]
    if unknown:
        raise CpgtoolError(
            f"the controller's joint {unknown[0]!r} is not a joint of {library.name} "
            f"({', '.join(names)})",
            field="joints",
        )
    if len(set(joints)) != len(joints):
        raise CpgtoolError("a joint is named twice", field="joints")
    missing = [j for j in names if j not in joints]
    if missing:
        raise CpgtoolError(
            f"{library.name}'s joint {missing[0]!r} is not among the controller's joints",
            field="joints",
        )
    return JointMap(tuple(joints), np.array([names.index(j) for j in joints]))


class JointFeedback:
    """The newest joint states, in the controller's joint order, and how old they are."""

    def __init__(
        self,
        bus: DdsBus,
        topic: str,
        names: tuple[str, ...],
        say: Callable[[str], None] = lambda line: None,
    ):
        self._reader = bus.reader(topic, JointState, SENSOR_QOS)
        self.say = say
        self.bad = 0  # states dropped while running
        self.names = names
        self._index: tuple[tuple[str, ...], np.ndarray] | None = None
        self.q = np.zeros(len(names))
        self.qd = np.zeros(len(names))
        self.received = 0
        self.last: int | None = None  # monotonic ns of the newest
        self.longest_gap_ns = 0

    def poll(self, strict: bool = True) -> bool:
        """Take what arrived; True when a new state was heard. A state that is not one (the
        robot's joints missing, sizes that disagree, bytes that do not decode) is an error
        (``strict``, at the start) or is dropped, counted and said once (while running: the
        states that stop coming are a loss, and the stream stops safely)."""
        try:
            return self._poll()
        except CpgtoolError as err:
            if strict:
                raise
            self.bad += 1
            if self.bad == 1:
                self.say(f"dropping joint states that are not this robot's: {err.one_line()}")
            return False

    def _poll(self) -> bool:
        samples = take_raw(self._reader, 64)
        if not samples:
            return False
        try:
            _, names, q, qd, _ = cdr_codec.read_joint_state(samples[-1])
        except (cdr_codec.CdrError, UnicodeDecodeError) as err:
            raise CpgtoolError(
                f"a joint state that is not one ({err})", field="joint_states"
            ) from None
        if self._index is None or self._index[0] != names:
            missing = [n for n in self.names if n not in names]
            if missing:
                raise CpgtoolError(
                    f"the joint states lack joint {missing[0]!r} (they name: "
                    f"{', '.join(names) or 'none'})",
                    field="joint_states",
                )
            self._index = (names, np.array([names.index(n) for n in self.names]))
        idx = self._index[1]
        if q.size != len(names) or (qd.size and qd.size != len(names)):
            raise CpgtoolError(
                f"a joint state names {len(names)} joints but has {q.size} positions and "
                f"{qd.size} velocities",
                field="joint_states",
            )
        self.q = q[idx]
        self.qd = qd[idx] if qd.size else np.zeros(idx.size)
        now = time.monotonic_ns()
        if self.last is not None:
            self.longest_gap_ns = max(self.longest_gap_ns, now - self.last)
        self.last = now
        self.received += len(samples)
        return True

    def age(self) -> float:
        """Seconds since the newest state (inf before the first)."""
        return math.inf if self.last is None else (time.monotonic_ns() - self.last) * 1e-9


class _Publisher:
    """The controller's command message for y, ydot, yddot, as CDR (:mod:`cdr_codec`)."""

    def __init__(self, bus: DdsBus, settings: StreamSettings, jmap: JointMap):
        self.map = jmap
        self.interface = settings.interface
        kind = JointTrajectory if self.interface == "trajectory" else Float64MultiArray
        self._writer = bus.writer(settings.topic, kind)
        self._lead = 1.0 / settings.rate
        self.count = 0
        self.last: np.ndarray | None = None

    def message(self, y: np.ndarray, yd: np.ndarray, ydd: np.ndarray) -> bytes:
        m = self.map
        if self.interface == "trajectory":
            return cdr_codec.joint_trajectory(m.names, m.of(y), m.of(yd), m.of(ydd), self._lead)
        return cdr_codec.float64_multi_array(
            m.of(y) if self.interface == "position" else m.of(yd), self.interface
        )

    def publish(self, y: np.ndarray, yd: np.ndarray, ydd: np.ndarray) -> None:
        write_raw(self._writer, self.message(y, yd, ydd))
        self.last = y
        self.count += 1

    def rest(self) -> None:
        """The last position at rest (zero velocity and acceleration; zero velocity for a
        velocity controller), for an end that cannot blend."""
        if self.last is not None:
            zero = np.zeros_like(self.last)
            self.publish(self.last, zero, zero)


class CpgStream:
    """The stream's state: the oscillator, what it plays, and the schedule still to come."""

    def __init__(
        self,
        schedule: Schedule,
        settings: StreamSettings,
        bus: DdsBus,
        say: Callable[[str], None],
    ):
        lib = schedule.library
        self.schedule, self.settings, self.bus, self.say = schedule, settings, bus, say
        self.map = joint_map(lib, settings.joints)
        self.publisher = _Publisher(bus, settings, self.map)
        self.status = bus.writer(settings.status_topic, String, COMMAND_QOS)
        self.commands = bus.reader(settings.command_topic, String, COMMAND_QOS)
        self.feedback = (
            JointFeedback(bus, settings.joint_states, self.map.names, say)
            if settings.feedback
            else None
        )
        first = schedule.segments[0]
        self.cpg = OnlineCPG(
            lib.limits,
            schedule.gains,
            first.motion,
            first.period,
            state=schedule.x0,
            harmonics=lib.max_harmonics,
        )
        # ahead (milliseconds each, so no tick waits for one): the library's motions at
        # their nominal periods, and the schedule's switches with their blends
        for m in lib:
            try:
                self.cpg.precheck([(first.motion, first.period, m, None)])
            except CpgtoolError:
                pass  # a command for it is refused when it comes, in one line
        for a, b in zip(schedule.segments, schedule.segments[1:], strict=False):
            if not (b.align or b.tempo_with_shape) and b.switch is None:
                self.cpg.precheck([(a.motion, a.period, b.motion, b.period)], b.blend)
        self.pending = list(schedule.segments[1:])
        self.stopped = False
        self.resumed_motion: tuple[Motion, float | None] = (first.motion, first.period)
        self.last_resync = -math.inf
        self.resyncs = 0
        self.accepted: list[str] = []
        self.refused: list[str] = []
        self.quit = False
        self._y = np.zeros(lib.limits.n)
        self._yd = np.zeros(lib.limits.n)
        self._ydd = np.zeros(lib.limits.n)
        self.lost = False  # stopped because the feedback was lost
        #: s: a stop's blend (stream() resolves the settings' default from the schedule)
        self.stop_blend = float(STOP_BLEND if settings.stop_blend is None else settings.stop_blend)
        #: a stop whose check runs: (posture, blend, the check), and whether it has come to rest
        self._stop: tuple[Motion, float, Future | None] | None = None
        self.at_rest = False
        #: commands in order of arrival: (text, command, its check running in _checker)
        self._queue: deque[tuple[str, LiveCommand, Future | None]] = deque()
        self._checker = ThreadPoolExecutor(1, thread_name_prefix="cpgtool-check")
        #: the stream's record (stream() sets it with --record) and the time its events see
        self.recorder: StreamRecord | None = None
        self.time_of_events: list[float] = [0.0]

    def record_tick(self, late_us: float) -> None:
        assert self.recorder is not None
        fb = self.feedback
        seen = None if fb is None else self.measured()
        age = None if fb is None else fb.age()
        t = self.time_of_events[0] = self.cpg.t
        self.recorder.tick(
            t, late_us, self.cpg.motion.name, self._y, self._yd, self._ydd, seen, age
        )

    # -- feedback ----------------------------------------------------------------------------
    def measured(self) -> tuple[np.ndarray, np.ndarray]:
        assert self.feedback is not None
        return self.map.inverse(self.feedback.q, self.feedback.qd)

    def start_from_robot(self) -> None:
        """The oscillator's state from the measured joints (strictly inside the bounds)."""
        y, yd = self.measured()
        try:
            self.cpg.resync(y, yd)  # keeps the phase and any blend's progress
        except CpgtoolError as err:
            raise CpgtoolError(
                f"the robot's measured state: {err.message}", field="joint_states"
            ) from None

    # -- commands ----------------------------------------------------------------------------
    def _reply(self, ok: bool, command: str, why: str = "") -> None:
        text = f"ok: {command}" if ok else f"refused: {command}: {why}"
        (self.accepted if ok else self.refused).append(text)
        self.status.write(String(text))
        self.say(text)

    def handle_commands(self) -> None:
        """Take the commands that arrived, start each one's feasibility check in the checking
        thread, and carry out, in order of arrival, those whose check is done: the checks cost
        milliseconds (a blend's over its whole window) and a tick that waited for one would
        pause the stream, which a robot's controller feels as a jolt."""
        for sample in self.commands.take(16):
            if not isinstance(sample, String):
                continue
            text = sample.data.strip()[:200]
            try:
                command = parse_command(sample.data)
            except CpgtoolError as err:
                self._reply(False, text, err.one_line())
                continue
            self._queue.append((text, command, self._prepare(command)))
        while self._queue and (self._queue[0][2] is None or self._queue[0][2].done()):
            text, command, check = self._queue.popleft()
            try:
                if check is not None:
                    check.result()  # the check's refusal, raised here
                self._do(command)
            except CpgtoolError as err:
                self._reply(False, text, err.one_line())
            else:
                self._reply(True, text)

    def _prepare(self, c: LiveCommand) -> Future | None:
        """The checks ``switch`` would run for the command, run ahead in the checking thread
        (they are cached, so the switch in the tick only looks them up)."""
        lib, cpg = self.schedule.library, self.cpg
        if c.verb not in ("switch", "start") or c.align:  # an aligned entry: in the tick
            return None
        name = c.name if c.name is not None else self.resumed_motion[0].name
        if name not in lib:
            return None  # refused by _do, in one line
        period = c.period if c.name is not None else self.resumed_motion[1]
        blend = (
            (c.blend or 0.0)
            if c.verb == "switch"
            else (self.stop_blend if c.blend is None else c.blend)
        )
        switches = [(cpg.motion, cpg.period, lib[name], period)]
        return self._checker.submit(cpg.precheck, switches, blend)

    def close(self) -> None:
        self._checker.shutdown(wait=False, cancel_futures=True)

    def _motion(self, name: str | None, field: str) -> Motion:
        lib = self.schedule.library
        if name is None or name not in lib:
            raise CpgtoolError(
                f"unknown motion {name!r} (library has: {', '.join(lib.names)})", field=field
            )
        return lib[name]

    def _do(self, c: LiveCommand) -> None:
        cpg, default_blend = self.cpg, self.stop_blend
        if c.verb == "quit":
            self.quit = True
        elif c.verb == "switch":
            if self.stopped:
                raise CpgtoolError("stopped: send start first", field="command")
            motion = self._motion(c.name, "motion")
            cpg.switch(motion, c.period, blend=c.blend or 0.0, align=c.align)
            self.pending.clear()  # a command takes over from the schedule
        elif c.verb == "gait":
            if self.stopped:
                raise CpgtoolError("stopped: send start first", field="command")
            lib = self.schedule.library
            commanded = kind_hook(lib.kind, "commanded_motion")
            if commanded is None:
                raise CpgtoolError(f"{lib.name} ({lib.kind}) has no gait family", field="gait")
            L, T = float(c.step_length or 0.0), float(c.step_time or 0.0)  # parsed: both set
            table = {"step_length": L, "step_time": T}
            family, _, _ = commanded(Fields(table, self.settings.command_topic, "gait"), lib)
            cpg.command_gait(family, L, T)
            self.pending.clear()
        elif c.verb == "stop":
            self.stop(c.name, default_blend if c.blend is None else c.blend)
        elif c.verb == "start":
            if not self.stopped:
                raise CpgtoolError("already running", field="command")
            if self.feedback is not None and self.feedback.age() > self.settings.feedback_timeout:
                raise CpgtoolError("no fresh joint states: cannot resume", field="joint_states")
            motion, period = self.resumed_motion
            if c.name is not None:
                motion, period = self._motion(c.name, "motion"), c.period
            if self.feedback is not None:
                self.start_from_robot()
            blend = default_blend if c.blend is None else c.blend
            cpg.switch(motion, period, blend=blend)
            self.stopped = self.lost = False

    def stop(self, posture: str | None, blend: float) -> None:
        """Blend to ``posture`` (a library posture) or to a hold where the output is now. The
        blend's check runs in the checking thread (5-10 ms for a 7-joint arm) while the
        stream keeps playing; the switch falls at the first tick after it (a blend this
        posture cannot take becomes the paper's instantaneous switch, which the oscillator
        follows within its bounds and speed limits, and is said). The schedule's switches
        still to come are dropped."""
        cpg = self.cpg
        target = (
            self._motion(posture, "posture")
            if posture is not None
            else Motion.constant("hold", self._y.copy())
        )
        if not target.is_constant:
            raise CpgtoolError(f"{posture} is not a posture", field="posture")
        if not self.stopped:
            self.resumed_motion = (cpg.motion, None if cpg.motion.is_constant else cpg.period)
        check = (
            self._checker.submit(cpg.precheck, [(cpg.motion, cpg.period, target, None)], blend)
            if blend > 0
            else None
        )
        self._stop = (target, blend, check)
        self.pending.clear()
        self.stopped = True
        self.at_rest = False

    def _play_stop(self) -> None:
        """The requested stop's switch, once its check is done."""
        assert self._stop is not None
        target, blend, check = self._stop
        if check is not None and not check.done():
            return
        self._stop = None
        try:  # the motion's shape moves to the posture over the blend (y, ydot, yddot C2)
            if check is not None:
                check.result()
            self.cpg.switch(target, blend=blend)
        except CpgtoolError as err:
            self.say(f"stopping with the instantaneous switch ({err.one_line()})")
            self.cpg.switch(target)

    # -- a tick ------------------------------------------------------------------------------
    def advance(self, dt: float) -> None:
        cpg = self.cpg
        if self._stop is not None:
            self._play_stop()
        while self.pending and self.pending[0].start <= cpg.t + 0.5 * dt:
            seg = self.pending.pop(0)
            cpg.switch(
                seg.motion,
                seg.period,
                blend=seg.blend,
                align=seg.align,
                kind=cast(Switch | None, seg.switch),
                tempo_with_shape=seg.tempo_with_shape,
            )
        fb, s = self.feedback, self.settings
        if fb is not None and not self.stopped:
            y, yd = self.measured()
            if (
                np.max(np.abs(y - self._y)) > s.resync_error
                and cpg.t - self.last_resync >= RESYNC_HOLD
                and cpg.t > 0
            ):
                self.last_resync = cpg.t
                try:
                    self.start_from_robot()
                except CpgtoolError as err:  # the robot outside the bounds or speed limits
                    self.say(f"cannot resync at {cpg.t:.3f} s: {err.one_line()}")
                else:
                    self.resyncs += 1
                    self.say(f"resynced to the robot at {cpg.t:.3f} s")
            elif s.phase_gain > 0 and cpg.period is not None and not cpg.in_blend:
                j = int(np.argmax((cpg.motion.a**2).sum(axis=1)))  # the joint of largest motion
                target = cpg.nearest_phase(j, y[j], yd[j], 0.25 * cpg.period)
                cpg.shift_phase(s.phase_gain * dt * (target - cpg.phi))
        self._y, self._yd, self._ydd = cpg.step(dt, acceleration=True)
        self.publisher.publish(self._y, self._yd, self._ydd)
        if self.stopped and self._stop is None and not self.at_rest:
            self.at_rest = bool(np.max(np.abs(self._yd)) < REST_SPEED)


def stream(
    schedule: Schedule,
    settings: StreamSettings | None = None,
    *,
    bus: DdsBus | None = None,
    say: Callable[[str], None] = lambda line: None,
    interrupted: Callable[[], bool] = lambda: False,
    record: str | Path | None = None,
) -> StreamReport:
    """Stream ``schedule`` live (see the module docstring); returns what it did, and with
    ``record`` writes it into that folder when it ends (:mod:`cpgtool.live.stream_record`).
    Refusals of the settings, the joints, the record's folder and the rate come before
    anything is published."""
    lib = schedule.library
    settings = (settings or StreamSettings()).checked(lib)
    if settings.stop_blend is None:
        longest = max(seg.blend for seg in schedule.segments)
        settings = replace(settings, stop_blend=longest if longest > 0 else STOP_BLEND)
    total = schedule.duration if settings.duration is None else settings.duration
    recorder = None
    if record is not None:
        ticks = int((total + float(settings.stop_blend or 0.0) + MAX_SETTLE) * settings.rate) + 2
        recorder = StreamRecord(record, list(lib.joint_names), ticks)
    own_bus = bus is None
    bus = DdsBus(settings.domain) if bus is None else bus
    clock: list[float] = [0.0]  # the oscillator's time, for the record's events

    def said(line: str) -> None:
        if recorder is not None:
            recorder.event(clock[0], line)
        say(line)

    try:
        live = CpgStream(schedule, settings, bus, said)
        live.recorder, live.time_of_events = recorder, clock
        _require_rate(live, settings.rate)
        fb = live.feedback
        if fb is not None:
            say(f"waiting for {settings.joint_states} (up to {settings.start_timeout:g} s)")
            end = time.monotonic() + settings.start_timeout
            while not fb.poll():
                if time.monotonic() > end or interrupted():
                    raise CpgtoolError(
                        f"no joint states on {settings.joint_states} within "
                        f"{settings.start_timeout:g} s (is the robot's joint_state_broadcaster "
                        "running, on this ROS_DOMAIN_ID?)",
                        field="joint_states",
                    )
                time.sleep(0.005)
            live.start_from_robot()
        say(f"streaming {lib.name} to {settings.topic} at {settings.rate:g} Hz")
        switching = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL)  # the checking thread yields the GIL soon
        try:
            with steady_heap():
                report = _loop(live, settings, total, interrupted)
        finally:
            sys.setswitchinterval(switching)
            live.close()
        if recorder is not None:
            recorder.event(live.cpg.t, f"end: {report.ended}")
            report.written = recorder.write(stream_provenance(schedule, settings, report))
        return report
    finally:
        if own_bus:
            bus.close()


def _require_rate(live: CpgStream, rate: float) -> None:
    """Refuse a rate whose tick (step, message, write) takes more than MAX_LOAD of its period
    here, measured on a copy of the oscillator (the stream's own is not moved)."""
    sched, cpg = live.schedule, live.cpg
    trial = OnlineCPG(
        cpg.limits, sched.gains, cpg.motion, cpg.period, state=cpg.state, harmonics=cpg._harmonics
    )
    dt, costs = 1.0 / rate, []
    for _ in range(50):
        t0 = time.perf_counter()
        y, yd, ydd = trial.step(dt, acceleration=True)
        live.publisher.message(y, yd, ydd)
        costs.append(time.perf_counter() - t0)
    cost = float(np.median(costs)) + WRITE_SECONDS
    if cost > MAX_LOAD / rate:
        raise CpgtoolError(
            f"{rate:g} Hz leaves {1e6 / rate:.0f} us a tick; a tick takes about "
            f"{1e6 * cost:.0f} us here (step, message, write): at most "
            f"{MAX_LOAD / cost:.0f} Hz on this machine",
            field="rate",
        )


def _loop(live: CpgStream, s: StreamSettings, total: float, interrupted) -> StreamReport:
    """Tick until the end: the duration, a quit command or Ctrl-C each start a blend to a hold
    (``stop_blend``) that is published to its end, so the controller is left at rest; a second
    Ctrl-C, or a machine that cannot hold the rate, leaves at once after one message at rest."""
    blend = live.stop_blend
    clock = TickClock(s.rate, int((total + blend + MAX_SETTLE) * s.rate) + 2)
    dt = 1.0 / s.rate
    fb = live.feedback
    stale, was_stale, ended = 0, False, "done"
    finish_at: float | None = None  # the oscillator's time the final hold is reached
    window: list[int] = []

    def finish(why: str) -> float:
        """Stop (unless stopped already) and return the latest time to be at rest by."""
        nonlocal ended
        ended = why
        if not live.stopped:
            live.stop(None, blend)
            live.say(f"{why}: blending to a hold over {blend:g} s")
        return live.cpg.t + blend + MAX_SETTLE

    if fb is not None:
        fb.longest_gap_ns = 0  # the gaps while ticking (not the start-up's)
    clock.start()
    while True:
        try:
            steps = clock.wait()
            if fb is not None:
                fb.poll(strict=False)
            live.handle_commands()
            if live.quit and finish_at is None:
                finish_at = finish("quit")
            if fb is not None:
                old = fb.age() > s.feedback_timeout
                if old and not was_stale:
                    stale += 1
                    if not live.stopped:
                        live.stop(s.on_loss, blend)
                        live.lost = True
                        live.say(
                            f"feedback lost: no joint states for {1e3 * fb.age():.0f} ms at "
                            f"{live.cpg.t:.3f} s; stopping to "
                            f"{s.on_loss or 'a hold'} over {blend:g} s"
                        )
                if not old and was_stale:
                    live.say("feedback back: send start to resume")
                was_stale = old
            live.advance(steps * dt)
            if live.recorder is not None:
                live.record_tick(clock.late_us)
            clock.done()
            if finish_at is None and (clock.elapsed() >= total - 0.5 * dt or interrupted()):
                finish_at = finish("done" if not interrupted() else "interrupted")
            if finish_at is not None and (live.at_rest or live.cpg.t >= finish_at):
                break
            window.append(clock.overruns)
            if len(window) > s.rate:
                window.pop(0)
                if window[-1] - window[0] > MAX_OVERRUN_SHARE * s.rate:
                    ended = "overrun"
                    live.say(
                        f"the machine does not hold {s.rate:g} Hz: {window[-1] - window[0]} "
                        "overruns in the last second; stopping at rest"
                    )
                    live.publisher.rest()
                    break
        except KeyboardInterrupt:
            if finish_at is not None and ended == "interrupted":  # the second Ctrl-C
                live.publisher.rest()
                break
            finish_at = finish("interrupted")
    if ended == "done" and live.lost:
        ended = "feedback lost"
    return StreamReport(
        ended,
        clock.elapsed(),
        clock.stats(),
        live.publisher.count,
        0 if fb is None else fb.received,
        stale,
        0.0 if fb is None else fb.longest_gap_ns * 1e-9,
        live.resyncs,
        live.accepted,
        live.refused,
        s.rate,
    )
