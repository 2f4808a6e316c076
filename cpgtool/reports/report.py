"""``cpgtool report``: the figures and CSV tables of a simulated run."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from cpgtool.figures.arm import joints_figure, task_frame_figure
from cpgtool.figures.condition16 import condition16_figure
from cpgtool.files.output_paths import check_output_folder, moved, staged_folder
from cpgtool.files.tables import write_table
from cpgtool.library.robot_kinds import kind_hook
from cpgtool.runs.simulation import SimulationResult, load_result


def scheduled_periods(result: SimulationResult) -> dict[str, set]:
    periods: dict[str, set] = {}
    for seg in result.trajectory.segments:
        periods.setdefault(seg.motion.name, set()).add(seg.played_period)
    return periods


def report_result(
    result: SimulationResult, out: str | Path, progress: Callable[[str], None] = print
) -> list[Path]:
    """Figures (PNG and PDF) and tables for a run: the summary, the condition (16) region,
    and the figure set of the kind of library (its builder's metadata; joints against time for
    any other library)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lib = result.schedule.library
    paths = [write_table(result.summary(), out / "summary.csv")]
    progress("figure: condition (16) region")
    paths += condition16_figure(lib, out / "fig03_condition16", scheduled_periods(result))
    return paths + figure_set(lib.kind)(result, out, progress)


def joint_figures(result: SimulationResult, out: Path, progress) -> list[Path]:
    """Any library: joint positions and speeds against time, with the limits."""
    progress("figure 7: joints")
    return joints_figure(result, out / "fig07_joints")


def arm_task_figures(result: SimulationResult, out: Path, progress) -> list[Path]:
    """A library of task-space paths of an arm frame: joints, and the frame's path."""
    frame = result.schedule.library.metadata["frame"]
    paths = joint_figures(result, out, progress)
    progress(f"figure 8: {frame} path")
    return paths + task_frame_figure(result, out / "fig08_flange_path", frame)


def figure_set(kind: str) -> Callable[[SimulationResult, Path, Callable], list[Path]]:
    """The figure set of a kind of library (:attr:`MotionLibrary.kind`): a robot kind's own
    (its ``figures`` hook: the biped's Figs. 13-16), an arm's task figures, or the joints."""
    own = kind_hook(kind, "figures")
    if own is not None:
        return own
    return arm_task_figures if kind == "arm" else joint_figures


def report(
    run_dir: str | Path, out: str | Path | None = None, progress: Callable[[str], None] = print
) -> list[Path]:
    """The report of a written run (``cpgtool simulate --out run_dir``)."""
    run_dir = Path(run_dir)
    out = check_output_folder(out or run_dir)
    if (run_dir / "comparison.csv").is_file():
        make = report_comparison(run_dir)
    else:
        result = load_result(run_dir)

        def make(folder, progress):
            return report_result(result, folder, progress)

    with staged_folder(out, "report", replace="own") as stage:
        paths = make(stage, progress)
    return moved(paths, stage, out)


def report_comparison(run_dir: Path) -> Callable[[Path, Callable[[str], None]], list[Path]]:
    """Read the AOS and AS runs of a comparison folder; return the writer of Fig. 16 and its
    table into a folder."""
    from cpgtool.figures.comparison import as_aos_figure
    from cpgtool.runs.comparison import Comparison, torque_norm
    from cpgtool.runs.comparison_settings import ComparisonSettings

    runs = {name: load_result(run_dir / name) for name in ("AOS", "AS")}
    sched = runs["AOS"].schedule
    settings = sched.comparison or ComparisonSettings()
    scale = float(runs["AS"].schedule.gains.B[0] / sched.gains.B[0])
    comp = Comparison(settings, runs, {n: torque_norm(r) for n, r in runs.items()}, scale)

    def write(out: Path, progress: Callable[[str], None]) -> list[Path]:
        progress("figure 16: AS against AOS")
        paths = as_aos_figure(comp, out / "fig16_as_vs_aos")
        paths.append(write_table(comp.table(), out / "comparison.csv"))
        return paths

    return write
