"""``cpgtool robustness``: the perturbation cases of a written run's closed loop, their table,
the push ladder and the figure, written together."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from cpgtool.closed_loop.robustness import JOURNAL, robustness
from cpgtool.closed_loop.run import prepare
from cpgtool.figures.robustness import robustness_figure
from cpgtool.files.atomic_files import write_text
from cpgtool.files.output_paths import check_output_folder, claim_folder, moved, staged_folder
from cpgtool.files.tables import write_table
from cpgtool.library.store import canonical_json, software_versions


def robustness_report(
    run_dir: str | Path,
    out: str | Path | None = None,
    *,
    ladder: bool = True,
    workers: int = 1,
    scheduler: str | None = None,
    cpg: str | None = None,
    progress: Callable[[str], None] = print,
) -> tuple[tuple[pd.DataFrame, pd.DataFrame | None], list[Path]]:
    """Run the cases (resuming those finished in ``out``'s journal) and write robustness.csv,
    robustness_pushes.csv (walkers, with ``ladder``), robustness.json and fig_robustness into
    ``out`` (default: the run folder)."""
    run_dir = Path(run_dir)
    out = check_output_folder(out or run_dir)
    prepared = prepare(run_dir, cpg=cpg)  # a bad run is refused before anything is written
    setup = prepared[1]
    created = not os.path.lexists(out)
    claim_folder(out, "robustness")  # marked as cpgtool's: its journal may wait there
    try:
        cases, pushes = robustness(
            run_dir,
            out,
            ladder=ladder,
            workers=workers,
            scheduler=scheduler,
            progress=progress,
            prepared=prepared,
        )
    except BaseException:
        journal = out / JOURNAL
        if created and not (journal.is_file() and journal.stat().st_size):
            shutil.rmtree(out, ignore_errors=True)  # nothing to resume: no folder stays
        raise
    record = {
        "software": software_versions(),
        "inputs_sha256": setup.result.schedule.input_hashes(),
        "plant": setup.settings.to_dict(),
        "cases_held": int(cases["holds"].sum()),
        "cases": len(cases),
        **({"largest_pushes": pushes.to_dict("records")} if pushes is not None else {}),
    }
    with staged_folder(out, "robustness", replace="own") as stage:
        paths = [write_table(cases, stage / "robustness.csv")]
        if pushes is not None:
            paths.append(write_table(pushes, stage / "robustness_pushes.csv"))
        write_text(
            stage / "robustness.json",
            json.dumps(json.loads(canonical_json(record)), indent=2, sort_keys=True) + "\n",
        )
        paths.append(stage / "robustness.json")
        paths += robustness_figure(cases, pushes, stage, setup.settings.min_cop_inside)
    (Path(out) / JOURNAL).unlink(missing_ok=True)
    return (cases, pushes), moved(paths, stage, out)
