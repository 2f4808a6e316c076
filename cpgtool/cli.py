"""The ``cpgtool`` command line: a thin layer over the library functions.

Exit status, for every command: 0 done; 1 a check failed (``validate``, ``closed-loop``); 2
bad input (one line ``error: FILE: FIELD: message`` on stderr, nothing written); 3 an internal
error (a bug: one line, the traceback with ``CPGTOOL_DEBUG=1``); 130 interrupted (Ctrl-C,
nothing half-written).
"""

from __future__ import annotations

import contextvars
import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated

import typer
from typer.exceptions import TyperException

from cpgtool.core.errors import CpgtoolError, one_line, printable
from cpgtool.core.version import __version__

EXIT_OK, EXIT_CHECK_FAILED, EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

app = typer.Typer(
    add_completion=True,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
    help="Bounded-output programmable CPG: libraries, validation, simulation.",
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"cpgtool {__version__}")
        raise typer.Exit(EXIT_OK)


@app.callback()
def root(
    ctx: typer.Context,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress messages")] = False,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="write into an existing folder cpgtool did not make (never a system folder)",
        ),
    ] = False,
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="print the version and exit"
        ),
    ] = False,
) -> None:
    """cpgtool: integrated programmable CPG with bounded output (Pasandi et al.).

    Example: cpgtool simulate --schedule experiments/iiwa_rehab.toml --out results/iiwa"""
    ctx.obj = {"quiet": quiet, "interrupted": _INTERRUPTED.get(None)}
    if force:  # for this command only: run() runs it in a copied context
        from cpgtool.files.output_paths import forced_outputs

        ctx.with_resource(forced_outputs())


def _progress(ctx: typer.Context) -> Callable[[str], None]:
    """The progress callback handed to the library: prints (unless ``--quiet``) and is where a
    Ctrl-C that native code swallowed (IPOPT inside CasADi) stops the command: libraries call
    it between solves and batches."""
    from cpgtool.engine.compiled import compile_progress

    quiet = (ctx.obj or {}).get("quiet")
    interrupted = (ctx.obj or {}).get("interrupted")
    console = None
    if not quiet and sys.stderr.isatty():
        from rich.console import Console

        console = Console(stderr=True, highlight=False)

    def check() -> None:
        if interrupted is not None and interrupted.is_set():
            raise KeyboardInterrupt

    def progress(message: str) -> None:
        check()
        if quiet:
            return
        message = "\n".join(printable(line) for line in str(message).split("\n"))
        if console is None:  # a log or a pipe: plain lines
            typer.echo(message, err=True)
        else:  # a terminal: steps bold, solver detail dim
            style = (
                "bold"
                if message.startswith("[")
                else ("dim" if message.startswith("    ") else None)
            )
            console.print(message, style=style, markup=False)

    progress.check = check  # type: ignore[attr-defined]  # polled by solvers between reports
    compile_progress.set(progress)  # run() runs each command in a copied context
    return progress


def _say(ctx: typer.Context, message: str) -> None:
    """A line of standard output (``wrote PATH``, a verdict): its paths and names printed
    escaped, as in errors, so a control character in a name cannot reach the terminal."""
    if not (ctx.obj or {}).get("quiet"):
        typer.echo("\n".join(printable(line) for line in message.split("\n")))


@app.command()
def demo(
    ctx: typer.Context,
    out: Annotated[Path, typer.Option(help="output folder")] = Path("results/demo"),
):
    """Run the two-joint demonstration and write its figure (PNG and PDF).

    Example: cpgtool demo --out results/demo"""
    from cpgtool.files.output_paths import check_output_folder, moved, staged_folder
    from cpgtool.reports.demo import demo_figure, run_demo

    check_output_folder(out, "demo")
    traj = run_demo()
    with staged_folder(out, "demo") as stage:
        paths = moved(demo_figure(traj, stage / "demo"), stage, out)
    _say(
        ctx,
        f"closest approach to a bound: {traj.bound_distance.min():.3e} rad; "
        f"peak |ydot|/limit: {(abs(traj.ydot) / traj.limits.velocity).max():.4f}",
    )
    for p in paths:
        _say(ctx, f"wrote {p}")


