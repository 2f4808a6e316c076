"""What a sweep already did: the rows of its finished ``runs.parquet`` and of its journal
``runs.partial.jsonl``, checked row by row before they are resumed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from cpgtool.core.errors import CpgtoolError
from cpgtool.files.atomic_files import atomic_path
from cpgtool.files.input_files import check_input_file, read_text
from cpgtool.runs.sweep_plan import SweepPlan

#: the file a sweep appends each finished batch's rows to, until runs.parquet holds them all
JOURNAL = "runs.partial.jsonl"
COLUMNS = (
    "run",
    "key",
    "B",
    "K",
    "D",
    "gamma",
    "p",
    "period_scale",
    "variant",
    "y0",
    "ydot0",
    "finite",
    "closest_bound_distance_rad",
    "speed_margin_rad_s",
    "peak_acceleration_rad_s2",
    "final_phi_minus_t",
    "method",
    "dt",
    "rk4_steps",
    "batch_columns",
    "cvodes_steps",
    "dopri5_steps",
)


def finished_rows(out: Path) -> list[dict]:
    """The rows of a finished sweep's ``runs.parquet`` (as the journal holds them), or none
    where there is no readable one."""
    path = out / "runs.parquet"
    if not path.is_file():
        return []
    try:
        check_input_file(path, "parquet")
        table = pd.read_parquet(path)
    except (CpgtoolError, OSError, ValueError, TypeError, KeyError):
        return []
    return [
        {k: (v.item() if isinstance(v, np.generic) else v) for k, v in row.items()}
        for row in table.to_dict("records")
    ]


def resumed_rows(out: Path, plan: SweepPlan) -> tuple[dict[str, dict], int]:
    """The rows of an earlier sweep into ``out`` that belong to this plan and are whole: those
    of its ``runs.parquet`` (a finished sweep) and of ``runs.partial.jsonl`` (an interrupted
    one). A row cut by an interruption, damaged, or of other inputs is dropped and its run
    computed again."""
    keys = {r["key"] for r in plan.specs}
    nseg = None
    done: dict[str, dict] = {}
    dropped = 0
    partial = out / JOURNAL
    lines: list[str | dict] = []
    try:
        if partial.is_file():
            lines += read_text(partial, "jsonl").splitlines()
    except CpgtoolError:
        pass
    for line in [*finished_rows(out), *lines]:
        if isinstance(line, dict):
            row = line
        else:
            try:
                row = json.loads(line)
            except (json.JSONDecodeError, RecursionError):
                dropped += 1
                continue
        if not _whole_row(row, keys):
            dropped += 1
            continue
        conv = sorted(k for k in row if k.startswith("converge_time_s_"))
        if nseg is None:
            nseg = len(conv)
        if len(conv) != nseg:
            dropped += 1
            continue
        done[row["key"]] = row
    if partial.is_file():
        with atomic_path(partial) as tmp:
            tmp.write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in done.values()))
    return done, dropped


def _whole_row(row, keys: set[str]) -> bool:
    if not isinstance(row, dict) or row.get("key") not in keys:
        return False
    if any(c not in row for c in COLUMNS):
        return False
    if not isinstance(row["finite"], bool) or not isinstance(row["run"], int):
        return False
    numeric = (
        "closest_bound_distance_rad",
        "speed_margin_rad_s",
        "peak_acceleration_rad_s2",
        "final_phi_minus_t",
    )
    return all(isinstance(row[c], int | float) and not isinstance(row[c], bool) for c in numeric)
