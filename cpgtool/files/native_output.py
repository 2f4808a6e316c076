"""What C++ libraries print (urdfdom inside pinocchio, MuJoCo's compiler, CasADi, IPOPT) is
caught at the file-descriptor level, so a user sees cpgtool's one line, not their multi-line
messages; the caught text is given to that line as its reason (``CPGTOOL_DEBUG=1`` also
passes it through to stderr as it came)."""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
from collections.abc import Iterator

#: urdfdom's "         at line 103 in .../model.cpp" lines and its "Error:" prefixes
_NOISE = re.compile(r"^\s*at line \d+ in \S+$")
_PREFIX = re.compile(r"^\s*(Error|Warning|Warn|Info|Debug):\s*", re.IGNORECASE)


class NativeOutput:
    """The text caught by :func:`native_output_caught`, available after the block."""

    def __init__(self) -> None:
        self.text = ""

    def summary(self, limit: int = 300) -> str:
        """The caught messages on one line, without urdfdom's source locations."""
        lines = [
            _PREFIX.sub("", line).strip()
            for line in self.text.splitlines()
            if line.strip() and not _NOISE.match(line)
        ]
        return "; ".join(dict.fromkeys(lines))[:limit]


def _writes_to(stream, fd: int) -> bool:
    """``stream`` is a Python stream over file descriptor ``fd`` (not a StringIO a caller
    put in its place, whose text never reaches the descriptor)."""
    try:
        return stream is not None and stream.fileno() == fd
    except (AttributeError, OSError, ValueError):
        return False


@contextlib.contextmanager
def native_output_caught(fds: tuple[int, ...] = (1, 2)) -> Iterator[NativeOutput]:
    """Send what native code writes to ``fds`` (stdout, stderr) into a buffer for the block.
    Python's own streams are flushed first, so nothing of cpgtool's is caught."""
    caught = NativeOutput()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    saved, streams = [], (sys.stdout, sys.stderr)
    with tempfile.TemporaryFile(mode="w+b") as sink:
        try:
            for fd in fds:
                try:
                    saved.append((fd, os.dup(fd)))
                except OSError:  # fd not open (a daemon): nothing to catch
                    continue
                os.dup2(sink.fileno(), fd)
            # cpgtool's own messages (progress from a solver's callback) still get out
            for fd, copy in saved:
                if fd in (1, 2) and _writes_to(streams[fd - 1], fd):
                    stream = open(
                        copy,
                        "w",
                        closefd=False,
                        buffering=1,  # noqa: SIM115
                        encoding=getattr(streams[fd - 1], "encoding", None),
                        errors="replace",
                    )
                    setattr(sys, ("stdout", "stderr")[fd - 1], stream)
            yield caught
        finally:
            for fd, stream in ((1, sys.stdout), (2, sys.stderr)):
                if stream is not streams[fd - 1]:
                    with contextlib.suppress(Exception):
                        stream.flush()
                    setattr(sys, ("stdout", "stderr")[fd - 1], streams[fd - 1])
            for fd, copy in saved:
                os.dup2(copy, fd)
                os.close(copy)
            sink.seek(0)
            caught.text = sink.read(1 << 20).decode("utf-8", "replace")
            if caught.text and os.environ.get("CPGTOOL_DEBUG"):
                sys.stderr.write(caught.text)
                sys.stderr.flush()
