"""The CPG live on ROS 2 (issue 46): the wire format against ROS 2's own type definitions,
the command language, the refusals, and the loop closed over DDS with a MuJoCo arm in a
process of its own."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from cpgtool.core.errors import CpgtoolError
from cpgtool.live import cdr_codec
from cpgtool.live import stream as stream_module
from cpgtool.live.dds_bus import SENSOR_QOS, DdsBus, dds_topic, ros_topic, take_raw
from cpgtool.live.live_commands import parse_command
from cpgtool.live.ros2_messages import ROS2_TYPES, JointTrajectory, String
from cpgtool.live.stream import StreamSettings, stream
from cpgtool.runs.schedule import Schedule
from tests.cli_runner import invoke
from tests.ros2_graph import cpgtool_process, private_domain, use_loopback

IIWA = "cpgtool/data/experiments/iiwa_rehab.toml"
STORES = (Stores.ROS2_HUMBLE, Stores.ROS2_JAZZY)
rng = np.random.default_rng(46)


def _padded(b: bytes) -> bytes:
    return b.ljust((len(b) + 3) & ~3, b"\0")


def _names(k: int) -> list[str]:
    return ["".join(rng.choice(list("abcxyz_019"), size=rng.integers(1, 20))) for _ in range(k)]


@pytest.mark.parametrize("store", STORES, ids=lambda s: s.name)
def test_published_bytes_are_ros2s_cdr(store):
    """For each message the stream and the simulated robot publish, over random names, sizes
    and values: cpgtool's bytes equal the CDR rosbags' ROS 2 type store serialises for the same
    message, and decode back to it."""
    ts = get_typestore(store)
    T = ts.types
    for _ in range(40):
        n = int(rng.integers(0, 9))
        names, v = _names(n), rng.normal(size=(4, n)) * 10.0 ** rng.integers(-8, 8)
        lead = float(rng.uniform(0, 3))
        sec, ns = int(lead * 1e9) // 10**9, int(round(lead * 1e9)) % 10**9
        sec = int(round(lead * 1e9)) // 10**9
        point = T["trajectory_msgs/msg/JointTrajectoryPoint"](
            positions=v[0],
            velocities=v[1],
            accelerations=v[2],
            effort=np.empty(0),
            time_from_start=T["builtin_interfaces/msg/Duration"](sec=sec, nanosec=ns),
        )
        header = T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""
        )
        msg = T["trajectory_msgs/msg/JointTrajectory"](
            header=header, joint_names=names, points=[point]
        )
        want = _padded(bytes(ts.serialize_cdr(msg, "trajectory_msgs/msg/JointTrajectory")))
        got = cdr_codec.joint_trajectory(names, v[0], v[1], v[2], lead)
        assert got == want
        back_names, back, back_lead = cdr_codec.read_joint_trajectory(got)
        assert list(back_names) == names and back_lead == pytest.approx(lead, abs=1e-9)
        assert all(np.array_equal(a, b) for a, b in zip(back, v[:3], strict=True))

        stamp = (int(rng.integers(0, 2**31)), int(rng.integers(0, 10**9)))
        js = T["sensor_msgs/msg/JointState"](
            header=T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=stamp[0], nanosec=stamp[1]),
                frame_id="",
            ),
            name=names,
            position=v[0],
            velocity=v[1],
            effort=v[3],
        )
        want = _padded(bytes(ts.serialize_cdr(js, "sensor_msgs/msg/JointState")))
        assert cdr_codec.joint_state(names, v[0], v[1], v[3], stamp) == want
        got_stamp, got_names, q, qd, eff = cdr_codec.read_joint_state(want)
        assert got_stamp == stamp and list(got_names) == names
        assert np.array_equal(q, v[0]) and np.array_equal(qd, v[1]) and np.array_equal(eff, v[3])

        label = "position" if n % 2 else "velocity"
        arr = T["std_msgs/msg/Float64MultiArray"](
            layout=T["std_msgs/msg/MultiArrayLayout"](
                dim=[T["std_msgs/msg/MultiArrayDimension"](label=label, size=n, stride=n)],
                data_offset=0,
            ),
            data=v[0],
        )
        want = _padded(bytes(ts.serialize_cdr(arr, "std_msgs/msg/Float64MultiArray")))
        assert cdr_codec.float64_multi_array(v[0], label) == want
        assert np.array_equal(cdr_codec.read_float64_multi_array(want), v[0])

        text = " ".join(_names(3))
        msg = T["std_msgs/msg/String"](data=text)
        want = _padded(bytes(ts.serialize_cdr(msg, "std_msgs/msg/String")))
        assert cdr_codec.string(text) == want
        assert cdr_codec.read_string(want) == text


@pytest.mark.parametrize("store", STORES, ids=lambda s: s.name)
def test_dds_types_are_ros2s_definitions(store):
    """Each DDS type carries the ROS 2 message's DDS name and its fields in order, and its own
    serialiser (the binding's, used for the status and command topics) writes rosbags' bytes."""
    ts = get_typestore(store)
    for ros_name, kind in ROS2_TYPES.items():
        pkg, _, name = ros_name.split("/")
        assert kind.__idl_typename__ == f"{pkg}::msg::dds_::{name}_"
        fields = [f[0] for f in ts.fielddefs[ros_name][1]]
        assert list(kind.__dataclass_fields__) == fields, ros_name
    String_ = ts.types["std_msgs/msg/String"]
    assert String("bounded").serialize() == bytes(
        ts.serialize_cdr(String_(data="bounded"), "std_msgs/msg/String")
    )


def test_topic_names():
    assert dds_topic("/joint_states") == "rt/joint_states"
    assert dds_topic("arm_controller/joint_trajectory") == "rt/arm_controller/joint_trajectory"
    for bad in ("", "/", "a//b", "1abc", "a b", "a/", "a__b", "/x-y"):
        with pytest.raises(CpgtoolError) as err:
            ros_topic(bad)
        assert "\n" not in err.value.one_line()


def test_command_language():
    c = parse_command("switch vertical_circle period=12 blend=2.5 align=true")
    assert (c.verb, c.name, c.period, c.blend, c.align) == (
        "switch",
        "vertical_circle",
        12.0,
        2.5,
        True,
    )
    assert parse_command("gait 0.5 1.25").step_time == 1.25
    assert parse_command("stop").name is None and parse_command("start").verb == "start"
    for bad, field in [
        ("", "command"),
        ("jump", "command"),
        ("switch", "command"),
        ("switch a b", "command"),
        ("switch a speed=2", "speed"),
        ("switch a period=0", "period"),
        ("switch a blend=-1", "blend"),
        ("switch a period=nan", "period"),
        ("gait 0.5", "command"),
        ("gait 0.5 x", "step_time"),
        ("switch a align=1", "align"),
        ("switch 'a", "command"),
        ("x" * 1001, "command"),
    ]:
        with pytest.raises(CpgtoolError) as err:
            parse_command(bad)
        assert err.value.field == field, bad


def test_refused_before_anything_is_published(monkeypatch):
    """An unknown controller joint, a library joint the controller lacks, a rate outside the
    documented range or one this machine cannot hold, no joint states: one line, exit 2, and
    not a message on the controller's topic."""
    use_loopback(monkeypatch)
    domain = private_domain()
    bus = DdsBus(domain)
    heard = bus.reader("/joint_trajectory_controller/joint_trajectory", JointTrajectory, SENSOR_QOS)
    names = Schedule.load(IIWA).library.joint_names
    cases = [
        (["--joints", ",".join([*names[:-1], "elbow"])], "joints", "'elbow' is not a joint"),
        (["--joints", ",".join(names[:-1])], "joints", "not among the controller's joints"),
        (["--joints", ",".join([*names, names[0]])], "joints", "named twice"),
        (["--rate", "20000"], "rate", "must be in [1, 10000] Hz"),
        (["--interface", "effort"], "interface", "unknown interface"),
        (["--controller", "arm controller"], "controller", "not a ROS 2 topic name"),
        (["--on-loss", "horizontal_circle"], "on_loss", "not a posture"),
        (["--start-timeout", "0.2"], "joint_states", "no joint states on /joint_states"),
        (["--record", "cpgtool"], "", "was not made by cpgtool"),
        (["--record", "r", "--duration", "3000"], "record", "records at most 2,000,000 ticks"),
    ]
    for extra, field, text in cases:
        r = invoke("--quiet", "stream", "--schedule", IIWA, "--domain", domain, *extra)
        assert r.exit_code == 2, (extra, r.stderr)
        line = r.stderr.strip()
        assert "\n" not in line and f"{field}:" in line and text in line, (extra, line)
        assert not (Path.cwd() / "r").exists()
        assert "Traceback" not in r.stderr
    monkeypatch.setattr(stream_module, "WRITE_SECONDS", 1e-3)  # a machine 25x slower
    with pytest.raises(CpgtoolError, match="at most .* Hz on this machine") as err:
        stream(Schedule.load(IIWA), StreamSettings(domain=domain, feedback=False))
    assert err.value.field == "rate"
    time.sleep(0.2)
    assert take_raw(heard) == []
    bus.close()


def _collect(bus: DdsBus, topic: str, kind, out: list, stop: threading.Event):
    """A subscriber keeping the raw CDR of every message, in order of arrival (decoded with
    rosbags' ROS 2 types afterwards by :func:`_decoded`: decoding here would hold the GIL
    the stream's ticks need)."""
    from cyclonedds.core import Policy, Qos

    qos = Qos(
        Policy.Reliability.Reliable(0),
        Policy.History.KeepLast(1000),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )
    reader = bus.reader(topic, kind, qos)
    while not stop.is_set():
        out.extend(take_raw(reader, 1000))
        time.sleep(0.005)
    out.extend(take_raw(reader, 1000))


def _collecting(bus: DdsBus, stop: threading.Event, topic: str, kind) -> tuple[list, object]:
    """A :func:`_collect` subscriber started in a thread: (its list, the thread)."""
    out: list = []
    thread = threading.Thread(target=_collect, args=(bus, topic, kind, out, stop))
    thread.start()
    return out, thread


def _decoded(raw: list[bytes], kind) -> list:
    ts = get_typestore(Stores.ROS2_JAZZY)
    name = "std_msgs/msg/String"
    if kind is JointTrajectory:
        name = "trajectory_msgs/msg/JointTrajectory"
    return [ts.deserialize_cdr(b, name) for b in raw]


def _robot_lines(proc) -> list[str]:
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    return out.strip().splitlines()


def _flange_mm(lines: list[str]) -> float:
    line = next(l for l in lines if l.startswith("simulated robot:"))
    return float(line.split("flange within ")[1].split(" mm")[0])


@pytest.mark.slow
@pytest.mark.realtime
def test_closed_loop_over_dds_tracks_and_obeys_commands(monkeypatch):
    """The iiwa in MuJoCo as a process of its own (``cpgtool simulated-robot``) and the stream
    here: the robot tracks Table II's first circle from its own start with the flange within
    1 mm; every published message arrives, in order, each point strictly inside the bounds and
    speed limits; a command naming a missing motion, and one whose blend is too short for the
    speed limits, are refused on the status topic and change nothing; a switch is done."""
    use_loopback(monkeypatch)
    domain = private_domain()
    sched = Schedule.load(IIWA)
    robot = cpgtool_process(
        "--quiet", "simulated-robot", "--schedule", IIWA, "--domain", domain, "--duration", 16
    )
    bus = DdsBus(domain)
    stop = threading.Event()
    points, t1 = _collecting(
        bus, stop, "/joint_trajectory_controller/joint_trajectory", JointTrajectory
    )
    status, t2 = _collecting(bus, stop, "/cpgtool/status", String)
    threads = [t1, t2]
    commands = bus.writer("/cpgtool/command", String)
    sent = []

    def send_later():
        time.sleep(4.0)
        for text in (
            "switch no_such_motion",
            "switch vertical_circle_center blend=2",
            "switch vertical_circle_center blend=4",
        ):
            commands.write(String(text))
            sent.append(text)
            time.sleep(0.5)

    sender = threading.Thread(target=send_later, daemon=True)
    sender.start()
    try:
        report = stream(sched, StreamSettings(domain=domain, duration=8.0))
        sender.join()
        time.sleep(0.5)
    finally:
        stop.set()
        for t in threads:
            t.join()
    lines = _robot_lines(robot)
    bus.close()
    points, status = _decoded(points, JointTrajectory), _decoded(status, String)

    assert report.ok and report.ended == "done"
    # 8 s, then the final stop to rest (the switch at 5 s went to a posture: soon at rest)
    assert report.published == len(points) > 8000
    assert np.abs(np.array(points[-1].points[0].velocities)).max() < 1e-3
    lim = sched.library.limits
    q = np.array([p.points[0].positions for p in points])
    qd = np.array([p.points[0].velocities for p in points])
    assert np.all(q > lim.lower) and np.all(q < lim.upper) and np.all(np.abs(qd) < lim.velocity)
    # in order: the reference is continuous from message to message (a swap would jump)
    steps = np.abs(np.diff(q, axis=0)).max(axis=1)
    assert steps.max() < 1.5 * lim.velocity.max() * 1e-3 * (1 + report.timing.skipped)
    texts = [s.data for s in status]
    assert texts[0].startswith("refused: switch no_such_motion: motion: unknown motion")
    # checked as OnlineCPG.switch checks it: too short a blend for the speed limit
    assert texts[1].startswith("refused: switch vertical_circle_center blend=2: blend: ")
    assert "the shortest blend that works is" in texts[1]
    assert texts[2] == "ok: switch vertical_circle_center blend=4"
    assert len(report.refused) == 2 and len(report.accepted) == 1
    assert _flange_mm(lines) < 1.0, "\n".join(lines)


@pytest.mark.slow
@pytest.mark.realtime
def test_feedback_loss_stops_safely(monkeypatch, tmp_path):
    """The robot's joint states stop at 3 s: the stream notices within its timeout, stops to a
    hold within the bounds and speed limits, publishes it to rest, and its command exits 1."""
    use_loopback(monkeypatch)
    domain = private_domain()
    sched = Schedule.load(IIWA)
    robot = cpgtool_process(
        "--quiet",
        "simulated-robot",
        "--schedule",
        IIWA,
        "--domain",
        domain,
        "--duration",
        6,
        "--silent-after",
        3,
    )
    bus = DdsBus(domain)
    stop = threading.Event()
    points, t = _collecting(
        bus, stop, "/joint_trajectory_controller/joint_trajectory", JointTrajectory
    )
    record = tmp_path / "record"
    try:
        r = invoke(
            "stream", "--schedule", IIWA, "--domain", domain, "--duration", 5, "--record", record
        )
        time.sleep(0.3)
    finally:
        stop.set()
        t.join()
    _robot_lines(robot)
    bus.close()
    points = _decoded(points, JointTrajectory)
    assert r.exit_code == 1, r.stderr
    assert "feedback lost: no joint states for" in r.stderr
    assert "stream: feedback lost" in r.stdout
    lim = sched.library.limits
    q = np.array([p.points[0].positions for p in points])
    qd = np.array([p.points[0].velocities for p in points])
    assert np.all(q > lim.lower) and np.all(q < lim.upper) and np.all(np.abs(qd) < lim.velocity)
    # the record: every published tick, the measured joints until the loss, the events
    import pandas as pd

    rows = pd.read_csv(record / "stream.csv")
    assert len(rows) == len(points) and f"wrote {record / 'stream.csv'}" in r.stdout
    name = sched.library.joint_names[0]
    assert np.allclose(rows[name].to_numpy(), q[:, 0], rtol=1e-9, atol=0)  # %.10g
    lost = rows["feedback_age_ms"] > 100
    assert lost.any() and rows.loc[~lost, f"{name}_measured"].notna().all()
    events = pd.read_csv(record / "events.csv")["event"].tolist()
    assert any(e.startswith("feedback lost") for e in events) and events[-1] == "end: feedback lost"
    prov = json.loads((record / "provenance.json").read_text())
    assert prov["report"]["ended"] == "feedback lost" and prov["inputs_sha256"]
    # noticed within the timeout (0.1 s) and a few ticks
    gap_ms = float(r.stderr.split("no joint states for ")[1].split(" ms")[0])
    assert 100 <= gap_ms < 120
    # at rest at the end: the last references still, the last rates near zero
    assert np.abs(qd[-1]).max() < 1e-3
    assert np.ptp(q[-200:], axis=0).max() < 3e-4  # at most 1e-3 rad/s over 0.2 s


def test_stream_plays_the_schedule_as_online_cpg(monkeypatch):
    """Tick by tick (no clock), the stream's published references are OnlineCPG's on the same
    schedule, its switches (instantaneous and blended) included, to the last bit; a stop
    command blends to a hold that comes to rest inside the bounds."""
    from dataclasses import replace

    from cpgtool.engine.online import OnlineCPG
    from cpgtool.live.stream import CpgStream

    use_loopback(monkeypatch)
    sched = Schedule.load(IIWA)
    segs = sched.segments
    sched.segments = [
        segs[0],
        replace(segs[1], start=0.4, blend=0.0),
        replace(segs[2], start=0.9, blend=5.0),
    ]
    bus = DdsBus(private_domain())
    heard = bus.reader("/joint_trajectory_controller/joint_trajectory", JointTrajectory, SENSOR_QOS)
    settings = StreamSettings(feedback=False, stop_blend=6.0).checked(sched.library)
    said = []
    live = CpgStream(sched, settings, bus, said.append)
    first = sched.segments[0]
    ref = OnlineCPG(
        sched.library.limits,
        sched.gains,
        first.motion,
        first.period,
        state=sched.x0,
        harmonics=sched.library.max_harmonics,
    )
    dt, got = 1e-3, []
    for k in range(1500):
        for seg in sched.segments[1:]:
            if abs(seg.start - k * dt) < 0.5 * dt:
                ref.switch(seg.motion, seg.period, blend=seg.blend, align=seg.align)
        live.advance(dt)
        y, yd, ydd = ref.step(dt, acceleration=True)
        assert np.array_equal(live._y, y) and np.array_equal(live._yd, yd)
        assert np.array_equal(live._ydd, ydd)
        got.extend(take_raw(heard))
    time.sleep(0.2)
    got.extend(take_raw(heard))
    assert len(got) == 1500
    names, point, _ = cdr_codec.read_joint_trajectory(got[-1])
    assert list(names) == sched.library.joint_names and np.array_equal(point[0], y)
    live.stop(None, 6.0)
    live._stop[2].result()  # the stop's check, done in its thread: the switch falls next tick
    lim = sched.library.limits
    for _ in range(36_000):  # its blend, then up to MAX_SETTLE
        live.advance(dt)
        assert np.all(live._y > lim.lower) and np.all(live._y < lim.upper)
        assert np.all(np.abs(live._yd) < lim.velocity)
        if live.at_rest:
            break
    assert live.at_rest and np.abs(live._yd).max() < 1e-3, (said, live._yd, live.cpg.t)
    live.close()
    bus.close()


@pytest.mark.slow
@pytest.mark.realtime
def test_position_interface_and_ctrl_c(monkeypatch):
    """A forward position controller's commands (Float64MultiArray, the controller's joint
    order reversed) close the loop too; Ctrl-C blends the stream to rest, the command exits
    130, and the last command is a position at rest inside the bounds."""
    import signal

    use_loopback(monkeypatch)
    domain = private_domain()
    sched = Schedule.load(IIWA)
    joints = ",".join(reversed(sched.library.joint_names))
    common = ["--domain", domain, "--interface", "position", "--joints", joints]
    robot = cpgtool_process(
        "--quiet", "simulated-robot", "--schedule", IIWA, "--duration", 12, *common
    )
    bus = DdsBus(domain)
    from cpgtool.live.ros2_messages import Float64MultiArray

    stop = threading.Event()
    raw, t = _collecting(bus, stop, "/joint_trajectory_controller/commands", Float64MultiArray)
    streamer = cpgtool_process("stream", "--schedule", IIWA, "--stop-blend", 6, *common)
    try:
        time.sleep(6.0)
        streamer.send_signal(signal.SIGINT)
        out, err = streamer.communicate(timeout=60)
    finally:
        stop.set()
        t.join()
    lines = _robot_lines(robot)
    bus.close()
    assert streamer.returncode == 130, err
    assert "interrupted: blending to a hold over 6 s" in err
    assert "stream: interrupted" in out
    q = np.array([cdr_codec.read_float64_multi_array(b) for b in raw])[:, ::-1]
    lim = sched.library.limits
    assert np.all(q > lim.lower) and np.all(q < lim.upper)
    # at rest: the last command's rate under 1e-3 rad/s (the stream's rest), a margin for the
    # difference of two float64 positions
    assert np.abs(q[-1] - q[-2]).max() / 1e-3 < 1.2e-3
    assert _flange_mm(lines) < 6.0, "\n".join(lines)  # no rates on this interface


def test_gait_command_walks_the_family(monkeypatch):
    """A walker's ``gait L T`` on the command topic: checked (a command outside the family's
    range refused in one line on the status topic), then walked step by step to the family's
    member at (L, T), the references inside the bounds and speed limits every tick."""
    from cpgtool.live.stream import CpgStream

    use_loopback(monkeypatch)
    sched = Schedule.load("cpgtool/data/experiments/biped_walk_commanded.toml")
    bus = DdsBus(private_domain())
    said: list[str] = []
    settings = StreamSettings(feedback=False).checked(sched.library)
    live = CpgStream(sched, settings, bus, said.append)
    commands = bus.writer("/cpgtool/command", String)
    time.sleep(0.3)  # discovery, within the process
    lim, dt = sched.library.limits, 1e-3
    for k in range(40_000):
        if k == 500:
            commands.write(String("gait 9 1.5"))
            commands.write(String("gait 0.6 1.5"))
        if k in range(500, 600):
            time.sleep(0.001)
        live.handle_commands()
        live.advance(dt)
        assert np.all(live._y > lim.lower) and np.all(live._y < lim.upper)
        assert np.all(np.abs(live._yd) < lim.velocity)
        if live.cpg.motion.name == "walk_L0.6_T1.5" and not live.cpg.in_blend:
            break
    live.close()
    bus.close()
    assert (
        said[0].startswith("refused: gait 9 1.5: /cpgtool/command: gait: ") and "\n" not in said[0]
    ), said
    assert said[1] == "ok: gait 0.6 1.5", said
    assert live.cpg.motion.name == "walk_L0.6_T1.5", live.cpg.motion.name


def test_joint_states_of_another_robot_are_refused_at_the_start(monkeypatch):
    """Joint states that lack one of the library's joints: the stream refuses to start, in one
    line naming the joint, exit 2, nothing published."""
    from cpgtool.live.dds_bus import write_raw
    from cpgtool.live.ros2_messages import JointState

    use_loopback(monkeypatch)
    domain = private_domain()
    bus = DdsBus(domain)
    names = Schedule.load(IIWA).library.joint_names
    states = bus.writer("/joint_states", JointState)
    heard = bus.reader("/joint_trajectory_controller/joint_trajectory", JointTrajectory, SENSOR_QOS)
    done = threading.Event()

    def robot():
        q = np.zeros(6)
        while not done.is_set():
            write_raw(states, cdr_codec.joint_state(names[:6], q, q, q))
            time.sleep(0.01)

    t = threading.Thread(target=robot)
    t.start()
    try:
        r = invoke("--quiet", "stream", "--schedule", IIWA, "--domain", domain)
    finally:
        done.set()
        t.join()
    assert r.exit_code == 2 and r.stderr.count("\n") == 1, r.stderr
    assert f"joint_states: the joint states lack joint '{names[6]}'" in r.stderr
    assert take_raw(heard) == []
    bus.close()


def test_hostile_bytes_and_commands():
    """Whatever arrives on a topic: random bytes (and valid messages cut short or with a byte
    changed) decode or raise CdrError / UnicodeDecodeError, never another exception; any text
    on the command topic parses or is refused with a one-line CpgtoolError."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    good = [
        cdr_codec.joint_state(["a", "bb"], [1.0, 2.0], [0.0, 0.5], [], (1, 2)),
        cdr_codec.joint_trajectory(["a"], [1.0], [2.0], [3.0], 0.001),
        cdr_codec.float64_multi_array([1.0, 2.0, 3.0], "position"),
        cdr_codec.string("switch a"),
    ]
    readers = (
        cdr_codec.read_joint_state,
        cdr_codec.read_joint_trajectory,
        cdr_codec.read_float64_multi_array,
        cdr_codec.read_string,
    )

    @settings(max_examples=300, deadline=None)
    @given(st.binary(max_size=200), st.integers(0, 3), st.integers(0, 400), st.integers(0, 255))
    def bytes_case(noise, which, cut, value):
        base = good[which]
        cut = cut % (len(base) + 1)
        mutated = bytearray(base)
        if mutated:
            mutated[cut % len(mutated)] = value
        for data in (noise, b"\x00\x01\x00\x00" + noise, base[:cut], bytes(mutated)):
            for read in readers:
                try:
                    read(data)
                except (cdr_codec.CdrError, UnicodeDecodeError):
                    pass

    @settings(max_examples=300, deadline=None)
    @given(st.text(max_size=120))
    def command_case(text):
        try:
            parse_command(text)
        except CpgtoolError as err:
            assert "\n" not in err.one_line()

    bytes_case()
    command_case()