@app.command("build-library")
def build_library_cmd(
    ctx: typer.Context,
    recipe: Annotated[Path, typer.Argument(help="recipe TOML, e.g. libraries/iiwa.toml")],
    out: Annotated[Path, typer.Option(help="library HDF5 to write")],
    limits: Annotated[
        Path | None,
        typer.Option(
            help="a ros2_control joint_limits.yaml (arm recipes; over the recipe's limits_file)"
        ),
    ] = None,
):
    """Compute a motion library from a recipe into an HDF5 file (written atomically).

    Example: cpgtool build-library libraries/iiwa.toml --out iiwa.h5"""
    import time

    from cpgtool.library.build import build_library_file

    t0 = time.perf_counter()
    lib = build_library_file(recipe, out, progress=_progress(ctx), limits=limits)
    _say(
        ctx,
        f"wrote {out}: {len(lib)} motions ({', '.join(lib.names)}) in "
        f"{time.perf_counter() - t0:.1f} s",
    )


@app.command()
def validate(
    ctx: typer.Context,
    library: Annotated[Path, typer.Argument(help="motion library (HDF5)")],
    schedule: Annotated[Path | None, typer.Option(help="schedule TOML to check too")] = None,
    csv: Annotated[Path | None, typer.Option(help="also write the table as CSV")] = None,
):
    """Check a library (and a schedule): bounds, speeds, condition (16), A3.2, and that the
    stored preview samples match the coefficients.

    Exit status 0 when every check holds, 1 when one fails, 2 on unreadable input.
    Example: cpgtool validate libraries/iiwa.h5 --schedule experiments/iiwa_rehab.toml"""
    from cpgtool.files.output_paths import check_output_file
    from cpgtool.library.store import MotionLibrary
    from cpgtool.runs.schedule import Schedule
    from cpgtool.runs.validate import validate as run_validation

    if csv:
        check_output_file(csv)
    lib = MotionLibrary.load(library, check_previews=True)
    sched = Schedule.load(schedule, library=lib) if schedule else None
    report = run_validation(lib, sched, progress=_progress(ctx))
    typer.echo(report.text())
    if csv:
        from cpgtool.files.tables import write_table

        _say(ctx, f"wrote {write_table(report.motions, csv)}")
    raise typer.Exit(EXIT_OK if report.ok else EXIT_CHECK_FAILED)


@app.command()
def simulate(
    ctx: typer.Context,
    schedule: Annotated[Path, typer.Option(help="schedule TOML")],
    out: Annotated[Path, typer.Option(help="output folder")],
    yes: Annotated[
        bool, typer.Option("--yes", help="run a schedule estimated to take more than 10 minutes")
    ] = False,
):
    """Run the CPG through a schedule: trajectory.csv, summary.csv, run.h5, provenance.json.

    Example: cpgtool simulate --schedule experiments/iiwa_rehab.toml --out results/iiwa"""
    from cpgtool.runs.simulate_file import simulate_file

    for p in simulate_file(schedule, out, progress=_progress(ctx), confirmed=yes):
        _say(ctx, f"wrote {p}")


@app.command("report")
def report_cmd(
    ctx: typer.Context,
    run: Annotated[Path, typer.Argument(help="a run folder written by cpgtool simulate")],
    out: Annotated[Path | None, typer.Option(help="where to write (default: the run)")] = None,
):
    """Figures (PNG and PDF) and CSV tables of a run.

    Example: cpgtool report results/iiwa"""
    from cpgtool.reports.report import report

    for p in report(run, out, progress=_progress(ctx)):
        _say(ctx, f"wrote {p}")


