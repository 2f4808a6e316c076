"""``cpgtool simulate``: a schedule file to a written run folder, or to the two runs of a
``[comparison]`` schedule."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from cpgtool.files.output_paths import check_output_folder, moved, staged_folder
from cpgtool.runs.comparison import run_comparison, write_comparison
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.simulation import simulate


def simulate_file(
    schedule_path: str | Path,
    out: str | Path,
    progress: Callable[[str], None] | None = None,
    *,
    confirmed: bool = False,
) -> list[Path]:
    """``cpgtool simulate``: one run, or the two runs of a ``[comparison]`` schedule, written
    together into ``out`` (staged, then moved into place: see
    :func:`cpgtool.files.output_paths.staged_folder`). A run estimated longer than
    :data:`~cpgtool.runs.schedule.CONFIRM_SECONDS` needs ``confirmed`` (``--yes``)."""
    out = check_output_folder(out, "simulate")
    schedule = Schedule.load(schedule_path)
    settings = schedule.comparison
    schedule.check_cost(confirmed)
    if settings is not None:
        comp = run_comparison(schedule, settings, progress)
        if progress:
            progress(comp.table().to_string(index=False))
        with staged_folder(out, "simulate") as stage:
            paths = write_comparison(comp, stage)
        return moved(paths, stage, out)
    result = simulate(schedule, progress)
    if progress:
        progress(result.summary().to_string(index=False))
    with staged_folder(out, "simulate") as stage:
        paths = result.write(stage)
    return moved(paths, stage, out)
