"""``cpgtool reproduce``: every result of the paper into one folder.

For each experiment shipped in the package (``cpgtool/data/experiments``, the top-level
``experiments/`` of a source checkout): validate its library against its schedule, simulate,
and report. By default the shipped libraries are played. With ``rebuild=True`` the libraries
are first rebuilt from their shipped recipes into ``OUT/libraries`` (about a minute for the
biped) and the experiments, copied to ``OUT/experiments``, play those: nothing inside the
installed package is written.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from importlib import resources
from pathlib import Path

from cpgtool.core.atomic_files import write_text
from cpgtool.core.output_paths import check_output_folder
from cpgtool.figures.switching import switching_figure
from cpgtool.reports.report import report
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.simulate_file import simulate_file
from cpgtool.runs.simulation import load_result
from cpgtool.runs.validate import validate

EXPERIMENTS = ("iiwa_rehab", "iiwa_rehab_instant", "biped_walk", "biped_walk_instant",
               "biped_as_vs_aos")
RECIPES = ("iiwa", "biped")


def shipped_data(folder: str) -> Path:
    """A folder of the package's shipped data: ``"experiments"`` or ``"libraries"``."""
    return Path(str(resources.files("cpgtool") / "data" / folder))


def reproduce(out: str | Path, *, rebuild: bool = False, experiments_dir: Path | None = None,
              progress: Callable[[str], None] = print) -> list[Path]:
    out = check_output_folder(out)
    exp_dir = Path(experiments_dir) if experiments_dir else shipped_data("experiments")
    paths: list[Path] = []
    if rebuild:
        from cpgtool.library.build import build_library_file

        recipes = shipped_data("libraries")
        for name in RECIPES:
            progress(f"building {out / 'libraries' / f'{name}.h5'}")
            shutil.copyfile(recipes / f"{name}.toml", _writable(out / "libraries",
                                                                f"{name}.toml"))
            build_library_file(out / "libraries" / f"{name}.toml",
                               out / "libraries" / f"{name}.h5", progress)
            paths.append(out / "libraries" / f"{name}.h5")
        for name in EXPERIMENTS:
            shutil.copyfile(exp_dir / f"{name}.toml", _writable(out / "experiments",
                                                                f"{name}.toml"))
        exp_dir = out / "experiments"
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
    for smooth, segment in SWITCHING_FIGURES:
        progress(f"[{smooth}] switching figure: instantaneous and blended")
        a, b = load_result(out / f"{smooth}_instant"), load_result(out / smooth)
        walking = b.schedule.library.metadata.get("builder") == "biped_gaits"
        paths += switching_figure(a, b, segment, out / smooth / "fig_switching", walking)
    return paths


#: (smooth run, segment of it): the switch shown instantaneous and blended side by side (the
#: run and its ``_instant`` twin), the one with the largest acceleration step (into
#: walk_L50_T2 at 37 s for the biped: from standing in the smooth run).
SWITCHING_FIGURES = (("iiwa_rehab", 3), ("biped_walk", 6))


def _writable(folder: Path, name: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    return folder / name