@app.command("closed-loop")
def closed_loop_cmd(
    ctx: typer.Context,
    run: Annotated[Path, typer.Argument(help="a run folder written by cpgtool simulate")],
    plant: Annotated[str, typer.Option(help="physics engine of the plant")] = "mujoco",
    out: Annotated[Path | None, typer.Option(help="where to write (default: the run)")] = None,
    switches: Annotated[bool, typer.Option(help="also each switch on its own")] = True,
    cpg: Annotated[
        str | None,
        typer.Option(help="walkers: planned (the written run) or online (the CPG in the loop)"),
    ] = None,
):
    """Drive the run's robot with its CPG output in a physics simulation (the robot's URDF in
    MuJoCo, the [plant] table of the schedule): closed_loop.csv, closed_loop_summary.csv,
    closed_loop_switches.csv, closed_loop.json and figures, then the verdict.

    Exit status 0 when the robot executes the run (closed loop: holds), 1 when it does not.
    Example: cpgtool closed-loop results/biped_walk"""
    from cpgtool.reports.closed_loop_report import closed_loop_report

    result, paths = closed_loop_report(
        run, out, engine=plant, switches=switches, cpg=cpg, progress=_progress(ctx)
    )
    for p in paths:
        _say(ctx, f"wrote {p}")
    typer.echo(result.verdict)
    raise typer.Exit(EXIT_OK if result.holds else EXIT_CHECK_FAILED)


@app.command("robustness")
def robustness_cmd(
    ctx: typer.Context,
    run: Annotated[Path, typer.Argument(help="a run folder written by cpgtool simulate")],
    out: Annotated[Path | None, typer.Option(help="where to write (default: the run)")] = None,
    ladder: Annotated[bool, typer.Option(help="walkers: the push ladder per gait")] = True,
    workers: Annotated[int, typer.Option(help="local worker processes")] = 1,
    scheduler: Annotated[
        str | None, typer.Option(help="a Dask scheduler's address, instead of local workers")
    ] = None,
    cpg: Annotated[
        str | None,
        typer.Option(help="walkers: planned (the written run) or online (the CPG in the loop)"),
    ] = None,
):
    """The closed loop of a run under the documented perturbations (delay, masses per link
    group, joint noise, friction, payload, pushes at mid single support): robustness.csv,
    robustness_pushes.csv (the largest push survived per gait and direction),
    robustness.json and fig_robustness. Resumes an interrupted run of the same cases.

    Exit status 0 when every case holds, 1 when one does not.
    Example: cpgtool robustness results/biped_walk --workers 2"""
    from cpgtool.reports.robustness_report import robustness_report
    from cpgtool.runs.sweep_plan import check_scheduler, check_workers

    workers = check_workers(workers)
    if scheduler is not None:
        check_scheduler(scheduler)
    (cases, pushes), paths = robustness_report(
        run,
        out,
        ladder=ladder,
        workers=workers,
        scheduler=scheduler,
        cpg=cpg,
        progress=_progress(ctx),
    )
    for p in paths:
        _say(ctx, f"wrote {p}")
    held = int(cases["holds"].sum())
    line = f"robustness: {held} of {len(cases)} cases hold"
    if pushes is not None:
        line += "; largest push survived: " + ", ".join(
            f"{r.gait} at {r.push_time_s:g} s {r.direction} {r.largest_survived_N_s:g} N s"
            for r in pushes.itertuples()
        )
    typer.echo(line)
    raise typer.Exit(EXIT_OK if held == len(cases) else EXIT_CHECK_FAILED)


export_app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode=None,
    help="Export a run or a library for a robot's controller.",
)
app.add_typer(export_app, name="export")


@export_app.command("ros2")
def export_ros2_cmd(
    ctx: typer.Context,
    run: Annotated[Path, typer.Argument(help="a run folder written by cpgtool simulate")],
    out: Annotated[Path, typer.Option(help="the YAML file to write")],
    chunk: Annotated[
        float | None, typer.Option(help="split into messages of this many seconds for streaming")
    ] = None,
):
    """A run as trajectory_msgs/JointTrajectory YAML (URDF joint names; positions, velocities
    and accelerations per point), one message or one per chunk.

    Example: cpgtool export ros2 results/iiwa_rehab --out iiwa_rehab.yaml --chunk 1.0"""
    from cpgtool.export.ros2_trajectory import export_ros2

    _say(ctx, f"wrote {export_ros2(run, out, chunk)}")


