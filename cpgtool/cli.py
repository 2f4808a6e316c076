"""The ``cpgtool`` command line: a thin layer over the library functions."""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Annotated

import typer

from .errors import CpgtoolError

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
    from .demo import demo_figure, run_demo

    traj = run_demo()
    paths = demo_figure(traj, out / "demo")
    typer.echo(f"closest approach to a bound: {traj.bound_distance.min():.3e} rad; "
               f"peak |ydot|/limit: {(abs(traj.ydot) / traj.limits.velocity).max():.4f}")
    for p in paths:
        typer.echo(f"wrote {p}")


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        sys.exit(130)
