"""A private ROS 2 graph for a test: a DDS domain of its own (so parallel test processes do
not hear each other) on the loopback interface with unicast discovery (so it needs no
multicast, which CI machines may lack), for this process and the processes it starts."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys

LOOPBACK = (
    '<CycloneDDS><Domain Id="any"><General><Interfaces><NetworkInterface name="lo"/>'
    "</Interfaces><AllowMulticast>false</AllowMulticast></General><Discovery>"
    "<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>60"
    '</MaxAutoParticipantIndex><Peers><Peer Address="127.0.0.1"/></Peers></Discovery>'
    "</Domain></CycloneDDS>"
)
_COUNTER = itertools.count()


def private_domain() -> int:
    """A domain id for one test, from the process id and a counter: in 100-199, clear of the
    examples' (42) and the benchmark's (230); ROS 2's ids go to 232."""
    return 100 + (os.getpid() * 7 + next(_COUNTER)) % 100


def use_loopback(monkeypatch) -> None:
    """This process's DDS (set before its first participant) on the loopback interface."""
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK)


def cpgtool_process(*args) -> subprocess.Popen:
    """``cpgtool ARGS`` as a process of its own on the same private graph."""
    env = dict(os.environ, CYCLONEDDS_URI=LOOPBACK)
    return subprocess.Popen(
        [sys.executable, "-m", "cpgtool", *map(str, args)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
