"""The ``cpgtool`` command line: a thin layer over the library functions."""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Annotated

import typer

from cpgtool.core.errors import CpgtoolError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Bounded-output programmable CPG: libraries, validation, simulation.")


@app.callback()
def root() -> None:
    """cpgtool: integrated programmable CPG with bounded output (Pasandi et al.)."""


def user_errors(fn):
    """Turn a CpgtoolError into one line on stderr and exit status 1 (no traceback)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except CpgtoolError as err:
            typer.echo(f"error: {err.one_line()}", err=True)
            raise typer.Exit(getattr(err, "exit_code", 1)) from None

    return wrapper


@app.command()
@user_errors
def demo(out: Annotated[Path, typer.Option(help="output folder")] = Path("results/demo")):
    """Run the two-joint demonstration and write its figure (PNG and PDF)."""
    from cpgtool.reports.demo import demo_figure, run_demo

    traj = run_demo()
    paths = demo_figure(traj, out / "demo")
    typer.echo(f"closest approach to a bound: {traj.bound_distance.min():.3e} rad; "
               f"peak |ydot|/limit: {(abs(traj.ydot) / traj.limits.velocity).max():.4f}")
    for p in paths:
        typer.echo(f"wrote {p}")


@app.command("build-library")
@user_errors
def build_library_cmd(
    recipe: Annotated[Path, typer.Argument(help="recipe TOML, e.g. libraries/iiwa.toml")],
    out: Annotated[Path, typer.Option(help="library HDF5 to write")],
):
    """Compute a motion library from a recipe into an HDF5 file (written atomically)."""
    import time

    from cpgtool.library.build import build_library_file

    t0 = time.perf_counter()
    lib = build_library_file(recipe, out, progress=lambda m: typer.echo(m, err=True))
    typer.echo(f"wrote {out}: {len(lib)} motions ({', '.join(lib.names)}) in "
               f"{time.perf_counter() - t0:.1f} s")


@app.command()
def validate(
    library: Annotated[Path, typer.Argument(help="motion library (HDF5)")],
    schedule: Annotated[Path | None, typer.Option(help="schedule TOML to check too")] = None,
    csv: Annotated[Path | None, typer.Option(help="also write the table as CSV")] = None,
):
    """Check a library (and a schedule): bounds, speeds, condition (16), A3.2.

    Exit status 0 when every check holds, 1 when one fails, 2 on unreadable input."""
    from cpgtool.library.store import MotionLibrary
    from cpgtool.runs.schedule import Schedule
    from cpgtool.runs.validate import validate as run_validation

    try:
        lib = MotionLibrary.load(library)
        sched = Schedule.load(schedule, library=lib) if schedule else None
    except CpgtoolError as err:
        typer.echo(f"error: {err.one_line()}", err=True)
        raise typer.Exit(2) from None
    report = run_validation(lib, sched)
    typer.echo(report.text())
    if csv:
        from cpgtool.core.tables import write_table

        write_table(report.motions, csv)
    raise typer.Exit(0 if report.ok else 1)


@app.command()
@user_errors
def simulate(
    schedule: Annotated[Path, typer.Option(help="schedule TOML")],
    out: Annotated[Path, typer.Option(help="output folder")],
):
    """Run the CPG through a schedule: trajectory.csv, summary.csv, run.h5, provenance.json."""
    from cpgtool.runs.simulate_file import simulate_file

    for p in simulate_file(schedule, out, progress=lambda m: typer.echo(m, err=True)):
        typer.echo(f"wrote {p}")


@app.command("report")
@user_errors
def report_cmd(
    run: Annotated[Path, typer.Argument(help="a run folder written by cpgtool simulate")],
    out: Annotated[Path | None, typer.Option(help="where to write (default: the run)")] = None,
):
    """Figures (PNG and PDF) and CSV tables of a run."""
    from cpgtool.reports.report import report

    for p in report(run, out, progress=lambda m: typer.echo(m, err=True)):
        typer.echo(f"wrote {p}")


@app.command()
@user_errors
def reproduce(
    out: Annotated[Path, typer.Option(help="output folder")] = Path("results"),
    rebuild: Annotated[bool, typer.Option(help="rebuild the libraries first")] = False,
):
    """Every result of the paper (validation, runs, figures, tables) into one folder."""
    from cpgtool.reports.reproduce import reproduce as run_all

    paths = run_all(out, rebuild=rebuild, progress=lambda m: typer.echo(m, err=True))
    typer.echo(f"wrote {len(paths)} files under {out}")


@app.command()
@user_errors
def sweep(
    schedule: Annotated[Path, typer.Option(help="schedule TOML")],
    grid: Annotated[Path, typer.Option(help="grid TOML (gains, gamma, p, periods, states)")],
    out: Annotated[Path, typer.Option(help="output folder (resumes what is there)")],
    scheduler: Annotated[str | None, typer.Option(help="Dask scheduler address")] = None,
    workers: Annotated[int | None, typer.Option(help="local processes (default: cores)")] = None,
):
    """Run a parameter sweep of a schedule: runs.parquet, runs.csv and summary figures."""
    from cpgtool.reports.sweep_report import sweep_report

    table = sweep_report(schedule, grid, out, scheduler=scheduler, workers=workers,
                      progress=lambda m: typer.echo(m, err=True))
    typer.echo(f"wrote {out / 'runs.parquet'} and {out / 'runs.csv'}: {len(table)} runs")


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        sys.exit(130)
