"""``cpgtool report``: the figures and CSV tables of a simulated run."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from cpgtool.core.tables import write_table
from cpgtool.figures.condition16 import condition16_figure
from cpgtool.runs.simulation import SimulationResult, load_result


def scheduled_periods(result: SimulationResult) -> dict[str, set]:
    periods: dict[str, set] = {}
    for seg in result.trajectory.segments:
        periods.setdefault(seg.motion.name, set()).add(seg.played_period)
    return periods


def report_result(result: SimulationResult, out: str | Path,
                  progress: Callable[[str], None] = print) -> list[Path]:
    """Figures (PNG and PDF) and tables for a run, chosen by the library's robot."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lib = result.schedule.library
    paths = [write_table(result.summary(), out / "summary.csv")]
    progress("figure: condition (16) region")
    paths += condition16_figure(lib, out / "fig03_condition16", scheduled_periods(result))
    if lib.robot == "iiwa14":
        from cpgtool.figures.iiwa import flange_figure, joints_figure

        progress("figure 7: joints")
        paths += joints_figure(result, out / "fig07_joints")
        progress("figure 8: flange path")
        paths += flange_figure(result, out / "fig08_flange_path")
    elif lib.robot == "biped7":
        from cpgtool.figures.biped import biped_figures

        paths += biped_figures(result, out, progress)
    return paths


def report(run_dir: str | Path, out: str | Path | None = None,
           progress: Callable[[str], None] = print) -> list[Path]:
    """The report of a written run (``cpgtool simulate --out run_dir``)."""
    run_dir = Path(run_dir)
    if (run_dir / "comparison.csv").is_file():
        return report_comparison(run_dir, out or run_dir, progress)
    return report_result(load_result(run_dir), out or run_dir, progress)


def report_comparison(run_dir: Path, out: str | Path, progress) -> list[Path]:
    """Fig. 16 and its table from the AOS and AS runs of a comparison folder."""
    from cpgtool.figures.comparison import as_aos_figure
    from cpgtool.runs.comparison import Comparison, ComparisonSettings, torque_norm

    runs = {name: load_result(run_dir / name) for name in ("AOS", "AS")}
    sched = runs["AOS"].schedule
    settings = ComparisonSettings.from_table(sched.comparison or {}, sched.path)
    scale = float(runs["AS"].schedule.gains.B[0] / sched.gains.B[0])
    comp = Comparison(settings, runs, {n: torque_norm(r) for n, r in runs.items()}, scale)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    progress("figure 16: AS against AOS")
    paths = as_aos_figure(comp, out / "fig16_as_vs_aos")
    paths.append(write_table(comp.table(), out / "comparison.csv"))
    return paths
