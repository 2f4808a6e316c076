"""Build an exported C generator with a driver program (the README's flags, -Werror)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]


def build(out: Path, programs: dict[str, str]) -> Path:
    """Compile ``cpg.c`` in ``out`` and link each program (name -> C source written there,
    or an existing file's name) against it; skip the test where there is no C compiler."""
    cc = shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    for name, source in programs.items():
        if source is not None:
            (out / f"{name}.c").write_text(source)
    for src in ["cpg", *programs]:
        subprocess.run(
            [cc, *CFLAGS, "-c", f"{src}.c", "-o", f"{src}.o"],
            cwd=out,
            check=True,
            capture_output=True,
            text=True,
        )
    for prog in programs:
        subprocess.run([cc, f"{prog}.o", "cpg.o", "-lm", "-o", prog], cwd=out, check=True)
    return out


def rows(build_dir: Path, *args) -> tuple[np.ndarray, str]:
    """The CSV rows a program prints to stdout, and its stderr."""
    proc = subprocess.run(
        [str(build_dir / args[0]), *map(str, args[1:])], capture_output=True, text=True, check=True
    )
    return np.loadtxt(proc.stdout.splitlines(), delimiter=","), proc.stderr
