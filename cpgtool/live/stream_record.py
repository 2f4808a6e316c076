"""``cpgtool stream --record FOLDER``: what a stream published and heard, tick by tick.

Written when the stream ends (whatever ends it), atomically into FOLDER:

- ``stream.csv``: per tick ``t`` (s, the oscillator's time), ``late_us`` (the tick's action
  time minus its deadline), ``motion`` (tracked), then per joint ``J`` (the published y, rad),
  ``J_dot`` (rad/s), ``J_ddot`` (rad/s^2), ``J_measured`` and ``J_dot_measured`` (the newest
  joint state, NaN without feedback), and ``feedback_age_ms``;
- ``events.csv``: ``t``, ``event`` (each command's outcome, losses, resyncs, stops, the end);
- ``provenance.json``: the software's versions, the schedule and library with their SHA-256,
  the stream's settings and its report.

A stream is not reproducible (the robot and the clock are in it); its record says what it
was made from. At most :data:`MAX_RECORDED_TICKS` ticks are recorded (refused up front).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.files.atomic_files import write_text
from cpgtool.files.output_paths import check_output_folder, staged_folder
from cpgtool.files.tables import write_table
from cpgtool.library.store import canonical_json, software_versions

#: the most ticks a record holds (2e6: 33 minutes at 1 kHz)
MAX_RECORDED_TICKS = 2_000_000


class StreamRecord:
    """Rows kept in preallocated arrays as the stream ticks; :meth:`write` at the end."""

    def __init__(self, folder: str | Path, joints: list[str], ticks: int):
        if ticks > MAX_RECORDED_TICKS:
            raise CpgtoolError(
                f"records at most {MAX_RECORDED_TICKS:,} ticks; this stream can run "
                f"{ticks:,}: a shorter --duration or a lower --rate",
                field="record",
            )
        self.folder = check_output_folder(folder, "stream")
        self.joints = list(joints)
        n = len(joints)
        self._t = np.empty(ticks)
        self._late = np.empty(ticks)
        self._out = np.empty((ticks, 3, n))
        self._seen = np.full((ticks, 2, n), np.nan)
        self._age = np.full(ticks, np.nan)
        self._motion: list[str] = []
        self.events: list[tuple[float, str]] = []
        self.rows = 0

    def tick(self, t, late_us, motion, y, yd, ydd, seen=None, age=None) -> None:
        k = self.rows
        if k >= self._t.size:
            return
        self._t[k], self._late[k] = t, late_us
        self._out[k, 0], self._out[k, 1], self._out[k, 2] = y, yd, ydd
        if seen is not None:
            self._seen[k, 0], self._seen[k, 1] = seen
            self._age[k] = 1e3 * age
        self._motion.append(motion)
        self.rows += 1

    def event(self, t: float, text: str) -> None:
        self.events.append((float(t), text))

    def write(self, provenance: dict) -> list[Path]:
        import pandas as pd

        k = self.rows
        cols: dict = {"t": self._t[:k], "late_us": self._late[:k], "motion": self._motion[:k]}
        for j, name in enumerate(self.joints):
            cols[name] = self._out[:k, 0, j]
            cols[f"{name}_dot"] = self._out[:k, 1, j]
            cols[f"{name}_ddot"] = self._out[:k, 2, j]
            cols[f"{name}_measured"] = self._seen[:k, 0, j]
            cols[f"{name}_dot_measured"] = self._seen[:k, 1, j]
        cols["feedback_age_ms"] = self._age[:k]
        events = pd.DataFrame(self.events, columns=["t", "event"])
        with staged_folder(self.folder, "stream") as stage:
            write_table(pd.DataFrame(cols), stage / "stream.csv")
            write_table(events, stage / "events.csv")
            text = json.dumps(json.loads(canonical_json(provenance)), indent=2, sort_keys=True)
            write_text(stage / "provenance.json", text + "\n")
        return [self.folder / name for name in ("stream.csv", "events.csv", "provenance.json")]


def stream_provenance(schedule, settings, report) -> dict:
    return {
        "software": software_versions(),
        "inputs_sha256": schedule.input_hashes(),
        "schedule": str(schedule.path) if schedule.path else None,
        "library": str(schedule.library_path) if schedule.library_path else None,
        "gains": schedule.gains.to_dict(),
        "settings": asdict(settings),
        "report": {**asdict(report), "timing": asdict(report.timing)},
    }
