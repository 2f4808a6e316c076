"""The ``cpgtool`` executable's first code: a Ctrl-C from the very start (while Python loads
typer, NumPy, CasADi, pinocchio) ends in one line and exit status 130, like one later on."""

from __future__ import annotations

import sys

INTERRUPTED = "interrupted: nothing half-written is left\n"


def main() -> None:
    try:
        from cpgtool.cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write(INTERRUPTED)
        sys.exit(130)
    cli_main()
