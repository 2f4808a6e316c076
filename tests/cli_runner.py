"""The ``cpgtool`` command line in-process, through the same boundary as the executable
(:func:`cpgtool.cli.run`), with its exit status and captured output."""

from __future__ import annotations

import contextlib
import io
from typing import NamedTuple

from cpgtool.cli import run


class CliResult(NamedTuple):
    exit_code: int
    stdout: str
    stderr: str


def invoke(*args) -> CliResult:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = run([str(a) for a in args])
    return CliResult(code, out.getvalue(), err.getvalue())
