"""``cpgtool closed-loop``: a written run driven through the physics plant, with its tables,
figures and the one-line verdict."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from cpgtool.closed_loop.result import ClosedLoopResult
from cpgtool.closed_loop.run import closed_loop, prepare, switch_survival
from cpgtool.figures.closed_loop import closed_loop_figures
from cpgtool.files.output_paths import check_output_folder, moved, staged_folder
from cpgtool.files.tables import write_table


def closed_loop_report(
    run_dir: str | Path,
    out: str | Path | None = None,
    *,
    engine: str | None = None,
    switches: bool = True,
    cpg: str | None = None,
    progress: Callable[[str], None] = print,
) -> tuple[ClosedLoopResult, list[Path]]:
    """Simulate the run in ``run_dir`` in closed loop and write, into ``out`` (default: the
    run folder), closed_loop.csv, closed_loop_summary.csv, closed_loop.json, the figures and,
    with ``switches``, closed_loop_switches.csv (each switch on its own, starting on the
    reference 1 s before it). ``cpg`` overrides the schedule's ``[plant] cpg``."""
    run_dir = Path(run_dir)
    out = check_output_folder(out or run_dir)
    prepared = prepare(run_dir, engine, cpg=cpg)
    result = closed_loop(run_dir, progress=progress, prepared=prepared)
    table = switch_survival(run_dir, progress=progress, prepared=prepared) if switches else None
    progress("figures: closed loop")
    with staged_folder(out, "closed-loop", replace="own") as stage:  # together, or none
        paths = result.write(stage)
        if table is not None:
            paths.append(write_table(table, stage / "closed_loop_switches.csv"))
        paths += closed_loop_figures(result, stage)
    return result, moved(paths, stage, out)