@export_app.command("c")
def export_c_cmd(
    ctx: typer.Context,
    library: Annotated[Path, typer.Argument(help="motion library (HDF5)")],
    out: Annotated[Path, typer.Option(help="output folder")],
    motion: Annotated[
        list[str] | None, typer.Option(help="a motion to export (repeat; default: all)")
    ] = None,
    schedule: Annotated[
        Path | None,
        typer.Option(help="take the gains of the example from this schedule's [cpg] table"),
    ] = None,
):
    """The online generator as standalone C99: cpg.h, cpg.c (generated from the model),
    example.c and README.md. Build: cc -std=c99 -Wall -Wextra -Werror -O2 example.c cpg.c -lm

    Example: cpgtool export c libraries/iiwa.h5 --out cpg_iiwa --motion horizontal_circle"""
    from cpgtool.export.c_export import export_c
    from cpgtool.files.output_paths import check_output_folder
    from cpgtool.library.store import MotionLibrary
    from cpgtool.runs.schedule import Schedule

    check_output_folder(out, "export-c")
    lib = MotionLibrary.load(library)
    gains = Schedule.load(schedule, library=lib).gains if schedule else None
    for p in export_c(
        lib, out, motions=motion or None, gains=gains, library_path=library, progress=_progress(ctx)
    ):
        _say(ctx, f"wrote {p}")


@app.command()
def reproduce(
    ctx: typer.Context,
    out: Annotated[Path, typer.Option(help="output folder")] = Path("results"),
    rebuild: Annotated[bool, typer.Option(help="rebuild the libraries first")] = False,
    closed_loop: Annotated[
        bool, typer.Option(help="also drive the Table II and IV runs through MuJoCo")
    ] = True,
):
    """Every result of the paper (validation, runs, figures, tables) into one folder, and the
    closed loop of its runs in MuJoCo.

    Example: cpgtool reproduce --out results"""
    from cpgtool.reports.reproduce import reproduce as run_all

    paths = run_all(out, rebuild=rebuild, closed_loop=closed_loop, progress=_progress(ctx))
    _say(ctx, f"wrote {len(paths)} files under {out}")


@app.command()
def sweep(
    ctx: typer.Context,
    schedule: Annotated[Path, typer.Option(help="schedule TOML")],
    grid: Annotated[Path, typer.Option(help="grid TOML (gains, gamma, p, periods, states)")],
    out: Annotated[Path, typer.Option(help="output folder (resumes what is there)")],
    scheduler: Annotated[
        str | None, typer.Option(help="Dask scheduler address (tcp://HOST:PORT)")
    ] = None,
    workers: Annotated[int | None, typer.Option(help="local processes (default: cores)")] = None,
    yes: Annotated[
        bool, typer.Option("--yes", help="run a sweep above the size that needs confirming")
    ] = False,
):
    """Run a parameter sweep of a schedule: runs.parquet, runs.csv and summary figures.

    Exit status 1 when a run's output is not finite.
    Example: cpgtool sweep --schedule experiments/iiwa_rehab_instant.toml
    --grid experiments/iiwa_gamma_sweep.toml --out results/sweep"""
    from cpgtool.reports.sweep_report import sweep_report

    table, paths = sweep_report(
        schedule,
        grid,
        out,
        scheduler=scheduler,
        workers=workers,
        confirmed=yes,
        progress=_progress(ctx),
    )
    _say(ctx, f"{len(table)} runs")
    for p in paths:
        _say(ctx, f"wrote {p}")
    bad = int((~table["finite"].astype(bool)).sum())
    if bad:
        typer.echo(
            f"{bad} of {len(table)} runs are not finite (see runs.csv, column finite)", err=True
        )
        raise typer.Exit(EXIT_CHECK_FAILED)


