"""``cpgtool sweep``: parameter sweeps of one schedule, batched, parallel, resumable.

A grid file (TOML, see ``docs/sweep_format.md``) spans gains, gamma, p, a period scale and
random initial states. Every run is keyed by a hash of its inputs (schedule and library
hashes, parameters, initial state, step); finished runs are appended to
``DIR/runs.partial.jsonl`` as they complete, so an interrupted sweep resumes where it stopped
and computes no run twice. At the end ``DIR/runs.parquet`` and ``DIR/runs.csv`` hold one tidy
row per run, in run order, with summary figures beside them.

Runs are integrated in batches of N columns by :class:`cpgtool.engine.batch.BatchIntegrator`
(fixed step RK4 in generated C), batches spread over local processes (all cores by default) or
over a Dask distributed cluster (``scheduler=ADDRESS``). The plan is
:mod:`cpgtool.runs.sweep_plan`'s, the resumed rows :mod:`cpgtool.runs.sweep_journal`'s, the
executors :mod:`cpgtool.runs.sweep_executors`'; this module runs a plan into its folder.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import stat
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from cpgtool.core.errors import CpgtoolError
from cpgtool.files.atomic_files import atomic_path, storage_error
from cpgtool.files.input_files import file_kind
from cpgtool.files.output_paths import MARKER, check_output_folder, claim_folder, output_lock
from cpgtool.files.tables import write_table
from cpgtool.runs.sweep_executors import batches_of, execute
from cpgtool.runs.sweep_journal import COLUMNS, JOURNAL, resumed_rows
from cpgtool.runs.sweep_plan import SweepPlan, check_scheduler, check_workers, plan_sweep


def run_sweep(
    schedule_path: str | Path,
    grid_path: str | Path,
    out: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    confirmed: bool = False,
    progress: Callable[[str], None] | None = None,
) -> pd.DataFrame:
    """Plan, run what is not done yet, and write runs.parquet and runs.csv (the figures are
    :func:`cpgtool.reports.sweep_report.sweep_report`'s). One sweep writes in ``out`` at a
    time (a lock); a run whose output is not finite has no convergence time."""
    workers = check_workers(workers)
    if scheduler is not None:
        check_scheduler(scheduler)
    out = check_output_folder(out)
    _check_journal(out)
    plan = plan_sweep(schedule_path, grid_path, confirmed=confirmed, workers=workers)
    created = not os.path.lexists(out)
    with output_lock(out):
        try:
            claim_folder(out, "sweep")
            return _run_plan(plan, out, scheduler, workers, progress)
        except BaseException as err:
            if created:  # a folder of this sweep with no finished run in it
                _remove_if_nothing_done(out)
            located = storage_error(err, out) if isinstance(err, OSError) else None
            if located is None:
                raise
            raise located from None


def _remove_if_nothing_done(out: Path) -> None:
    """Remove the folder this sweep made when it holds nothing but the marker and an empty
    journal (a full disk or Ctrl-C before the first batch finished): nothing to resume."""
    journal = out / JOURNAL
    try:
        names = set(os.listdir(out))
        empty = not journal.exists() or journal.stat().st_size == 0
    except OSError:
        return
    if empty and names <= {MARKER, f".{MARKER}.part", journal.name}:
        shutil.rmtree(out, ignore_errors=True)


def _check_journal(out: Path) -> None:
    """What is at the journal's path in ``out`` is a regular file, or nothing."""
    partial = out / JOURNAL
    with contextlib.suppress(FileNotFoundError):
        mode = os.lstat(partial).st_mode
        if not stat.S_ISREG(mode):
            raise CpgtoolError(
                f"is {file_kind(mode)}, not a sweep journal: give another folder",
                file=str(partial),
            )


def _run_plan(plan: SweepPlan, out: Path, scheduler, workers, progress) -> pd.DataFrame:
    partial = out / JOURNAL
    done, dropped = resumed_rows(out, plan)
    todo = [r for r in plan.specs if r["key"] not in done]
    if progress:
        progress(
            f"{len(plan.specs)} runs, {len(plan.specs) - len(todo)} already done, "
            f"{len(todo)} to run"
        )
        if dropped:
            progress(f"  ({dropped} cut, damaged or foreign lines of {partial.name} dropped)")
    batches = batches_of(todo, plan.settings.batch)
    total = len(todo)
    finished = 0
    if todo:  # a finished sweep run again opens no journal
        with open(partial, "a", encoding="utf-8") as log:
            for rows in execute(plan, batches, scheduler, workers):
                for row in rows:
                    log.write(json.dumps(row, sort_keys=True) + "\n")
                    done[row["key"]] = row
                log.flush()
                os.fsync(log.fileno())
                finished += len(rows)
                if progress:
                    progress(f"  {finished}/{total} runs")
    table = pd.DataFrame([done[r["key"]] for r in plan.specs]).sort_values("run")
    conv = sorted(
        (c for c in table.columns if c.startswith("converge_time_s_")),
        key=lambda c: int(c.rsplit("_", 1)[1]),
    )
    table = table[[c for c in COLUMNS if c in table.columns] + conv].reset_index(drop=True)
    table.loc[~table["finite"].astype(bool), conv] = np.nan
    with atomic_path(out / "runs.parquet") as tmp:
        table.to_parquet(tmp, index=False)
    write_table(table, out / "runs.csv")
    partial.unlink(missing_ok=True)  # every row is in runs.parquet now: the journal is done
    return table
