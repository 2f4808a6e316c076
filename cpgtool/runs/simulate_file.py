"""``cpgtool simulate``: a schedule file to a written run folder, or to the two runs of a
``[comparison]`` schedule."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from cpgtool.runs.comparison import ComparisonSettings, run_comparison, write_comparison
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.simulation import simulate


def simulate_file(schedule_path: str | Path, out: str | Path,
                  progress: Callable[[str], None] | None = None) -> list[Path]:
    """``cpgtool simulate``: one run, or the two runs of a ``[comparison]`` schedule."""
    schedule = Schedule.load(schedule_path)
    out = Path(out)
    if schedule.comparison is not None:
        settings = ComparisonSettings.from_table(schedule.comparison, schedule.path)
        comp = run_comparison(schedule, settings, progress)
        if progress:
            progress(comp.table().to_string(index=False))
        return write_comparison(comp, out)
    result = simulate(schedule, progress)
    if progress:
        progress(result.summary().to_string(index=False))
    return result.write(out)