def _live_lines(ctx: typer.Context) -> Callable[[str], None]:
    """A live loop's messages on stderr (unless ``--quiet``). Unlike :func:`_progress` it
    never raises the interrupt: the loop handles Ctrl-C itself, blending to rest."""
    _progress(ctx)  # the compile messages of the model, as for every command
    quiet = (ctx.obj or {}).get("quiet")

    def say(message: str) -> None:
        if not quiet:
            typer.echo(printable(message), err=True)

    return say


def _stream_settings(**options):
    """The StreamSettings of the ``stream`` and ``simulated-robot`` options (None: default)."""
    from cpgtool.live.stream import StreamSettings

    joints = options.pop("joints", None)
    if joints is not None:
        options["joints"] = tuple(j.strip() for j in joints.split(","))
        if any(not j for j in options["joints"]):
            raise CpgtoolError(f"an empty joint name in {joints!r}", field="joints")
    return StreamSettings(**{k: v for k, v in options.items() if v is not None})


_CONTROLLER = typer.Option(help="the ros2_control controller's name (its topics' namespace)")
_INTERFACE = typer.Option(
    help="trajectory (joint_trajectory_controller), position or velocity (forward command)"
)
_JOINTS = typer.Option(help="the controller's joints in its order, comma-separated")
_DOMAIN = typer.Option(help="DDS domain (default ROS_DOMAIN_ID, else 0)")


@app.command("stream")
def stream_cmd(
    ctx: typer.Context,
    schedule: Annotated[Path, typer.Option(help="schedule TOML (library, gains, switches)")],
    controller: Annotated[str | None, _CONTROLLER] = None,
    interface: Annotated[str | None, _INTERFACE] = None,
    joints: Annotated[str | None, _JOINTS] = None,
    rate: Annotated[float | None, typer.Option(help="control rate, Hz (1000)")] = None,
    duration: Annotated[float | None, typer.Option(help="s (default: the schedule's)")] = None,
    domain: Annotated[int | None, _DOMAIN] = None,
    joint_states: Annotated[str | None, typer.Option(help="topic (/joint_states)")] = None,
    command_topic: Annotated[str | None, typer.Option(help="topic (/cpgtool/command)")] = None,
    status_topic: Annotated[str | None, typer.Option(help="topic (/cpgtool/status)")] = None,
    feedback: Annotated[
        bool, typer.Option(help="start from and watch the robot's joint states")
    ] = True,
    start_timeout: Annotated[float | None, typer.Option(help="s to wait for them (5)")] = None,
    feedback_timeout: Annotated[
        float | None, typer.Option(help="s: older joint states are a loss (0.1)")
    ] = None,
    on_loss: Annotated[
        str | None, typer.Option(help="posture to blend to on a loss (default: hold)")
    ] = None,
    stop_blend: Annotated[float | None, typer.Option(help="s, of a stop (1)")] = None,
    resync_error: Annotated[
        float | None, typer.Option(help="rad off the reference that resyncs (0.2)")
    ] = None,
    phase_gain: Annotated[
        float | None, typer.Option(help="1/s: the phase follows the robot (0: off)")
    ] = None,
    record: Annotated[
        Path | None,
        typer.Option(help="write what was published and heard into this folder at the end"),
    ] = None,
):
    """Stream the CPG live to a ros2_control controller over DDS (ROS 2's wire protocol, no
    ROS 2 install), hearing the robot's joint states and commands on a topic
    (docs/ros2_live.md).

    Exit status 0 when it ran to its end (or a quit command), 1 when it stopped on a lost
    feedback or an overrun, 130 on Ctrl-C (after blending to a hold).
    Example: cpgtool stream --schedule experiments/iiwa_rehab.toml --controller arm_controller"""
    from cpgtool.live.stream import stream
    from cpgtool.runs.schedule import Schedule

    settings = _stream_settings(
        controller=controller,
        interface=interface,
        joints=joints,
        rate=rate,
        duration=duration,
        domain=domain,
        joint_states=joint_states,
        command_topic=command_topic,
        status_topic=status_topic,
        feedback=feedback,
        start_timeout=start_timeout,
        feedback_timeout=feedback_timeout,
        on_loss=on_loss,
        stop_blend=stop_blend,
        resync_error=resync_error,
        phase_gain=phase_gain,
    )
    report = stream(Schedule.load(schedule), settings, say=_live_lines(ctx), record=record)
    for line in report.lines():
        typer.echo(printable(line))
    for p in report.written:
        _say(ctx, f"wrote {p}")
    if report.ended == "interrupted":
        raise typer.Exit(EXIT_INTERRUPTED)
    raise typer.Exit(EXIT_OK if report.ok else EXIT_CHECK_FAILED)


