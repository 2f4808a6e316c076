"""The ROS 2 messages cpgtool speaks, as DDS types: field for field the ROS 2 definitions
(Humble to Jazzy, unchanged between them), under the type names ROS 2's middleware gives
them on the wire (``pkg::msg::dds_::Type_``), serialised as the CDR (XCDR1, little endian)
ROS 2 uses. A test holds the bytes to rosbags' Humble and Jazzy type stores.

    builtin_interfaces/Time, Duration   int32 sec, uint32 nanosec
    std_msgs/Header                     Time stamp, string frame_id
    std_msgs/String                     string data
    std_msgs/MultiArrayDimension        string label, uint32 size, uint32 stride
    std_msgs/MultiArrayLayout           MultiArrayDimension[] dim, uint32 data_offset
    std_msgs/Float64MultiArray          MultiArrayLayout layout, float64[] data
    trajectory_msgs/JointTrajectoryPoint  float64[] positions, velocities, accelerations,
                                        effort; Duration time_from_start
    trajectory_msgs/JointTrajectory     Header header, string[] joint_names,
                                        JointTrajectoryPoint[] points
    sensor_msgs/JointState              Header header, string[] name, float64[] position,
                                        velocity, effort
"""

# no `from __future__ import annotations`: cyclonedds reads the field types at run time

import math
from dataclasses import dataclass, field

# mypy: disable-error-code="type-arg, assignment"
# (the binding's ``sequence[T]`` is an annotation it reads at run time, not a generic type)
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint32


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Duration(IdlStruct, typename="builtin_interfaces::msg::dds_::Duration_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str = ""


@dataclass
class MultiArrayDimension(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayDimension_"):
    label: str = ""
    size: uint32 = 0
    stride: uint32 = 0


@dataclass
class MultiArrayLayout(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayLayout_"):
    dim: sequence[MultiArrayDimension] = field(default_factory=list)
    data_offset: uint32 = 0


@dataclass
class Float64MultiArray(IdlStruct, typename="std_msgs::msg::dds_::Float64MultiArray_"):
    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: sequence[float64] = field(default_factory=list)


@dataclass
class JointTrajectoryPoint(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectoryPoint_"):
    positions: sequence[float64] = field(default_factory=list)
    velocities: sequence[float64] = field(default_factory=list)
    accelerations: sequence[float64] = field(default_factory=list)
    effort: sequence[float64] = field(default_factory=list)
    time_from_start: Duration = field(default_factory=Duration)


@dataclass
class JointTrajectory(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectory_"):
    header: Header = field(default_factory=Header)
    joint_names: sequence[str] = field(default_factory=list)
    points: sequence[JointTrajectoryPoint] = field(default_factory=list)


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header = field(default_factory=Header)
    name: sequence[str] = field(default_factory=list)
    position: sequence[float64] = field(default_factory=list)
    velocity: sequence[float64] = field(default_factory=list)
    effort: sequence[float64] = field(default_factory=list)


#: each message type by its ROS 2 name (``pkg/msg/Type``)
ROS2_TYPES: dict[str, type] = {
    "builtin_interfaces/msg/Time": Time,
    "builtin_interfaces/msg/Duration": Duration,
    "std_msgs/msg/Header": Header,
    "std_msgs/msg/String": String,
    "std_msgs/msg/MultiArrayDimension": MultiArrayDimension,
    "std_msgs/msg/MultiArrayLayout": MultiArrayLayout,
    "std_msgs/msg/Float64MultiArray": Float64MultiArray,
    "trajectory_msgs/msg/JointTrajectoryPoint": JointTrajectoryPoint,
    "trajectory_msgs/msg/JointTrajectory": JointTrajectory,
    "sensor_msgs/msg/JointState": JointState,
}


def stamp(seconds: float) -> Time:
    """A builtin_interfaces/Time of ``seconds`` (>= 0), nanoseconds rounded down."""
    ns = int(math.floor(seconds * 1e9))
    return Time(ns // 1_000_000_000, ns % 1_000_000_000)


def duration(seconds: float) -> Duration:
    """A builtin_interfaces/Duration of ``seconds`` (>= 0), to the nearest nanosecond."""
    ns = int(round(seconds * 1e9))
    return Duration(ns // 1_000_000_000, ns % 1_000_000_000)


def seconds_of(t: Time | Duration) -> float:
    return t.sec + 1e-9 * t.nanosec
