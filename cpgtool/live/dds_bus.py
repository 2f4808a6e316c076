"""ROS 2 topics on DDS: the names, the quality of service and the raw bytes.

A ROS 2 topic ``/a/b`` is the DDS topic ``rt/a/b`` (ROS 2's prefix for topics), its type the
message's DDS name (:mod:`cpgtool.live.ros2_messages`), its data XCDR1 (``CDR_LE``), on the
domain ``ROS_DOMAIN_ID`` (0 when unset). Quality of service:

- what cpgtool publishes is offered RELIABLE, VOLATILE, KEEP_LAST: a reliable writer matches
  both reliable and best-effort subscriptions, a volatile one every volatile subscription, so
  joint_trajectory_controller's and forward_command_controller's subscriptions (the system
  default profile) and a ``ros2 topic echo`` all receive it;
- what cpgtool hears (``/joint_states``, the command topic) is requested BEST_EFFORT for the
  joint states (every publisher's offer satisfies it: joint_state_broadcaster's reliable one
  and a driver's sensor-data one) and RELIABLE for commands (a command is not lost).
"""

from __future__ import annotations

import os
import re
import threading

from cyclonedds._clayer import ddspy_take, ddspy_write
from cyclonedds.core import InstanceState, Policy, Qos, SampleState, ViewState
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from cpgtool.core.errors import CpgtoolError

#: DDS domains ROS 2 uses (ROS_DOMAIN_ID): 0-232 on Linux
DOMAIN_RANGE = (0, 232)
_NAME = re.compile(r"^/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")

_XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)
WRITER_QOS = Qos(
    Policy.Reliability.Reliable(max_blocking_time=0),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(10),
    _XCDR1,
)
COMMAND_QOS = Qos(
    Policy.Reliability.Reliable(max_blocking_time=0),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(100),
    _XCDR1,
)
SENSOR_QOS = Qos(
    Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(10), _XCDR1
)
_ANY = SampleState.Any | ViewState.Any | InstanceState.Any


def ros_topic(name: str, field: str = "topic") -> str:
    """A ROS 2 topic name checked (letters, digits and underscores between slashes), absolute."""
    if not isinstance(name, str) or not _NAME.match(name) or "__" in name:
        raise CpgtoolError(
            f"{name!r} is not a ROS 2 topic name (letters, digits and _ between /)", field=field
        )
    return name if name.startswith("/") else "/" + name


def dds_topic(name: str) -> str:
    """The DDS topic of a ROS 2 topic: ``/joint_states`` -> ``rt/joint_states``."""
    return "rt" + ros_topic(name)


def domain_id(value: int | None = None) -> int:
    """The DDS domain: ``value``, else ROS_DOMAIN_ID, else 0; checked against ROS 2's range."""
    field = "domain"
    if value is None:
        text = os.environ.get("ROS_DOMAIN_ID", "").strip()
        if not text:
            return 0
        field = "ROS_DOMAIN_ID"
        try:
            value = int(text)
        except ValueError:
            raise CpgtoolError(f"must be a whole number, got {text!r}", field=field) from None
    lo, hi = DOMAIN_RANGE
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise CpgtoolError(f"must be a whole number in [{lo}, {hi}], got {value!r}", field=field)
    return value


#: One topic created at a time in a process: two participants of one process (a stream and a
#: subscriber in a thread, as the tests run them) creating the same topic and type at once
#: failed once in Cyclone DDS's binding ("Non specific error ... initialisation of a Topic").
_TOPIC_CREATION = threading.Lock()


class DdsBus:
    """A DDS participant with the ROS 2 topics of one program: writers and readers by ROS 2
    topic name, each with its message type and quality of service."""

    def __init__(self, domain: int | None = None):
        self.domain = domain_id(domain)
        self.participant = DomainParticipant(self.domain)
        self._topics: dict[str, Topic] = {}

    def _topic(self, name: str, kind: type) -> Topic:
        dds = dds_topic(name)
        with _TOPIC_CREATION:
            topic = self._topics.get(dds)
            if topic is None:
                topic = self._topics[dds] = Topic(self.participant, dds, kind)
        return topic

    def writer(self, name: str, kind: type, qos: Qos = WRITER_QOS) -> DataWriter:
        return DataWriter(self.participant, self._topic(name, kind), qos=qos)

    def reader(self, name: str, kind: type, qos: Qos = SENSOR_QOS) -> DataReader:
        return DataReader(self.participant, self._topic(name, kind), qos=qos)

    def close(self) -> None:
        """Leave the domain: the participant and its readers and writers are deleted (other
        participants see this program's endpoints go at once, not at a lease's end)."""
        self._topics.clear()
        self.participant.__del__()  # the binding deletes an entity once (dds_delete)


def take_raw(reader: DataReader, most: int = 256) -> list[bytes]:
    """The serialised samples waiting in ``reader`` (the CDR as it came off the wire, with its
    4-byte encapsulation header), taken: for a subscriber that decodes with another type
    system (rosbags' ROS 2 type stores in the tests and the benchmark)."""
    got = ddspy_take(reader._ref, _ANY, most)
    if isinstance(got, int):
        raise CpgtoolError(f"DDS take failed (return code {got})", field="dds")
    return [bytes(data) for data, info in got if info.valid_data]


def write_raw(writer: DataWriter, data: bytes) -> None:
    """Publish serialised CDR (with its encapsulation header, padded to 4 bytes) as it is:
    :mod:`cpgtool.live.cdr_codec` writes a tick's message in microseconds."""
    got = ddspy_write(writer._ref, data)
    if got < 0:
        raise CpgtoolError(f"DDS write failed (return code {got})", field="dds")