@app.command("simulated-robot")
def simulated_robot_cmd(
    ctx: typer.Context,
    schedule: Annotated[Path, typer.Option(help="schedule TOML (its library's arm, [plant])")],
    controller: Annotated[str | None, _CONTROLLER] = None,
    interface: Annotated[str | None, _INTERFACE] = None,
    joints: Annotated[str | None, _JOINTS] = None,
    duration: Annotated[float | None, typer.Option(help="s (default: the schedule's)")] = None,
    domain: Annotated[int | None, _DOMAIN] = None,
    joint_states: Annotated[str | None, typer.Option(help="topic (/joint_states)")] = None,
    silent_after: Annotated[
        float | None, typer.Option(help="s: stop publishing joint states (a broken link)")
    ] = None,
):
    """An arm in MuJoCo on ROS 2 topics, in real time: takes a controller's commands, tracks
    them (computed torque, the schedule's [plant]) and publishes /joint_states; a stand-in
    for the robot when trying `cpgtool stream`.

    Example: cpgtool simulated-robot --schedule experiments/iiwa_rehab.toml"""
    from cpgtool.live.simulated_robot import simulated_robot
    from cpgtool.runs.schedule import Schedule

    settings = _stream_settings(
        controller=controller,
        interface=interface,
        joints=joints,
        domain=domain,
        joint_states=joint_states,
    )
    report = simulated_robot(
        Schedule.load(schedule),
        settings,
        duration=duration,
        silent_after=silent_after,
        say=_live_lines(ctx),
    )
    for line in report.lines():
        typer.echo(printable(line))


#: options of ``cpgtool`` itself that may also be given after the command
GLOBAL_FLAGS = ("--quiet", "-q", "--force")


def global_options_first(argv: list[str]) -> list[str]:
    """``cpgtool simulate --quiet ...`` as ``cpgtool --quiet simulate ...``: the global
    flags found anywhere before a ``--`` move in front of the command."""
    end = argv.index("--") if "--" in argv else len(argv)
    flags = [a for a in argv[:end] if a in GLOBAL_FLAGS]
    rest = [a for a in argv[:end] if a not in GLOBAL_FLAGS]
    return [*dict.fromkeys(flags), *rest, *argv[end:]]


#: The packages of the optional extras (pyproject.toml), by the module they import as.
PACKAGE_OF = {
    "pinocchio": "pin",
    "scipy": "scipy",
    "pandas": "pandas",
    "yaml": "pyyaml",
    "matplotlib": "matplotlib",
    "mujoco": "mujoco",
    "pyarrow": "pyarrow",
    "distributed": "distributed",
    "dask": "distributed",
    "cyclonedds": "cyclonedds",
}
#: The extra each command's packages are in (the base install runs ``export c``).
EXTRA_OF = {
    "build-library": "build",
    "validate": "sim",
    "simulate": "sim",
    "report": "sim",
    "demo": "sim",
    "export": "sim",
    "closed-loop": "plant",
    "robustness": "plant",
    "sweep": "sweep",
    "reproduce": "all",
    "stream": "ros2",
    "simulated-robot": "ros2",
}


