"""ROS 2 live benchmark: the stream at 1 kHz to a subscriber in another process (run:
python benchmarks/ros2_stream.py [SECONDS]).

Two processes on one machine: ``cpgtool.live.stream.stream`` (the iiwa's Table II schedule,
no feedback) publishing trajectory_msgs/JointTrajectory at 1 kHz for SECONDS (60), and a
subscriber that blocks on a DDS wait set, takes each message's bytes with the receive time,
and decodes them with rosbags' ROS 2 Jazzy type store. Reported: messages received of those
published, whether they came in order (the writer's source timestamps increase), the publish
jitter (action time minus deadline, from the stream's clock), the CPU time of a tick, and
the end-to-end latency (the subscriber's receive time minus the writer's source timestamp,
the same machine's clock). The baseline, in the same run: the loop a user writes first,
``time.sleep`` to each deadline and the binding's own serialiser
(``DataWriter.write(JointTrajectory(...))``), for the same time. Loopback only
(CYCLONEDDS_URI as the tests set it), on a domain of its own.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCHEDULE = os.path.join(ROOT, "experiments", "iiwa_rehab.toml")
DOMAIN = 230  # outside the tests' domains (100-199) and the examples' (42)
TOPIC = "/joint_trajectory_controller/joint_trajectory"
sys.path.insert(0, ROOT)


def subscriber(seconds: float, out: str) -> None:
    from cyclonedds._clayer import ddspy_take
    from cyclonedds.core import (
        InstanceState,
        Policy,
        Qos,
        ReadCondition,
        SampleState,
        ViewState,
        WaitSet,
    )
    from rosbags.typesys import Stores, get_typestore

    from cpgtool.live.dds_bus import DdsBus
    from cpgtool.live.ros2_messages import JointTrajectory

    ts = get_typestore(Stores.ROS2_JAZZY)
    bus = DdsBus(DOMAIN)
    qos = Qos(
        Policy.Reliability.Reliable(0),
        Policy.History.KeepLast(1000),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )
    reader = bus.reader(TOPIC, JointTrajectory, qos)
    mask = SampleState.Any | ViewState.Any | InstanceState.Any
    waitset = WaitSet(bus.participant)
    waitset.attach(ReadCondition(reader, mask))
    raw, sent, got = [], [], []
    end, last = time.monotonic() + seconds, None
    print("ready", flush=True)
    while time.monotonic() < end and (last is None or time.monotonic() - last < 2.0):
        waitset.wait(100_000_000)  # ns
        now = time.time_ns()
        for data, info in ddspy_take(reader._ref, mask, 1000):
            if info.valid_data:
                raw.append(bytes(data))
                sent.append(info.source_timestamp)
                got.append(now)
                last = time.monotonic()  # the stream ends: 2 s without a message
    decoded = [ts.deserialize_cdr(b, "trajectory_msgs/msg/JointTrajectory") for b in raw]
    positions = np.array([m.points[0].positions for m in decoded]) if decoded else np.zeros(0)
    np.savez(out, sent=np.array(sent), got=np.array(got), positions=positions)


def naive_stream(seconds: float) -> tuple[int, np.ndarray]:
    """The first loop a user writes: sleep to each deadline, the binding's serialiser."""
    from cpgtool.engine.online import OnlineCPG
    from cpgtool.live.dds_bus import DdsBus
    from cpgtool.live.ros2_messages import JointTrajectory, JointTrajectoryPoint, duration
    from cpgtool.runs.schedule import Schedule

    sched = Schedule.load(SCHEDULE)
    first = sched.segments[0]
    cpg = OnlineCPG(sched.library.limits, sched.gains, first.motion, first.period, state=sched.x0)
    bus = DdsBus(DOMAIN)
    writer = bus.writer(TOPIC, JointTrajectory)
    names = list(sched.library.joint_names)
    time.sleep(1.0)  # discovery
    period = 1e-3
    t0 = time.monotonic() + period
    jitter, k = [], 0
    while k < seconds / period:
        deadline = t0 + k * period
        gap = deadline - time.monotonic()
        if gap > 0:
            time.sleep(gap)
        jitter.append(time.monotonic() - deadline)
        y, yd, ydd = cpg.step(period, acceleration=True)
        point = JointTrajectoryPoint(y.tolist(), yd.tolist(), ydd.tolist(), [], duration(period))
        writer.write(JointTrajectory(joint_names=names, points=[point]))
        k += 1
    bus.close()
    return k, 1e6 * np.array(jitter)


def measured(published: int, path: str) -> dict:
    d = np.load(path)
    sent, got = d["sent"], d["got"]
    latency = (got - sent) * 1e-3  # us
    return {
        "received": f"{sent.size} of {published}",
        "in order": bool(np.all(np.diff(sent) > 0)),
        "latency median us": float(np.median(latency)) if sent.size else float("nan"),
        "latency 99.9% us": float(np.quantile(latency, 0.999)) if sent.size else float("nan"),
    }


def run_with_subscriber(seconds: float, publish) -> tuple[object, dict]:
    out = f"/tmp/cpgtool_ros2_bench_{os.getpid()}.npz"
    sub = subprocess.Popen(
        [sys.executable, __file__, "--subscriber", str(seconds + 60), out],
        stdout=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
    )
    assert sub.stdout is not None and sub.stdout.readline().strip() == "ready"
    result = publish(seconds)
    sub.wait()
    published = result.published if hasattr(result, "published") else result[0]
    stats = measured(published, out)
    os.remove(out)
    return result, stats


def main() -> None:
    from cpgtool.live.stream import StreamSettings, stream
    from cpgtool.runs.schedule import Schedule

    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 60.0
    sched = Schedule.load(SCHEDULE)

    def fast(s):
        time.sleep(1.0)  # discovery
        return stream(sched, StreamSettings(domain=DOMAIN, duration=s, feedback=False))

    report, fast_stats = run_with_subscriber(seconds, fast)
    (count, naive_jitter), naive_stats = run_with_subscriber(seconds, naive_stream)
    t = report.timing
    print(f"ROS 2 live: {seconds:g} s at 1 kHz, two processes, loopback ({os.cpu_count()} cores)")
    print(
        "| loop | received | in order | jitter median / 99.9% / max (us) | "
        "CPU a tick median (us) | latency median / 99.9% (us) |"
    )
    print("|---|---|---|---|---|---|")
    print(
        f"| cpgtool stream (CDR codec, spin to deadline) | {fast_stats['received']} (+ its "
        f"final stop) | {fast_stats['in order']} | {t.jitter_median_us:.1f} / "
        f"{t.jitter_p999_us:.1f} / {t.jitter_max_us:.0f} | {t.cpu_median_us:.0f} | "
        f"{fast_stats['latency median us']:.0f} / {fast_stats['latency 99.9% us']:.0f} |"
    )
    print(
        f"| naive (sleep, binding's serialiser) | {naive_stats['received']} | "
        f"{naive_stats['in order']} | {np.median(naive_jitter):.1f} / "
        f"{np.quantile(naive_jitter, 0.999):.1f} / {naive_jitter.max():.0f} | | "
        f"{naive_stats['latency median us']:.0f} / {naive_stats['latency 99.9% us']:.0f} |"
    )


if __name__ == "__main__":
    from tests.ros2_graph import LOOPBACK

    os.environ.setdefault("CYCLONEDDS_URI", LOOPBACK)
    if len(sys.argv) > 1 and sys.argv[1] == "--subscriber":
        subscriber(float(sys.argv[2]), sys.argv[3])
    else:
        main()
