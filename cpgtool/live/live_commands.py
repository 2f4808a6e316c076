"""The command topic's language: one ``std_msgs/String`` a command, words and ``key=value``.

    switch MOTION [period=S] [blend=S] [align=true|false]   track another motion
    gait L T                     a walker: walk towards the gait family's member (L m, T s)
    stop [POSTURE] [blend=S]     blend to a posture of the library, or hold where it is
    start [MOTION] [period=S] [blend=S]   after a stop: resume from the measured joints
    quit                         end the stream (holding)

Parsing checks the words and numbers; the stream checks the rest as ``OnlineCPG`` does (the
motion in the library, playable at its period, the blend feasible) and publishes each
command's outcome on the status topic, ``ok: ...`` or ``refused: ...: why``.
"""

from __future__ import annotations

import math
import shlex
from dataclasses import dataclass

from cpgtool.core.errors import CpgtoolError

#: each verb, its positional words and its keys
VERBS: dict[str, tuple[tuple[str, ...], frozenset[str]]] = {
    "switch": (("motion",), frozenset({"period", "blend", "align"})),
    "gait": (("step_length", "step_time"), frozenset()),
    "stop": (("posture?",), frozenset({"blend"})),
    "start": (("motion?",), frozenset({"period", "blend"})),
    "quit": ((), frozenset()),
}
#: the longest command text (characters)
MAX_COMMAND = 1000


@dataclass(frozen=True)
class LiveCommand:
    verb: str
    name: str | None = None  # a motion or posture
    period: float | None = None
    blend: float | None = None
    align: bool = False
    step_length: float | None = None
    step_time: float | None = None
    text: str = ""


def _number(word: str, key: str) -> float:
    try:
        value = float(word)
    except ValueError:
        raise CpgtoolError(f"{key} must be a number, got {word!r}", field=key) from None
    if not math.isfinite(value):
        raise CpgtoolError(f"{key} must be finite, got {word!r}", field=key)
    return value


def parse_command(text: str) -> LiveCommand:
    """A command from its text; a CpgtoolError (one line, naming the word) if it is not one."""
    if len(text) > MAX_COMMAND:
        raise CpgtoolError(f"longer than {MAX_COMMAND} characters", field="command")
    try:
        words = shlex.split(text)
    except ValueError as err:
        raise CpgtoolError(f"cannot split into words ({err})", field="command") from None
    if not words:
        raise CpgtoolError("empty", field="command")
    verb, rest = words[0], words[1:]
    if verb not in VERBS:
        raise CpgtoolError(f"unknown verb {verb!r} (one of: {', '.join(VERBS)})", field="command")
    positional, keys = VERBS[verb]
    words_, options = [w for w in rest if "=" not in w], [w for w in rest if "=" in w]
    most = len(positional)
    least = sum(1 for p in positional if not p.endswith("?"))
    if not least <= len(words_) <= most:
        wanted = " ".join(f"[{p[:-1]}]" if p.endswith("?") else p for p in positional)
        raise CpgtoolError(f"takes: {verb} {wanted}".rstrip(), field="command")
    fields: dict = {"verb": verb, "text": text}
    for spec, word in zip(positional, words_, strict=False):
        key = spec.rstrip("?")
        if key in ("step_length", "step_time"):
            fields[key] = _number(word, key)
        else:
            fields["name"] = word
    for option in options:
        key, _, word = option.partition("=")
        if key not in keys:
            allowed = ", ".join(sorted(keys)) or "none"
            raise CpgtoolError(
                f"{verb} takes no key {key!r} (keys: {allowed})", field=key or "command"
            )
        if key == "align":
            if word not in ("true", "false"):
                raise CpgtoolError(f"align must be true or false, got {word!r}", field="align")
            fields["align"] = word == "true"
        else:
            value = _number(word, key)
            if key == "period" and not value > 0:
                raise CpgtoolError(f"period must be > 0 s, got {word}", field="period")
            if key == "blend" and value < 0:
                raise CpgtoolError(f"blend must be >= 0 s, got {word}", field="blend")
            fields[key] = value
    return LiveCommand(**fields)