def run(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default: ``sys.argv[1:]``) and return its exit status.
    This is the one error boundary: nothing escapes it but the status."""
    argv = global_options_first(list(sys.argv[1:] if argv is None else argv))
    return contextvars.copy_context().run(_run, argv)


def empty_argument(argv: list[str]) -> CpgtoolError | None:
    """The error for an empty argument (``--out ""``, ``--out=``, or a positional ``""``),
    which a path option would otherwise read as the working folder."""
    for i, arg in enumerate(argv):
        option, equals, value = arg.partition("=")
        if arg.startswith("--") and equals and not value:
            return CpgtoolError("cannot be empty (give a path or a value)", field=option)
        if arg == "":
            before = argv[i - 1] if i else ""
            if before.startswith("-") and "=" not in before:
                return CpgtoolError("cannot be empty (give a path or a value)", field=before)
            return CpgtoolError(f"argument {i + 1} is empty: give a path")
    return None


def _run(argv: list[str]) -> int:
    try:
        if not argv:
            argv = ["--help"]
        empty = empty_argument(argv)
        if empty is not None:
            raise empty
        status = app(args=argv, prog_name="cpgtool", standalone_mode=False)
        status = EXIT_OK if status is None else int(status)
    except CpgtoolError as err:
        typer.echo(f"error: {err.one_line()}", err=True)
        return EXIT_BAD_INPUT
    except typer.Exit as err:
        status = int(err.exit_code)
    except TyperException as err:  # command-line usage: a missing option ...
        message = err.format_message() if hasattr(err, "format_message") else str(err)
        subcommand = [] if argv[0].startswith("-") else argv[:1]
        command = " ".join(["cpgtool", *subcommand, "--help"])
        typer.echo(f"error: {one_line(message)} (see {command})", err=True)
        return EXIT_BAD_INPUT
    except (KeyboardInterrupt, typer.Abort):
        status = EXIT_INTERRUPTED
    except ModuleNotFoundError as err:  # an extra this command needs is not installed
        package = PACKAGE_OF.get((err.name or "").split(".")[0])
        if package is None:
            return _internal_error(err)
        command = next((a for a in argv if not a.startswith("-")), "")
        extra = EXTRA_OF.get(command, "all")
        typer.echo(
            f"error: cpgtool {command} needs {package}, which this install lacks: "
            f"pip install 'cpgtool[{extra}]'",
            err=True,
        )
        return EXIT_BAD_INPUT
    except Exception as err:  # the boundary: a bug, reported in one line
        return _internal_error(err)
    if status == EXIT_INTERRUPTED:  # also typer's own form of a KeyboardInterrupt
        typer.echo("interrupted: nothing half-written is left", err=True)
    return status


def _internal_error(err: BaseException) -> int:
    """The boundary's last word on an exception that is not an input error: an interrupt
    that surfaced as another type, else a bug, in one line."""
    flag = _INTERRUPTED.get(None)
    if flag is not None and flag.is_set():
        # a Ctrl-C raised inside native code (CasADi's SWIG layer, pybind11) can surface
        # as another exception type: it is still the interrupt
        typer.echo("interrupted: nothing half-written is left", err=True)
        return EXIT_INTERRUPTED
    if os.environ.get("CPGTOOL_DEBUG"):
        traceback.print_exc()
    typer.echo(
        f"error: internal error ({type(err).__name__}: {one_line(err)[:300]}); "
        "please report it with the command (CPGTOOL_DEBUG=1 shows the traceback)",
        err=True,
    )
    return EXIT_INTERNAL


#: the Ctrl-C flag of the running :func:`main` (a context variable, not a module global)
_INTERRUPTED: contextvars.ContextVar[threading.Event] = contextvars.ContextVar("interrupted")


def main() -> None:
    """The ``cpgtool`` executable: :func:`run` with a Ctrl-C handler that also records the
    interrupt, so that a Ctrl-C swallowed by native code still stops at the next progress
    point (between IPOPT solves, between sweep batches)."""
    interrupted = threading.Event()

    def on_interrupt(signum, frame):
        interrupted.set()
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_interrupt)
    _INTERRUPTED.set(interrupted)
    sys.exit(run())
