"""CDR (XCDR1, little endian: ROS 2's ``CDR_LE``) for the messages a control tick sends and
reads, written and read with ``struct`` and numpy in a few microseconds instead of the
binding's general serialiser (30-40 us a message, most of a 1 kHz tick's budget). The bytes
are those of :mod:`cpgtool.live.ros2_messages` (a test holds them to the binding's and to
rosbags' Humble and Jazzy type stores).

Layout: a 4-byte encapsulation header (0x0001: CDR little endian; options 0), then the
fields in order, each aligned to its size from the first byte after the header (4 for
int32, uint32 and a string's or sequence's length, 8 for float64); a string is its length
with the terminating NUL, its bytes and the NUL. The whole is padded to a multiple of 4, as
the DDS writer pads it.
"""

from __future__ import annotations

import struct

import numpy as np

HEADER = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")


class _Writer:
    def __init__(self):
        self.buf = bytearray(HEADER)

    def align(self, n: int) -> None:
        pad = -(len(self.buf) - 4) % n
        if pad:
            self.buf += b"\x00" * pad

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += _U32.pack(v)

    def time(self, sec: int, nanosec: int) -> None:
        self.align(4)
        self.buf += _TIME.pack(sec, nanosec)

    def string(self, s: str) -> None:
        b = s.encode()
        self.u32(len(b) + 1)
        self.buf += b + b"\x00"

    def strings(self, names) -> None:
        self.u32(len(names))
        for s in names:
            self.string(s)

    def doubles(self, v: np.ndarray) -> None:
        self.u32(v.size)
        if v.size:
            self.align(8)
            self.buf += np.ascontiguousarray(v, dtype="<f8").tobytes()

    def done(self) -> bytes:
        self.align(4)
        return bytes(self.buf)


def _ns(seconds: float) -> tuple[int, int]:
    ns = int(round(seconds * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


def joint_trajectory(
    names, q, qd, qdd, time_from_start: float, stamp: tuple[int, int] = (0, 0), frame: str = ""
) -> bytes:
    """trajectory_msgs/JointTrajectory with one point (positions, velocities,
    accelerations; no effort)."""
    w = _Writer()
    w.time(*stamp)
    w.string(frame)
    w.strings(names)
    w.u32(1)
    for v in (q, qd, qdd):
        w.doubles(np.asarray(v, dtype=float))
    w.doubles(np.empty(0))
    w.time(*_ns(time_from_start))
    return w.done()


def float64_multi_array(values, label: str = "") -> bytes:
    """std_msgs/Float64MultiArray with one dimension (label, size, stride = size)."""
    v = np.asarray(values, dtype=float)
    w = _Writer()
    w.u32(1)
    w.string(label)
    w.u32(v.size)
    w.u32(v.size)
    w.u32(0)  # data_offset
    w.doubles(v)
    return w.done()


def joint_state(names, q, qd, effort, stamp: tuple[int, int] = (0, 0), frame: str = "") -> bytes:
    w = _Writer()
    w.time(*stamp)
    w.string(frame)
    w.strings(names)
    for v in (q, qd, effort):
        w.doubles(np.asarray(v, dtype=float))
    return w.done()


def string(text: str) -> bytes:
    w = _Writer()
    w.string(text)
    return w.done()


class CdrError(ValueError):
    """Bytes that are not the expected message."""


class _Reader:
    def __init__(self, data: bytes):
        if len(data) < 4 or data[:2] != b"\x00\x01":
            raise CdrError("not little-endian CDR (XCDR1)")
        self.data, self.at = data, 4

    def align(self, n: int) -> None:
        self.at += -(self.at - 4) % n

    def u32(self) -> int:
        self.align(4)
        if self.at + 4 > len(self.data):
            raise CdrError("truncated")
        (v,) = _U32.unpack_from(self.data, self.at)
        self.at += 4
        return v

    def time(self) -> tuple[int, int]:
        self.align(4)
        if self.at + 8 > len(self.data):
            raise CdrError("truncated")
        v = _TIME.unpack_from(self.data, self.at)
        self.at += 8
        return v

    def string(self) -> str:
        n = self.u32()
        if n == 0 or self.at + n > len(self.data):
            raise CdrError("bad string")
        s = self.data[self.at : self.at + n - 1].decode()
        self.at += n
        return s

    def strings(self) -> tuple[str, ...]:
        n = self.u32()
        if n > len(self.data):
            raise CdrError("bad sequence")
        return tuple(self.string() for _ in range(n))

    def doubles(self) -> np.ndarray:
        n = self.u32()
        if n == 0:
            return np.empty(0)
        self.align(8)
        end = self.at + 8 * n
        if end > len(self.data):
            raise CdrError("truncated")
        v = np.frombuffer(self.data, dtype="<f8", count=n, offset=self.at)
        self.at = end
        return v


def read_joint_state(data: bytes):
    """(stamp (sec, nanosec), names, positions, velocities, efforts) of a JointState."""
    r = _Reader(data)
    stamp = r.time()
    r.string()
    names = r.strings()
    return stamp, names, r.doubles(), r.doubles(), r.doubles()


def read_joint_trajectory(data: bytes):
    """(joint names, the first point's (positions, velocities, accelerations), its
    time_from_start in s), the point None without points."""
    r = _Reader(data)
    r.time()
    r.string()
    names = r.strings()
    if r.u32() == 0:
        return names, None, 0.0
    point = (r.doubles(), r.doubles(), r.doubles())
    r.doubles()  # effort
    sec, nanosec = r.time()
    return names, point, sec + 1e-9 * nanosec


def read_float64_multi_array(data: bytes) -> np.ndarray:
    r = _Reader(data)
    for _ in range(r.u32()):
        r.string()
        r.u32()
        r.u32()
    r.u32()
    return r.doubles()


def read_string(data: bytes) -> str:
    return _Reader(data).string()
