"""``cpgtool reproduce``: every result of the paper into one folder.

For each experiment of ``experiments/``: validate its library against its schedule, simulate,
and report. With ``rebuild=True`` the libraries are first rebuilt from their recipes (about a
minute for the biped); by default the committed libraries are used.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from cpgtool.core.atomic_files import write_text
from cpgtool.reports.report import report
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.simulate_file import simulate_file
from cpgtool.runs.validate import validate

PROJECT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ("iiwa_rehab", "biped_walk", "biped_as_vs_aos")
RECIPES = {"iiwa": "iiwa", "biped": "biped"}


def reproduce(out: str | Path, *, rebuild: bool = False, experiments_dir: Path | None = None,
              progress: Callable[[str], None] = print) -> list[Path]:
    out = Path(out)
    exp_dir = experiments_dir or PROJECT / "experiments"
    paths: list[Path] = []
    if rebuild:
        from cpgtool.library.build import build_library_file

        for name in RECIPES.values():
            progress(f"building libraries/{name}.h5")
            build_library_file(PROJECT / "libraries" / f"{name}.toml",
                               PROJECT / "libraries" / f"{name}.h5", progress)
    for name in EXPERIMENTS:
        schedule_path = exp_dir / f"{name}.toml"
        run_dir = out / name
        progress(f"[{name}] validating")
        sched = Schedule.load(schedule_path)
        check = validate(sched.library, sched)
        run_dir.mkdir(parents=True, exist_ok=True)
        write_text(run_dir / "validation.txt", check.text() + "\n")
        paths.append(run_dir / "validation.txt")
        progress(f"[{name}] simulating")
        paths += simulate_file(schedule_path, run_dir, progress)
        progress(f"[{name}] reporting")
        paths += report(run_dir, run_dir, progress)
    return paths
