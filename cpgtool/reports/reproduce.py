"""``cpgtool reproduce``: every result of the paper into one folder.

For each experiment shipped in the package (``cpgtool/data/experiments``, the top-level
``experiments/`` of a source checkout): validate its library against its schedule, simulate,
and report; then drive the Table II and Table IV runs through the physics plant (MuJoCo) in
closed loop (``CLOSED_LOOP_RUNS``) and compare them in ``closed_loop_comparison.csv``. By
default the shipped libraries are played. With ``rebuild=True`` the libraries are first rebuilt
from their shipped recipes into ``OUT/libraries`` (about a minute for the biped) and the
experiments, copied to ``OUT/experiments``, play those: nothing inside the installed package is
written.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from importlib import resources
from pathlib import Path

import pandas as pd

from cpgtool.figures.switching import switching_figure
from cpgtool.files.atomic_files import write_text
from cpgtool.files.output_paths import claim_folder
from cpgtool.files.tables import write_table
from cpgtool.library.robot_kinds import kind_hook
from cpgtool.reports.closed_loop_report import closed_loop_report
from cpgtool.reports.report import report
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.simulate_file import simulate_file
from cpgtool.runs.simulation import load_result
from cpgtool.runs.validate import validate

EXPERIMENTS = (
    "iiwa_rehab",
    "iiwa_rehab_instant",
    "biped_walk",
    "biped_walk_instant",
    "biped_as_vs_aos",
)
RECIPES = ("iiwa", "biped")


def shipped_data(folder: str) -> Path:
    """A folder of the package's shipped data: ``"experiments"`` or ``"libraries"``."""
    return Path(str(resources.files("cpgtool") / "data" / folder))


def reproduce(
    out: str | Path,
    *,
    rebuild: bool = False,
    experiments_dir: Path | None = None,
    closed_loop: bool = True,
    progress: Callable[[str], None] = print,
) -> list[Path]:
    out = claim_folder(out, "reproduce")
    exp_dir = Path(experiments_dir) if experiments_dir else shipped_data("experiments")
    paths: list[Path] = []
    if rebuild:
        from cpgtool.library.build import build_library_file

        recipes = shipped_data("libraries")
        for name in RECIPES:
            progress(f"building {out / 'libraries' / f'{name}.h5'}")
            shutil.copyfile(recipes / f"{name}.toml", _writable(out / "libraries", f"{name}.toml"))
            build_library_file(
                out / "libraries" / f"{name}.toml", out / "libraries" / f"{name}.h5", progress
            )
            paths.append(out / "libraries" / f"{name}.h5")
        for name in EXPERIMENTS:
            shutil.copyfile(
                exp_dir / f"{name}.toml", _writable(out / "experiments", f"{name}.toml")
            )
        exp_dir = out / "experiments"
    for name in EXPERIMENTS:
        schedule_path = exp_dir / f"{name}.toml"
        run_dir = out / name
        progress(f"[{name}] validating")
        sched = Schedule.load(schedule_path)
        check = validate(sched.library, sched, progress)
        progress(f"[{name}] simulating")
        paths += simulate_file(schedule_path, run_dir, progress)
        write_text(run_dir / "validation.txt", check.text() + "\n")  # beside the new run
        paths.append(run_dir / "validation.txt")
        progress(f"[{name}] reporting")
        paths += report(run_dir, run_dir, progress)
    for smooth, segment in SWITCHING_FIGURES:
        progress(f"[{smooth}] switching figure: instantaneous and smooth")
        a, b = load_result(out / f"{smooth}_instant"), load_result(out / smooth)
        panels = kind_hook(b.schedule.library.kind, "switching_panels")
        paths += switching_figure(a, b, segment, out / smooth / "fig_switching", panels)
    if closed_loop:
        rows = []
        for name in CLOSED_LOOP_RUNS:
            progress(f"[{name}] closed loop in MuJoCo")
            result, written = closed_loop_report(out / name, progress=progress)
            paths += written
            progress(result.verdict)
            rows.append(closed_loop_row(name, result, out / name))
        paths.append(write_table(pd.DataFrame(rows), out / "closed_loop_comparison.csv"))
    return paths


#: The runs driven through the physics plant: Table II (the paper's instantaneous switches
#: and the smooth schedule) and Table IV (smooth, and the paper's instantaneous switches).
CLOSED_LOOP_RUNS = ("iiwa_rehab_instant", "iiwa_rehab", "biped_walk", "biped_walk_instant")


def closed_loop_row(name: str, result, run_dir: Path) -> dict:
    """One line of closed_loop_comparison.csv: the verdict and its numbers."""
    h = result.headline
    row = {
        "run": name,
        "holds": result.holds,
        "failure": h.get("failure") or "",
        "failure_time_s": result.rollout.failure_time,
        "max_joint_error_rad": h["max_joint_error_rad"],
        "saturated_samples": h["saturated_samples"],
        "peak_torque_ratio": max(h["peak_torque_ratio"].values()),
        "peak_torque_Nm": max(h["peak_torque_Nm"].values()),
    }
    for key in (
        "max_flange_error_mm",
        "cop_inside_fraction",
        "min_cop_margin_cm",
        "max_slip_per_step_mm",
        "walked_m",
        "reference_walked_m",
        "distance_error",
    ):
        row[key] = h.get(key, float("nan"))
    switches = run_dir / "closed_loop_switches.csv"
    if switches.is_file():
        table = pd.read_csv(switches)
        row["switches_survived"] = f"{int(table['survived'].sum())}/{len(table)}"
    return row


#: (smooth run, segment of it): the switch shown instantaneous and smooth side by side (the
#: run and its ``_instant`` twin), the one with the largest acceleration step (for the biped
#: the change into walk_L50_T2 at 37 s: a transition step in the smooth run).
SWITCHING_FIGURES = (("iiwa_rehab", 3), ("biped_walk", 5))


def _writable(folder: Path, name: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    return folder / name
