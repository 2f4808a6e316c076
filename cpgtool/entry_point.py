"""The ``cpgtool`` executable's first code: a Ctrl-C from the moment this module is loaded
(while Python loads typer, NumPy, CasADi, pinocchio) ends in one line and exit status 130,
like one later on. Until the command line installs its own handler (which lets a command
clean up), an interrupt exits at once: nothing has been written yet."""

from __future__ import annotations

import os
import signal

INTERRUPTED = "interrupted: nothing half-written is left\n"


def _interrupted_while_starting(signum, frame) -> None:
    os.write(2, INTERRUPTED.encode())
    os._exit(130)


if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
    signal.signal(signal.SIGINT, _interrupted_while_starting)


def main() -> None:
    from cpgtool.cli import main as cli_main

    cli_main()
