"""The CPG live on a ROS 2 graph: a simulated iiwa (MuJoCo, a process of its own) takes
trajectory_msgs/JointTrajectory on /joint_trajectory_controller/joint_trajectory and publishes
/joint_states; the stream starts from the robot's measured joints, plays Table II's first
circle, and takes two commands on /cpgtool/command: one it refuses (its blend is too short for
the speed limits, and it says the shortest that works) and one it does. No ROS 2 install: DDS
speaks ROS 2's wire protocol (docs/ros2_live.md).

    python examples/07_stream_to_ros2.py
"""

import subprocess
import sys
import threading
import time
from pathlib import Path

from cpgtool.live.dds_bus import DdsBus
from cpgtool.live.ros2_messages import String
from cpgtool.live.stream import StreamSettings, stream
from cpgtool.runs.schedule import Schedule

SCHEDULE = Path(__file__).resolve().parents[1] / "experiments" / "iiwa_rehab.toml"
DOMAIN = 42  # ROS_DOMAIN_ID: a domain of its own, so it meets no other graph

# the robot: cpgtool simulated-robot, as a separate process (a real robot would be here)
robot = subprocess.Popen(
    [
        sys.executable,
        "-m",
        "cpgtool",
        "--quiet",
        "simulated-robot",
        "--schedule",
        str(SCHEDULE),
        "--domain",
        str(DOMAIN),
        "--duration",
        "12",
    ],
    stdout=subprocess.PIPE,
    text=True,
)

# an operator: two commands on the command topic, 3 s into the stream
bus = DdsBus(DOMAIN)
commands = bus.writer("/cpgtool/command", String)


def operator():
    time.sleep(3.0)
    commands.write(String("switch vertical_circle_center blend=2"))  # too short: refused
    time.sleep(0.5)
    commands.write(String("switch vertical_circle_center blend=4"))  # done


threading.Thread(target=operator, daemon=True).start()

# the stream: 6 s at 1 kHz, then a blend to rest (it prints each command's outcome)
report = stream(Schedule.load(SCHEDULE), StreamSettings(domain=DOMAIN, duration=6.0), say=print)
print("\n".join(report.lines()))
print(robot.communicate()[0].strip().splitlines()[0])
