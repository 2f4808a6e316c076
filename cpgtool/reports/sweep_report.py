"""``cpgtool sweep``: a parameter sweep's tables (:func:`cpgtool.runs.sweep.run_sweep`) and
its summary figures (:func:`cpgtool.figures.sweep.sweep_figures`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pandas as pd

from cpgtool.figures.sweep import sweep_figures
from cpgtool.runs.sweep import run_sweep


def sweep_report(
    schedule_path: str | Path,
    grid_path: str | Path,
    out: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    confirmed: bool = False,
    progress: Callable[[str], None] | None = None,
) -> tuple[pd.DataFrame, list[Path]]:
    """Run (or resume) the sweep, write runs.parquet, runs.csv and the figures; the table
    and the paths written."""
    out = Path(out)
    table = run_sweep(
        schedule_path,
        grid_path,
        out,
        scheduler=scheduler,
        workers=workers,
        confirmed=confirmed,
        progress=progress,
    )
    figures = sweep_figures(table, out)
    return table, [out / "runs.parquet", out / "runs.csv", *map(Path, figures)]
